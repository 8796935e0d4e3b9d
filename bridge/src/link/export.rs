//! iceoryx2 of this host -> Zenoh, for one service: the exporter wakes on the service's event
//! (the one its publisher notifies) and puts every sample on Zenoh.

use super::services::{buffer_of, Outcome, Setup};
use super::{Flags, Link, LinkError};
use crate::frame::{bytes_of, Wire};
use crate::{encode, qos, ExportCounts, LinkFaults, Service, FRAME_HEADER};
use runtime::clock::monotonic_ns;
use runtime::ipc;
use shared_types::FLAG_END_OF_RUN;
use std::time::Duration;
use zenoh::Wait;

/// Tells `flags` when the first entry of an exported sample flags the end of the run.
fn note_end<T: Wire>(service: Service, flags: &Flags, entries: &[T]) {
    let end = entries
        .first()
        .is_some_and(|e| e.header().flags & FLAG_END_OF_RUN != 0);
    if end {
        flags.saw_end(service);
    }
}

/// The next sample of an exporter's subscriber, if any.
fn next_sample<T: Wire>(
    subscriber: &iceoryx2::port::subscriber::Subscriber<ipc::Svc, [T], ()>,
    service: Service,
) -> Result<Option<iceoryx2::sample::Sample<ipc::Svc, [T], ()>>, LinkError> {
    subscriber.receive().map_err(|e| LinkError::Receive {
        name: service.iceoryx_name(),
        reason: format!("{e:?}"),
    })
}

/// Where an exporter's frames go: Zenoh, unless the injected loss takes them.
struct Outbox<'a> {
    service: Service,
    faults: &'a LinkFaults,
    publisher: &'a zenoh::pubsub::Publisher<'static>,
}

impl Outbox<'_> {
    /// Sends `entries` entries (`bytes`) as the frame numbered `seq` (then incremented).
    fn put(
        &self,
        frame: &mut Vec<u8>,
        seq: &mut u64,
        counts: &mut ExportCounts,
        entries: usize,
        bytes: &[u8],
    ) {
        let this = *seq;
        *seq += 1;
        if self.faults.drops(self.service, this) {
            counts.injected_losses += 1;
            return;
        }
        encode(frame, this, monotonic_ns(), entries as u32, bytes);
        match self.publisher.put(frame.as_slice()).wait() {
            Ok(()) => counts.sent += 1,
            Err(_) => counts.send_errors += 1,
        }
    }
}

/// iceoryx2 -> Zenoh for one service.
pub(super) fn export<T: Wire>(
    service: Service,
    link: Link,
    setup: Setup,
) -> Result<Outcome, LinkError> {
    let s = &*link.settings;
    let node = setup.step(ipc::node(&s.cfg, &format!("bridge-out-{}", service.key())))?;
    let buffer = buffer_of(service, s.vehicles);
    let subscriber = setup.step(ipc::subscriber::<T, _>(
        &node,
        service.iceoryx_name(),
        buffer,
        buffer,
        s.vehicles,
    ))?;
    let listener = setup.step(service.event().map(|e| ipc::listener(&node, e)).transpose())?;
    let key = service.zenoh_key(&s.run);
    let publisher = setup.step(
        link.session
            .declare_publisher(key.clone())
            .express(qos::express(service, s.express))
            .priority(qos::priority(service))
            .congestion_control(qos::congestion(service, s.lockstep))
            .wait()
            .map_err(|e| format!("Zenoh publisher on {key}: {e}")),
    )?;
    setup.done();
    let mut counts = ExportCounts::default();
    let limit = service.frame_entries(s.vehicles);
    let mut frame = Vec::with_capacity(FRAME_HEADER + limit * std::mem::size_of::<T>());
    let mut payload = Vec::with_capacity(if service.packs() {
        limit * std::mem::size_of::<T>()
    } else {
        0
    });
    let mut seq = 0u64;
    let mut last_state: Option<u64> = None;
    let out = Outbox {
        service,
        faults: &s.faults,
        publisher: &publisher,
    };
    let fd = listener.as_ref().map(ipc::listener_fd);
    while !link.flags.stopping() {
        match (fd, &listener) {
            (Some(fd), Some(l)) => {
                if ipc::wait_readable(fd, Some(20_000_000)) == ipc::Wake::Ready {
                    ipc::drain(l);
                }
            }
            _ => std::thread::sleep(Duration::from_micros(200)),
        }
        if service.packs() {
            // A burst becomes frames of up to `limit` one-entry samples.
            loop {
                payload.clear();
                let mut n = 0usize;
                while n < limit {
                    let Some(sample) = next_sample(&subscriber, service)? else {
                        break;
                    };
                    let entries = sample.payload();
                    counts.received += 1;
                    note_end(service, &link.flags, entries);
                    payload.extend_from_slice(bytes_of(entries));
                    n += entries.len();
                }
                if n == 0 {
                    break;
                }
                out.put(&mut frame, &mut seq, &mut counts, n, &payload);
            }
            continue;
        }
        loop {
            let Some(sample) = next_sample(&subscriber, service)? else {
                break;
            };
            let entries = sample.payload();
            counts.received += 1;
            if service == Service::State {
                if let Some(first) = entries.first() {
                    let k = first.header().seq;
                    if let Some(last) = last_state {
                        counts.subscriber_gaps += k.saturating_sub(last + 1);
                    }
                    last_state = Some(k);
                }
            }
            note_end(service, &link.flags, entries);
            out.put(
                &mut frame,
                &mut seq,
                &mut counts,
                entries.len(),
                bytes_of(entries),
            );
        }
    }
    Ok(Outcome::Export(service, counts))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::{Header, ReferenceRequest, VehicleState};

    #[test]
    fn an_export_sees_the_end_in_the_first_entry_of_states_and_requests() {
        let end = |seq| VehicleState {
            header: Header {
                flags: FLAG_END_OF_RUN,
                ..Header::new(seq, 0)
            },
            ..Default::default()
        };
        let f = Flags::default();
        note_end::<VehicleState>(Service::State, &f, &[]);
        note_end(Service::State, &f, &[VehicleState::default(), end(1)]);
        let mut since = None;
        assert!(!f.over(false, &mut since, 0), "only the first entry counts");
        note_end(Service::Cycle, &f, &[end(1)]);
        assert!(
            !f.over(false, &mut since, 0),
            "a cycle report does not end the run"
        );
        note_end(Service::State, &f, &[end(2)]);
        // The last state is seen at 0; the run is over once the linger has passed.
        assert!(!f.over(false, &mut since, 0));
        assert!(f.over(false, &mut since, super::super::LINGER_NS + 1));
        let request = ReferenceRequest {
            header: Header {
                flags: FLAG_END_OF_RUN,
                ..Header::new(0, 0)
            },
            ..Default::default()
        };
        let mut since = None;
        assert!(!f.over(true, &mut since, 0));
        assert!(!f.over(true, &mut since, super::super::LINGER_NS + 1));
        note_end(Service::Request, &f, &[request]);
        assert!(f.over(true, &mut since, super::super::LINGER_NS + 1));
    }
}
