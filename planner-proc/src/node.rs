//! The planner's request server as a plain struct: no IPC, no clock.
//!
//! The controller asks for windows of ticks ([`ReferenceRequest`]); [`PlannerNode::on_request`]
//! takes each (a controller that joined in flight, or a planner restarted, is served from where
//! it asks), and [`PlannerNode::next`] hands out the samples still owed, one tick at a time,
//! through the `[faults.reference]` injection.

use crate::{Planner, PlannerError};
use runtime::fault_injection::{Action, Injector};
use runtime::inbox::{check_contract, Refusal};
use shared_types::config::Scenario;
use shared_types::{Finite, ReferenceRequest, ReferenceSample, FLAG_END_OF_RUN};

/// The next sample owed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Next {
    Publish(ReferenceSample),
    /// Dropped by fault injection (not a loss).
    Dropped,
}

/// A sample the planner computed is not finite (a bug or a bad scene: never published).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("reference sample {tick} is not finite; refusing to publish it")]
pub struct NotFinite {
    pub tick: u64,
}

/// The planner process's logic.
#[derive(Clone)]
pub struct PlannerNode {
    planner: Planner,
    dt: f64,
    last_tick: u64,
    next: u64,
    horizon: u64,
    faults: Injector,
    requests: u64,
    published: u64,
    /// Fleet size N (the vehicles share the reference; each adds its own offset).
    vehicles: u32,
}

impl PlannerNode {
    pub fn new(scenario: &Scenario) -> Result<Self, PlannerError> {
        Ok(Self::with_planner(
            Planner::from_scenario(scenario)?,
            scenario,
        ))
    }

    /// A node around a planner already built from `scenario`.
    pub fn with_planner(planner: Planner, scenario: &Scenario) -> Self {
        Self {
            planner,
            dt: scenario.plant.dt,
            last_tick: scenario.ticks(),
            next: 0,
            horizon: 0,
            faults: Injector::new(&scenario.faults.reference),
            requests: 0,
            published: 0,
            vehicles: scenario.fleet.vehicles,
        }
    }

    /// A request from the controller. `Ok(true)`: the run is over.
    pub fn on_request(&mut self, req: &ReferenceRequest) -> Result<bool, Refusal> {
        check_contract(req, self.vehicles, "a controller", "planner")?;
        self.requests += 1;
        if req.header.flags & FLAG_END_OF_RUN != 0 {
            return Ok(true);
        }
        let wanted = req.horizon.min(self.last_tick + 1);
        if req.from < self.next {
            // A controller that joined in flight: publish its window again.
            self.next = req.from;
            self.horizon = wanted;
        } else {
            // Ticks before `from` are past for the controller (e.g. after a planner restart).
            self.next = req.from.min(wanted);
            self.horizon = self.horizon.max(wanted);
        }
        Ok(false)
    }

    /// The next sample owed (stamped `version`), if any.
    pub fn next(&mut self, version: u32) -> Option<Result<Next, NotFinite>> {
        if self.next >= self.horizon {
            return None;
        }
        let k = self.next;
        self.next += 1;
        let mut sample = self.planner.sample(k, self.dt);
        if !sample.is_finite() {
            return Some(Err(NotFinite { tick: k }));
        }
        sample.header.version = version;
        sample.header.vehicles = self.vehicles;
        Some(Ok(match self.faults.before_publish(k) {
            Action::Drop => Next::Dropped,
            Action::Poison => {
                sample.snap = [f64::NAN; 3];
                self.published += 1;
                Next::Publish(sample)
            }
            Action::Publish => {
                self.published += 1;
                Next::Publish(sample)
            }
        }))
    }

    /// The planner, for a caller that keeps it (benchmarks).
    pub fn into_planner(self) -> Planner {
        self.planner
    }

    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    /// The next tick to publish.
    pub fn next_tick(&self) -> u64 {
        self.next
    }

    pub fn requests(&self) -> u64 {
        self.requests
    }

    pub fn published(&self) -> u64 {
        self.published
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::{Header, CONTRACT_VERSION};

    fn request(from: u64, horizon: u64) -> ReferenceRequest {
        let mut header = Header::new(0, 0);
        header.version = CONTRACT_VERSION;
        ReferenceRequest {
            header,
            from,
            horizon,
        }
    }

    fn drain(n: &mut PlannerNode) -> Vec<u64> {
        let mut ticks = Vec::new();
        while let Some(s) = n.next(CONTRACT_VERSION) {
            if let Next::Publish(s) = s.unwrap() {
                ticks.push(s.header.seq);
            }
        }
        ticks
    }

    fn node(duration: f64) -> PlannerNode {
        let mut s = Scenario::paper();
        s.run.duration = duration;
        PlannerNode::new(&s).unwrap()
    }

    #[test]
    fn serves_each_window_once_and_never_past_the_run() {
        let mut n = node(0.01);
        assert!(!n.on_request(&request(0, 4)).unwrap());
        assert_eq!(drain(&mut n), vec![0, 1, 2, 3]);
        n.on_request(&request(4, 8)).unwrap();
        assert_eq!(drain(&mut n), vec![4, 5, 6, 7]);
        // The run has 10 ticks (0..=10 with the end state).
        n.on_request(&request(8, 100)).unwrap();
        assert_eq!(drain(&mut n), vec![8, 9, 10]);
        assert_eq!(n.published(), 11);
    }

    #[test]
    fn a_controller_that_joins_in_flight_is_served_its_window_again() {
        let mut n = node(1.0);
        n.on_request(&request(0, 50)).unwrap();
        drain(&mut n);
        n.on_request(&request(20, 30)).unwrap();
        assert_eq!(drain(&mut n), (20..30).collect::<Vec<_>>());
    }

    #[test]
    fn a_later_start_skips_the_past() {
        let mut n = node(1.0);
        n.on_request(&request(300, 310)).unwrap();
        assert_eq!(drain(&mut n), (300..310).collect::<Vec<_>>());
    }

    #[test]
    fn end_of_run_and_another_version() {
        let mut n = node(1.0);
        let mut end = request(0, 0);
        end.header.flags = FLAG_END_OF_RUN;
        assert!(n.on_request(&end).unwrap());
        let mut old = request(0, 10);
        old.header.version = 1;
        assert!(matches!(
            n.on_request(&old).unwrap_err(),
            Refusal::Version(v) if v.theirs == 1
        ));
    }

    #[test]
    fn fault_injection_drops_and_poisons() {
        // drop_every = 2 drops the 2nd, 4th, 6th sample (ticks 1, 3, 5); tick 2 is poisoned.
        let mut s = Scenario::paper();
        s.faults.reference.drop_every = 2;
        s.faults.reference.nan_at = Some(2);
        let mut n = PlannerNode::new(&s).unwrap();
        n.on_request(&request(0, 6)).unwrap();
        let mut dropped = Vec::new();
        let mut poisoned = Vec::new();
        let mut k = 0;
        while let Some(x) = n.next(CONTRACT_VERSION) {
            match x.unwrap() {
                Next::Dropped => dropped.push(k),
                Next::Publish(s) if !s.is_finite() => poisoned.push(s.header.seq),
                Next::Publish(_) => {}
            }
            k += 1;
        }
        assert_eq!(dropped, vec![1, 3, 5]);
        assert_eq!(poisoned, vec![2]);
        assert_eq!(n.published(), 3);
    }
}
