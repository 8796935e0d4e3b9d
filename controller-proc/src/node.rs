//! The controller's tick as a plain struct: no IPC, no clock (every time is an argument).
//!
//! For each state it takes, in this order, whoever runs it (`controller-proc` over iceoryx2,
//! `sim::ClosedLoop` in one thread, the tests below):
//! 1. [`ControllerNode::take_state`] for every state received (contract check, gaps and skips
//!    counted; the newest one is answered);
//! 2. [`ControllerNode::reference_request`]: a request when the reference of this tick is
//!    neither here nor asked for (a controller that joined in flight, or fell behind);
//! 3. [`ControllerNode::on_reference`] for every reference received (the ring);
//! 4. [`ControllerNode::answer`]: the command for the state: the law for the reference of its
//!    own tick, or a hover where the reference is missing (at the last reference position, or
//!    where the vehicle is when none came yet); then, off the critical path, the request that
//!    keeps the planner ahead.

use crate::ControlLaw;
use runtime::fault_injection::{Action, Injector};
use runtime::inbox::{check_version, Inbox, VersionMismatch};
use shared_types::config::Scenario;
use shared_types::{
    ActuatorCommand, Finite, Header, ReferenceRequest, ReferenceSample, VehicleState,
    FLAG_END_OF_RUN, FLAG_LOCKSTEP,
};

/// Reference ring size (a power of two above twice the largest planner lead).
pub const RING: usize = 4096;

/// The references received so far, indexed by tick.
#[derive(Clone)]
struct References {
    ring: Vec<ReferenceSample>,
    highest: Option<u64>,
}

impl References {
    fn new() -> Self {
        let empty = ReferenceSample {
            header: Header {
                seq: u64::MAX,
                ..Header::default()
            },
            ..Default::default()
        };
        Self {
            ring: vec![empty; RING],
            highest: None,
        }
    }

    fn insert(&mut self, r: &ReferenceSample) {
        let k = r.header.seq;
        self.ring[(k as usize) % RING] = *r;
        self.highest = Some(self.highest.map_or(k, |h| h.max(k)));
    }

    fn get(&self, k: u64) -> Option<&ReferenceSample> {
        let r = &self.ring[(k as usize) % RING];
        (r.header.seq == k).then_some(r)
    }
}

/// The newest state, sorted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Taken {
    /// Answer it.
    Answer(VehicleState),
    /// The plant says the run is over.
    EndOfRun,
    /// A number in it is not finite: counted, not answered.
    Rejected(VehicleState),
}

/// A window of references to ask the planner for: ticks `from..horizon`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub from: u64,
    pub horizon: u64,
}

impl Window {
    /// The wire request for this window.
    pub fn request(&self, version: u32, flags: u32, now_ns: u64) -> ReferenceRequest {
        let mut header = Header::new(0, 0);
        header.flags = flags;
        header.version = version;
        header.publish_time_ns = now_ns;
        ReferenceRequest {
            header,
            from: self.from,
            horizon: self.horizon,
        }
    }
}

/// The command for one state, and what to do with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    pub command: ActuatorCommand,
    /// The reference the command was computed for (the hover point when it was missing).
    pub reference: ReferenceSample,
    /// False: fault injection drops it (not a loss).
    pub publish: bool,
    /// The reference of the state's tick was missing: the command hovers.
    pub held_reference: bool,
    /// Ask the planner for this window next (off the critical path).
    pub then_request: Option<Window>,
}

/// Counters of the controller's run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    pub states_received: u64,
    pub state_gaps: u64,
    pub states_skipped: u64,
    pub states_rejected: u64,
    pub commands_computed: u64,
    pub commands_sent: u64,
    pub fault_dropped_commands: u64,
    pub fault_poisoned_commands: u64,
    pub held_references: u64,
    pub rejected_references: u64,
    pub saturated_commands: u64,
}

/// The controller process's logic around a [`ControlLaw`].
#[derive(Clone)]
pub struct ControllerNode<L: ControlLaw> {
    law: L,
    lead: u64,
    refs: References,
    references: Inbox,
    pending: Option<VehicleState>,
    expected: Option<u64>,
    counts: Counts,
    last_ref: ReferenceSample,
    /// This controller has tracked a valid reference (one that joins in flight hovers where
    /// the vehicle is until its first reference arrives).
    tracking: bool,
    requested: u64,
    asked_from: Option<u64>,
    faults: Injector,
}

impl<L: ControlLaw> ControllerNode<L> {
    /// A node around `law` for `scenario` (its planner lead and `[faults.command]`).
    pub fn new(law: L, scenario: &Scenario) -> Self {
        Self {
            law,
            lead: u64::from(scenario.planner.lead_ticks),
            refs: References::new(),
            references: Inbox::new("the planner", "controller"),
            pending: None,
            expected: None,
            counts: Counts::default(),
            last_ref: ReferenceSample::default(),
            tracking: false,
            requested: 0,
            asked_from: None,
            faults: Injector::new(&scenario.faults.command),
        }
    }

    /// The first request of a run: ticks 0..lead.
    pub fn first_request(&mut self) -> Window {
        self.requested = self.lead;
        Window {
            from: 0,
            horizon: self.lead,
        }
    }

    /// A reference from the planner (refused when it is not finite, counted).
    pub fn on_reference(&mut self, r: &ReferenceSample) -> Result<(), VersionMismatch> {
        if self.references.admit(r)? {
            self.refs.insert(r);
        }
        self.counts.rejected_references = self.references.rejected;
        Ok(())
    }

    /// Some reference has arrived.
    pub fn has_references(&self) -> bool {
        self.refs.highest.is_some()
    }

    /// The reference of tick `k` is here.
    pub fn has_reference(&self, k: u64) -> bool {
        self.refs.get(k).is_some()
    }

    /// A state from the plant: the newest one taken is answered; the ones it replaces are
    /// skipped, holes in the sequence are gaps.
    pub fn take_state(&mut self, s: &VehicleState) -> Result<(), VersionMismatch> {
        check_version(s, "the plant", "controller")?;
        self.counts.states_received += 1;
        if let Some(e) = self.expected {
            if s.header.seq > e {
                self.counts.state_gaps += s.header.seq - e;
            }
        }
        self.expected = Some(s.header.seq + 1);
        if self.pending.is_some() {
            self.counts.states_skipped += 1;
        }
        self.pending = Some(*s);
        Ok(())
    }

    /// The newest state taken since the last call, and what to do with it.
    pub fn next_state(&mut self) -> Option<Taken> {
        let s = self.pending.take()?;
        Some(if s.header.flags & FLAG_END_OF_RUN != 0 {
            Taken::EndOfRun
        } else if s.is_finite() {
            Taken::Answer(s)
        } else {
            self.counts.states_rejected += 1;
            Taken::Rejected(s)
        })
    }

    /// Before answering state `k`: the request to make now when its reference is neither
    /// here nor asked for (joined in flight, or fell out of the window).
    pub fn reference_request(&mut self, k: u64) -> Option<Window> {
        let lead = self.lead;
        if self.refs.get(k).is_none() && self.asked_from.is_none_or(|a| a > k || k >= a + lead) {
            self.asked_from = Some(k);
            self.requested = k + lead;
            Some(Window {
                from: k,
                horizon: self.requested,
            })
        } else {
            None
        }
    }

    /// The answer to `state`.
    pub fn answer(&mut self, state: &VehicleState) -> Answer {
        let k = state.header.seq;
        let mut held_reference = false;
        let reference = match self.refs.get(k) {
            // A reference counts only for its own tick: same sequence number, same time.
            Some(r) if r.header.sim_time_ns == state.header.sim_time_ns => {
                self.last_ref = *r;
                self.tracking = true;
                self.last_ref
            }
            _ => {
                // Stale or missing reference: hover, no extrapolation: at the last reference
                // position, or where the vehicle is when this controller has none yet.
                held_reference = true;
                self.counts.held_references += 1;
                let (position, psi) = if self.tracking {
                    (self.last_ref.position, self.last_ref.psi[0])
                } else {
                    (state.position, state.euler[2])
                };
                ReferenceSample {
                    header: state.header,
                    position,
                    psi: [psi, 0.0, 0.0],
                    ..ReferenceSample::default()
                }
            }
        };
        let out = self.law.compute(state, &reference);
        let mut command = out.to_command(state, &reference);
        let action = self.faults.before_publish(k);
        // The command's own sequence number, over the commands published (consecutive, so
        // recorders find a lost one; a command dropped by fault injection is not lost).
        command.header.seq = self.counts.commands_computed - self.faults.dropped;
        command.header.flags = state.header.flags & FLAG_LOCKSTEP;
        if out.saturation != 0 {
            self.counts.saturated_commands += 1;
        }
        if action == Action::Poison {
            command.u[0] = f64::NAN;
        }
        self.counts.commands_computed += 1;
        self.counts.fault_dropped_commands = self.faults.dropped;
        self.counts.fault_poisoned_commands = self.faults.poisoned;
        self.counts.commands_sent = self.counts.commands_computed - self.faults.dropped;
        // Off the critical path: keep the planner ahead.
        let then_request = (k + self.lead / 2 > self.requested).then(|| {
            let from = self.requested;
            self.requested = k + self.lead;
            Window {
                from,
                horizon: self.requested,
            }
        });
        Answer {
            command,
            reference,
            publish: action != Action::Drop,
            held_reference,
            then_request,
        }
    }

    /// Has tracked a reference (a hover then holds its last position).
    pub fn tracking(&self) -> bool {
        self.tracking
    }

    /// The last reference tracked.
    pub fn last_reference(&self) -> &ReferenceSample {
        &self.last_ref
    }

    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    pub fn law(&self) -> &L {
        &self.law
    }

    /// The law, for a caller that keeps it (benchmarks).
    pub fn into_law(self) -> L {
        self.law
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ControlOutput;
    use shared_types::CONTRACT_VERSION;

    /// A law that answers u1 = the reference's x, so a test sees which reference was used.
    struct Echo;
    impl ControlLaw for Echo {
        fn compute(&mut self, _s: &VehicleState, r: &ReferenceSample) -> ControlOutput {
            ControlOutput {
                u: [r.position[0], r.position[1], r.position[2], r.psi[0]],
                ..Default::default()
            }
        }
        fn reset(&mut self) {}
    }

    fn scenario() -> Scenario {
        let mut s = Scenario::paper();
        s.planner.lead_ticks = 100;
        s
    }

    fn state(k: u64) -> VehicleState {
        let mut s = VehicleState {
            header: Header::new(k, k * 1_000_000),
            position: [0.5, -0.25, 0.0],
            ..Default::default()
        };
        s.header.version = CONTRACT_VERSION;
        s.euler[2] = 0.125;
        s
    }

    fn reference(k: u64, x: f64) -> ReferenceSample {
        let mut r = ReferenceSample {
            header: Header::new(k, k * 1_000_000),
            position: [x, 0.0, 1.0],
            ..Default::default()
        };
        r.header.version = CONTRACT_VERSION;
        r
    }

    fn fly(n: &mut ControllerNode<Echo>, k: u64) -> Answer {
        n.take_state(&state(k)).unwrap();
        let Some(Taken::Answer(s)) = n.next_state() else {
            panic!("state {k} not answered")
        };
        n.answer(&s)
    }

    #[test]
    fn tracks_the_reference_of_its_own_tick_and_keeps_the_planner_ahead() {
        let mut n = ControllerNode::new(Echo, &scenario());
        assert_eq!(
            n.first_request(),
            Window {
                from: 0,
                horizon: 100
            }
        );
        for k in 0..100 {
            n.on_reference(&reference(k, k as f64)).unwrap();
        }
        assert_eq!(n.reference_request(0), None);
        let a = fly(&mut n, 7);
        assert_eq!(a.command.u[0], 7.0);
        assert_eq!(a.command.state_seq, 7);
        assert!(!a.held_reference && a.publish);
        assert_eq!(a.then_request, None);
        // Past half the lead: the next window is asked for, once.
        let a = fly(&mut n, 51);
        assert_eq!(
            a.then_request,
            Some(Window {
                from: 100,
                horizon: 151
            })
        );
        assert_eq!(fly(&mut n, 52).then_request, None);
    }

    #[test]
    fn a_missing_reference_hovers_where_the_vehicle_is_then_at_the_last_reference() {
        let mut n = ControllerNode::new(Echo, &scenario());
        // Joined in flight at tick 500: no reference yet, so it asks and hovers in place.
        assert_eq!(
            n.reference_request(500),
            Some(Window {
                from: 500,
                horizon: 600
            })
        );
        assert_eq!(n.reference_request(501), None, "asked already");
        let a = fly(&mut n, 500);
        assert!(a.held_reference);
        assert_eq!(a.command.u, [0.5, -0.25, 0.0, 0.125]);
        n.on_reference(&reference(501, 3.0)).unwrap();
        assert_eq!(fly(&mut n, 501).command.u[0], 3.0);
        // A gap in the references (the planner stalled): hold the last reference position.
        let a = fly(&mut n, 502);
        assert!(a.held_reference);
        assert_eq!(a.command.u, [3.0, 0.0, 1.0, 0.0]);
        assert_eq!(n.counts().held_references, 2);
    }

    #[test]
    fn a_reference_of_another_time_is_not_used() {
        let mut n = ControllerNode::new(Echo, &scenario());
        let mut r = reference(3, 9.0);
        r.header.sim_time_ns += 1;
        n.on_reference(&r).unwrap();
        assert!(fly(&mut n, 3).held_reference);
    }

    #[test]
    fn non_finite_samples_are_refused_and_counted() {
        let mut n = ControllerNode::new(Echo, &scenario());
        let mut r = reference(0, 1.0);
        r.jerk[2] = f64::INFINITY;
        n.on_reference(&r).unwrap();
        assert!(!n.has_reference(0));
        assert_eq!(n.counts().rejected_references, 1);
        let mut s = state(0);
        s.velocity[0] = f64::NAN;
        n.take_state(&s).unwrap();
        assert!(matches!(n.next_state(), Some(Taken::Rejected(_))));
        assert_eq!(n.counts().states_rejected, 1);
        let mut end = state(1);
        end.header.flags |= FLAG_END_OF_RUN;
        n.take_state(&end).unwrap();
        assert_eq!(n.next_state(), Some(Taken::EndOfRun));
    }

    #[test]
    fn another_contract_version_is_an_error_naming_both() {
        let mut n = ControllerNode::new(Echo, &scenario());
        let mut s = state(0);
        s.header.version = 7;
        let e = n.take_state(&s).unwrap_err();
        assert!(e.to_string().contains("v7"), "{e}");
        let mut r = reference(0, 1.0);
        r.header.version = 8;
        assert_eq!(n.on_reference(&r).unwrap_err().theirs, 8);
    }

    #[test]
    fn gaps_and_skips_are_counted_and_the_newest_state_is_answered() {
        let mut n = ControllerNode::new(Echo, &scenario());
        n.take_state(&state(0)).unwrap();
        n.take_state(&state(1)).unwrap();
        n.take_state(&state(4)).unwrap();
        assert!(matches!(n.next_state(), Some(Taken::Answer(s)) if s.header.seq == 4));
        assert_eq!(n.counts().states_skipped, 2);
        assert_eq!(n.counts().state_gaps, 2);
    }

    #[test]
    fn dropped_commands_keep_the_published_numbers_consecutive() {
        let mut s = scenario();
        s.faults.command.drop_every = 3;
        let mut n = ControllerNode::new(Echo, &s);
        let mut seqs = Vec::new();
        for k in 0..9 {
            let a = fly(&mut n, k);
            if a.publish {
                seqs.push(a.command.header.seq);
            }
        }
        assert_eq!(seqs, (0..seqs.len() as u64).collect::<Vec<_>>());
        assert_eq!(
            n.counts().commands_sent + n.counts().fault_dropped_commands,
            9
        );
    }
}
