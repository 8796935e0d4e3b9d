//! The service threads of a bridge: which start, how each reports its set-up, and what they
//! report at their end.

use super::{export, import, spawn, Link, LinkError};
use crate::{direction, Direction, ExportCounts, ImportCounts, Role, Service};
use runtime::histogram::Latency;
use runtime::ipc;
use serde_json::json;
use shared_types::{ActuatorCommand, CycleReport, ReferenceRequest, ReferenceSample, VehicleState};
use std::collections::BTreeMap;
use std::fmt::Display;
use std::sync::mpsc;
use std::thread::JoinHandle;

/// What a service thread reports at its end.
#[derive(Debug)]
pub enum Outcome {
    Export(Service, ExportCounts),
    Import(Service, ImportCounts, Latency),
}

impl Outcome {
    pub fn service(&self) -> Service {
        match self {
            Outcome::Export(s, _) | Outcome::Import(s, _, _) => *s,
        }
    }

    /// Frames of the service lost on the link (or in the bridge's own subscriber).
    pub fn lost(&self) -> u64 {
        match self {
            Outcome::Export(_, c) => c.send_errors + c.subscriber_gaps,
            Outcome::Import(_, c, _) => c.lost + c.refused,
        }
    }

    /// The service's entry of the report.
    pub fn report(&self) -> serde_json::Value {
        match self {
            Outcome::Export(_, c) => json!({ "direction": Direction::Export, "counts": c }),
            Outcome::Import(_, c, latency) => json!({
                "direction": Direction::Import, "counts": c, "one_way_us": latency.summary()
            }),
        }
    }
}

/// The set-up of one service thread, told its starter once: its first refusal, or that it
/// is ready (its Zenoh subscriber or publisher declared).
pub(crate) struct Setup(mpsc::Sender<Result<(), String>>);

impl Setup {
    /// The value of a set-up step, or its refusal (told the starter) as [`LinkError::Setup`].
    pub(crate) fn step<T, E: Display>(&self, step: Result<T, E>) -> Result<T, LinkError> {
        step.map_err(|e| {
            let text = e.to_string();
            let _ = self.0.send(Err(text.clone()));
            LinkError::Setup(text)
        })
    }

    /// Tells the starter this thread is set up.
    pub(crate) fn done(self) {
        let _ = self.0.send(Ok(()));
    }
}

/// Waits for every [`Setup`] of `ready` to be done or dropped; the first refusal that comes.
fn all_ready(ready: mpsc::Receiver<Result<(), String>>) -> Result<(), LinkError> {
    for r in ready.iter() {
        r.map_err(LinkError::Setup)?;
    }
    Ok(())
}

/// Subscriber buffer of a service for the run's fleet.
pub(crate) fn buffer_of(service: Service, vehicles: u32) -> usize {
    let b = ipc::Buffers::for_fleet(vehicles);
    match service {
        Service::State => b.state,
        Service::Command => b.command,
        Service::Reference => b.reference,
        Service::Request => b.request,
        Service::Cycle => b.cycle,
    }
}

/// The name of a service's thread ("out-state", "in-command").
fn thread_name(service: Service, d: Direction) -> String {
    let way = if d == Direction::Export { "out" } else { "in" };
    format!("{way}-{}", service.key())
}

/// The service threads of a bridge and what each service does.
pub struct Services {
    table: BTreeMap<&'static str, Direction>,
    threads: Vec<JoinHandle<Result<Outcome, LinkError>>>,
}

/// What the service threads reported at their end.
#[derive(Debug, Default)]
pub struct Tally {
    /// Every bridged service's report, by its key.
    pub services: serde_json::Map<String, serde_json::Value>,
    /// Frames lost on the link, all services.
    pub lost: u64,
    /// Why threads failed.
    pub failures: Vec<String>,
}

impl Services {
    /// What this bridge does with `service`.
    pub fn direction(&self, service: Service) -> Direction {
        self.table
            .get(service.key())
            .copied()
            .unwrap_or(Direction::Local)
    }

    /// Does this bridge forward `service` (either way)?
    pub fn carries(&self, service: Service) -> bool {
        self.direction(service) != Direction::Local
    }

    /// The bridged services by key: "command in, reference out, ...".
    pub fn summary(&self) -> String {
        summary(&self.table)
    }

    /// Waits for every thread (after [`Link::stop`]) and adds up their reports.
    pub fn join(self) -> Tally {
        let mut tally = Tally::default();
        for t in self.threads {
            tally.add(t.join().map_err(|_| ()));
        }
        tally
    }
}

impl Tally {
    /// Books a thread's end (`Err(())`: it panicked).
    fn add(&mut self, end: Result<Result<Outcome, LinkError>, ()>) {
        match end {
            Ok(Ok(o)) => {
                self.lost += o.lost();
                self.services.insert(o.service().key().into(), o.report());
            }
            Ok(Err(e)) => self.failures.push(e.to_string()),
            Err(()) => self.failures.push("a service thread panicked".into()),
        }
    }
}

fn summary(table: &BTreeMap<&'static str, Direction>) -> String {
    table
        .iter()
        .filter(|(_, d)| **d != Direction::Local)
        .map(|(k, d)| format!("{k} {}", if *d == Direction::Export { "out" } else { "in" }))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Link {
    /// Starts a thread for every service this host exports or imports, the processes of
    /// this host being `here` and those of the other `there`, and returns once each has
    /// declared its Zenoh subscriber or publisher (the peer, once it has our hello, declared
    /// after them, reaches them), or with the first that could not.
    pub fn start_services(&self, here: &[Role], there: &[Role]) -> Result<Services, LinkError> {
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
        let mut threads = Vec::new();
        let mut table = BTreeMap::new();
        for service in Service::ALL {
            let d = direction(service, here, there);
            table.insert(service.key(), d);
            if d == Direction::Local {
                continue;
            }
            let link = self.clone();
            let setup = Setup(ready_tx.clone());
            let t = spawn(thread_name(service, d), "a service thread", move || {
                service_thread(service, d, link, setup)
            })?;
            threads.push(t);
        }
        drop(ready_tx);
        all_ready(ready_rx)?;
        Ok(Services { table, threads })
    }
}

fn service_thread(
    service: Service,
    d: Direction,
    link: Link,
    setup: Setup,
) -> Result<Outcome, LinkError> {
    use export::export as out;
    use import::import as inn;
    match (service, d) {
        (Service::State, Direction::Export) => out::<VehicleState>(service, link, setup),
        (Service::Command, Direction::Export) => out::<ActuatorCommand>(service, link, setup),
        (Service::Reference, Direction::Export) => out::<ReferenceSample>(service, link, setup),
        (Service::Request, Direction::Export) => out::<ReferenceRequest>(service, link, setup),
        (Service::Cycle, Direction::Export) => out::<CycleReport>(service, link, setup),
        (Service::State, _) => inn::<VehicleState>(service, link, setup),
        (Service::Command, _) => inn::<ActuatorCommand>(service, link, setup),
        (Service::Reference, _) => inn::<ReferenceSample>(service, link, setup),
        (Service::Request, _) => inn::<ReferenceRequest>(service, link, setup),
        (Service::Cycle, _) => inn::<CycleReport>(service, link, setup),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parse_here;

    #[test]
    fn a_set_up_step_passes_its_value_or_tells_its_refusal_once() {
        let (tx, rx) = mpsc::channel();
        let setup = Setup(tx);
        assert_eq!(setup.step(Ok::<_, String>(5)).unwrap(), 5);
        assert!(
            rx.try_recv().is_err(),
            "nothing told for a step that worked"
        );
        let e = setup
            .step(Err::<(), _>("Zenoh publisher on quadsim/r/state: refused"))
            .unwrap_err();
        assert!(
            matches!(&e, LinkError::Setup(t) if t == "Zenoh publisher on quadsim/r/state: refused")
        );
        assert_eq!(
            rx.try_recv().unwrap(),
            Err("Zenoh publisher on quadsim/r/state: refused".to_string())
        );
        setup.done();
        assert_eq!(rx.try_recv().unwrap(), Ok(()));
    }

    #[test]
    fn the_starter_waits_for_every_thread_and_stops_at_the_first_refusal() {
        let (tx, rx) = mpsc::channel();
        let (a, b) = (Setup(tx.clone()), Setup(tx));
        a.done();
        drop(b);
        assert!(all_ready(rx).is_ok(), "a dropped set-up is not a refusal");
        let (tx, rx) = mpsc::channel();
        let (a, b) = (Setup(tx.clone()), Setup(tx));
        let _ = a.step(Err::<(), _>("no node"));
        b.done();
        let e = all_ready(rx).unwrap_err();
        assert_eq!(e.to_string(), "no node");
    }

    #[test]
    fn the_tally_adds_the_losses_and_names_the_failures() {
        let mut t = Tally::default();
        let export = ExportCounts {
            sent: 10,
            send_errors: 1,
            subscriber_gaps: 2,
            injected_losses: 5,
            ..Default::default()
        };
        let import = ImportCounts {
            lost: 3,
            refused: 4,
            stale: 6,
            ..Default::default()
        };
        t.add(Ok(Ok(Outcome::Export(Service::State, export))));
        t.add(Ok(Ok(Outcome::Import(
            Service::Command,
            import,
            Latency::new("bridge_one_way"),
        ))));
        t.add(Ok(Err(LinkError::Poisoned {
            key: "quadsim/r/reference".into(),
        })));
        t.add(Err(()));
        assert_eq!(t.lost, 1 + 2 + 3 + 4);
        assert_eq!(t.services["state"]["direction"], "export");
        assert_eq!(t.services["state"]["counts"]["sent"], 10);
        assert_eq!(t.services["command"]["direction"], "import");
        assert_eq!(t.services["command"]["counts"]["stale"], 6);
        assert!(t.services["command"]["one_way_us"].is_object());
        assert_eq!(
            t.failures,
            vec![
                "quadsim/r/reference: the importer's state was poisoned by a panic".to_string(),
                "a service thread panicked".to_string()
            ]
        );
    }

    #[test]
    fn the_threads_and_the_summary_name_each_bridged_service_by_its_way() {
        let here = parse_here("plant,planner,recorder").unwrap();
        let there = parse_here("controller").unwrap();
        let table: BTreeMap<_, _> = Service::ALL
            .into_iter()
            .map(|s| (s.key(), direction(s, &here, &there)))
            .collect();
        assert_eq!(
            summary(&table),
            "command in, reference out, request in, state out"
        );
        assert_eq!(thread_name(Service::State, Direction::Export), "out-state");
        assert_eq!(
            thread_name(Service::Command, Direction::Import),
            "in-command"
        );
    }

    #[test]
    fn buffers_are_the_fleet_s() {
        let b = ipc::Buffers::for_fleet(4);
        let got: Vec<_> = Service::ALL.into_iter().map(|s| buffer_of(s, 4)).collect();
        assert_eq!(
            got,
            vec![b.state, b.command, b.reference, b.request, b.cycle]
        );
    }
}
