//! Zenoh -> iceoryx2 of this host, for one service: the importer takes every Zenoh sample,
//! publishes it into iceoryx2 and notifies the event the receiver sleeps on.

use super::services::{buffer_of, Outcome, Setup};
use super::{Flags, Link, LinkError, LinkSettings};
use crate::frame::{read_entries, Wire};
use crate::{decode, ImportCounts, LinkFaults, Service};
use runtime::clock::{monotonic_ns, sleep_until};
use runtime::histogram::Latency;
use runtime::ipc;
use shared_types::FLAG_END_OF_RUN;
use std::sync::{mpsc, Arc, Mutex, MutexGuard};
use std::time::Duration;
use zenoh::Wait;

/// The service variant of the importers' ports: its publisher and notifier may be used from
/// Zenoh's thread (a mutex inside each port); it opens the same services as the processes'
/// `ipc::Service` (the Python wheel's variant too).
type Shareable = iceoryx2::service::ipc_threadsafe::Service;

/// Does an importer of `service` publish from Zenoh's callback? The loop's samples do, unless
/// their delay is injected (a delay must not hold Zenoh's receiving thread, or the samples
/// behind a delayed one would be delayed twice). References, requests and cycle reports come
/// in bursts that wake their receiver once: they go through the importer's thread.
pub(crate) fn publishes_in_callback(service: Service, faults: &LinkFaults) -> bool {
    matches!(service, Service::State | Service::Command)
        && (faults.delay_us == 0 || !faults.delay_services.contains(&service))
}

/// The iceoryx2 side of an importer: frames in, samples out, and the accounting.
struct Forward<T: Wire> {
    service: Service,
    key: String,
    vehicles: u32,
    max: usize,
    publisher: iceoryx2::port::publisher::Publisher<Shareable, [T], ()>,
    event: Option<iceoryx2::port::notifier::Notifier<Shareable>>,
    counts: ImportCounts,
    one_way: Latency,
    entries: Vec<T>,
    refusal_shown: bool,
    /// Publishing into iceoryx2 failed: the importer stops (no frame is taken after).
    failed: bool,
    /// Why, until the importer's thread takes it.
    failure: Option<LinkError>,
    settings: Arc<LinkSettings>,
    flags: Arc<Flags>,
    // Last: the ports above are dropped before their node.
    node: iceoryx2::node::Node<Shareable>,
}

impl<T: Wire> Forward<T> {
    /// Decodes, checks and publishes one frame that arrived at `arrived` (CLOCK_MONOTONIC),
    /// after the injected delay if any. True when a sample was published (to be notified).
    fn frame(&mut self, arrived: u64, bytes: &[u8]) -> bool {
        if self.failed {
            return false;
        }
        let (_, entry) = self.service.entry();
        let frame = match decode(bytes, entry, self.max) {
            Ok(f) => f,
            Err(e) => {
                self.counts.refused += 1;
                if !self.refusal_shown {
                    self.refusal_shown = true;
                    eprintln!("quadsim-bridge: {}: refused a frame: {e}", self.key);
                }
                return false;
            }
        };
        if !self.counts.arrived(frame.seq) {
            return false;
        }
        let n = read_entries(frame.payload, &mut self.entries);
        let batch = &self.entries[..n];
        if let Some(bad) = batch.iter().find(|e| {
            e.header().version != shared_types::CONTRACT_VERSION
                || e.header().vehicles != self.vehicles
        }) {
            self.counts.refused += 1;
            if !self.refusal_shown {
                self.refusal_shown = true;
                eprintln!(
                    "quadsim-bridge: {}: refused an entry of contract v{} for a fleet of {} (this bridge: v{}, {} vehicles)",
                    self.key,
                    bad.header().version,
                    bad.header().vehicles,
                    shared_types::CONTRACT_VERSION,
                    self.vehicles
                );
            }
            return false;
        }
        let delay = self
            .settings
            .faults
            .delay_ns(self.service, batch[0].header().sim_time_ns);
        if delay > 0 {
            self.counts.delayed += 1;
            sleep_until(arrived + delay);
        }
        self.one_way
            .record(monotonic_ns().saturating_sub(frame.sent_ns));
        // A packed frame is one sample per entry; any other frame is one sample.
        let per_sample = if self.service.packs() { 1 } else { n };
        for sample in batch.chunks(per_sample) {
            if let Err(e) = ipc::publish(&self.publisher, sample) {
                let name = self.service.iceoryx_name();
                let source = ipc::name_stuck::<T, _>(&self.node, name, e);
                self.failed = true;
                self.failure = Some(LinkError::Publish { name, source });
                return false;
            }
            self.counts.samples += 1;
        }
        self.counts.forwarded += 1;
        if self.service == Service::Reference && self.counts.forwarded == 1 {
            self.flags.saw_reference();
        }
        if batch
            .iter()
            .any(|e| e.header().flags & FLAG_END_OF_RUN != 0)
        {
            self.flags.saw_end(self.service);
        }
        true
    }

    /// Wakes the receivers waiting on the service's event (a lost wake-up only delays them).
    fn notify(&self) {
        if let Some(n) = &self.event {
            let _ = n.notify();
        }
    }

    /// Why publishing failed, once.
    fn failure(&mut self) -> Result<(), LinkError> {
        self.failure.take().map_or(Ok(()), Err)
    }
}

/// The importer's state, locked by its thread.
fn lock<'a, T: Wire>(
    forward: &'a Mutex<Forward<T>>,
    key: &str,
) -> Result<MutexGuard<'a, Forward<T>>, LinkError> {
    forward.lock().map_err(|_| LinkError::Poisoned {
        key: key.to_string(),
    })
}

/// Zenoh -> iceoryx2 for one service: from Zenoh's callback for the loop's samples
/// ([`publishes_in_callback`]: no hand-over between threads on the loop's path), else
/// through this thread, which wakes the receiver once per burst.
pub(super) fn import<T: Wire>(
    service: Service,
    link: Link,
    setup: Setup,
) -> Result<Outcome, LinkError> {
    let s = &*link.settings;
    let node = setup.step(ipc::node_of::<Shareable>(
        &s.cfg,
        &format!("bridge-in-{}", service.key()),
    ))?;
    let max = service.frame_entries(s.vehicles);
    let buffer = buffer_of(service, s.vehicles);
    let name = service.iceoryx_name();
    let sample_entries = service.max_entries(s.vehicles);
    let publisher = setup.step(ipc::publisher::<T, _>(
        &node,
        name,
        buffer,
        s.vehicles,
        sample_entries,
    ))?;
    let event = setup.step(service.event().map(|e| ipc::notifier(&node, e)).transpose())?;
    let key = service.zenoh_key(&s.run);
    let forward = Arc::new(Mutex::new(Forward {
        service,
        key: key.clone(),
        vehicles: s.vehicles,
        max,
        publisher,
        event,
        counts: ImportCounts::default(),
        one_way: Latency::new("bridge_one_way"),
        entries: vec![T::default(); max],
        refusal_shown: false,
        failed: false,
        failure: None,
        settings: link.settings.clone(),
        flags: link.flags.clone(),
        node,
    }));
    let direct = publishes_in_callback(service, &s.faults);
    // Stamped on arrival, in Zenoh's thread: the injected delay counts from there (a sample
    // that waited in the queue behind a delayed one is not delayed twice).
    let (arrivals, inbox) = mpsc::sync_channel::<(u64, zenoh::sample::Sample)>(buffer.max(64));
    let in_callback = forward.clone();
    let subscriber = setup.step(
        link.session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let arrived = monotonic_ns();
                if direct {
                    // Only Zenoh's receiving thread of this link takes the lock (and this
                    // thread at the end): it never waits.
                    let Ok(mut f) = in_callback.lock() else {
                        return;
                    };
                    if f.frame(arrived, &sample.payload().to_bytes()) {
                        f.notify();
                    }
                } else {
                    let _ = arrivals.send((arrived, sample));
                }
            })
            .wait()
            .map_err(|e| format!("Zenoh subscriber on {key}: {e}")),
    )?;
    setup.done();
    // Samples published since the last notification: the receiver is woken once for all the
    // samples that came together (a planner's answer is a burst of hundreds of references,
    // notified once by the planner; one notification each woke the controller hundreds of
    // times in a row, and the loop's states waited behind them).
    let mut unnotified = 0usize;
    while !link.flags.stopping() {
        if direct {
            std::thread::sleep(Duration::from_millis(20));
            if let Ok(mut f) = forward.lock() {
                f.failure()?;
            }
            continue;
        }
        let next = if unnotified == 0 {
            match inbox.recv_timeout(Duration::from_millis(20)) {
                Ok(x) => Some(x),
                Err(mpsc::RecvTimeoutError::Timeout) => continue,
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
        } else {
            match inbox.try_recv() {
                Ok(x) => Some(x),
                Err(mpsc::TryRecvError::Empty) => None,
                Err(mpsc::TryRecvError::Disconnected) => break,
            }
        };
        let mut f = lock(&forward, &key)?;
        let Some((arrived, sample)) = next else {
            f.notify();
            unnotified = 0;
            continue;
        };
        if f.frame(arrived, &sample.payload().to_bytes()) {
            unnotified += 1;
        }
        f.failure()?;
    }
    drop(subscriber);
    let mut f = lock(&forward, &key)?;
    if unnotified > 0 {
        f.notify();
    }
    f.failure()?;
    let one_way = std::mem::replace(&mut f.one_way, Latency::new("bridge_one_way"));
    Ok(Outcome::Import(service, f.counts, one_way))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_s_samples_are_published_in_zenoh_s_callback_unless_delayed() {
        let none = LinkFaults::default();
        let direct: Vec<_> = Service::ALL
            .into_iter()
            .filter(|&s| publishes_in_callback(s, &none))
            .collect();
        assert_eq!(direct, vec![Service::State, Service::Command]);
        let delayed = LinkFaults {
            delay_us: 2000,
            delay_services: vec![Service::Command],
            ..Default::default()
        };
        assert!(publishes_in_callback(Service::State, &delayed));
        assert!(!publishes_in_callback(Service::Command, &delayed));
        let listed_but_off = LinkFaults {
            delay_services: vec![Service::Command],
            ..Default::default()
        };
        assert!(publishes_in_callback(Service::Command, &listed_but_off));
    }
}
