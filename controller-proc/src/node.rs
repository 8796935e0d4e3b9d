//! The controller's tick as a plain struct: no IPC, no clock (every time is an argument).
//!
//! A node controls a fleet of N vehicles (N = 1 by default): one law per vehicle, one shared
//! reference (each vehicle adds its own offset of the fleet's layout). For each state sample
//! (the fleet's N entries) it takes, in this order, whoever runs it (`controller-proc` over
//! iceoryx2, `sim::ClosedLoop` in one thread, the tests below):
//! 1. [`ControllerNode::take_state`] for every state sample received (contract check, gaps and
//!    skips counted; the newest one is answered, read in place where it arrived);
//! 2. [`ControllerNode::reference_request`]: a request when the reference of this tick is
//!    neither here nor asked for (a controller that joined in flight, or fell behind);
//! 3. [`ControllerNode::on_reference`] for every reference received (the ring);
//! 4. [`ControllerNode::answer`]: the command of every vehicle for the state: its law for the
//!    reference of the state's own tick, or a hover where the reference is missing (at the
//!    last reference position, or where the vehicle is when none came yet); a vehicle whose
//!    state entry is not finite gets a NaN command, which the plant refuses for that vehicle
//!    alone; then, off the critical path, the request that keeps the planner ahead.

use crate::ControlLaw;
use runtime::crew::{pieces, Crew, Split};
use runtime::fault_injection::{Action, Injector};
use runtime::inbox::{check_contract, Inbox, Refusal};
use shared_types::config::Scenario;
use shared_types::{
    ActuatorCommand, Finite, Header, ReferenceRequest, ReferenceSample, VehicleState,
    FLAG_END_OF_RUN, FLAG_LOCKSTEP,
};
use std::mem::MaybeUninit;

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

/// What the newest state sample asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Taken {
    /// Answer it (with [`ControllerNode::answer`] on the sample itself).
    Answer {
        seq: u64,
        sim_time_ns: u64,
        publish_time_ns: u64,
        flags: u32,
    },
    /// The plant says the run is over.
    EndOfRun,
    /// Not a sample of this fleet (entries missing or out of order): counted, not answered.
    Rejected { publish_time_ns: u64 },
}

/// A window of references to ask the planner for: ticks `from..horizon`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub from: u64,
    pub horizon: u64,
}

impl Window {
    /// The wire request for this window, from a fleet of `vehicles`.
    pub fn request(
        &self,
        version: u32,
        vehicles: u32,
        flags: u32,
        now_ns: u64,
    ) -> ReferenceRequest {
        let mut header = Header::new(0, 0);
        header.flags = flags;
        header.version = version;
        header.vehicles = vehicles;
        header.publish_time_ns = now_ns;
        ReferenceRequest {
            header,
            from: self.from,
            horizon: self.horizon,
        }
    }
}

/// What to do with the commands of one state sample ([`ControllerNode::commands`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// False: fault injection drops the sample (not a loss).
    pub publish: bool,
    /// The reference of the state's tick was missing: every vehicle hovers.
    pub held_reference: bool,
    /// Ask the planner for this window next (off the critical path).
    pub then_request: Option<Window>,
}

/// Counters of the controller's run: `controller.json`'s. A state or command sample carries
/// the whole fleet. The health counters are `Some` from the start (this controller has the
/// Lyapunov monitor).
pub use shared_types::report::controller::Counts;

fn counts_with_health() -> Counts {
    Counts {
        health_flagged_commands: Some(0),
        health_flags: Some([0; 4]),
        ..Counts::default()
    }
}

/// One vehicle of the fleet: its law and its place in the layout.
#[derive(Clone)]
struct Member<L> {
    law: L,
    /// Offset of its reference from the shared one, m.
    offset: [f64; 3],
}

/// The controller process's logic around one [`ControlLaw`] per vehicle.
/// Chunks of the fleet handed to a [`Crew`] per state (at most; fewer for a small fleet).
const PIECES: usize = 16;
/// Fewest vehicles in a chunk.
const MIN_PIECE: usize = 8;

/// What every vehicle's command for one state sample needs beyond the vehicle.
#[derive(Clone, Copy)]
struct AnswerContext {
    tick: u64,
    sim_time_ns: u64,
    flags: u32,
    /// The command sample's own sequence number.
    seq: u64,
    vehicles: u32,
    /// The reference of the state's own tick, when here.
    shared: Option<ReferenceSample>,
    tracking: bool,
    last_ref: ReferenceSample,
    /// Fault injection poisons this sample's commands (of the vehicles it names).
    poison: bool,
}

/// The node's per-vehicle data for a range of vehicles, from `first` on.
struct Lanes<'a, L> {
    first: usize,
    members: &'a mut [Member<L>],
    /// Where the commands are written: the node's own, or a loan of the command service
    /// ([`ControllerNode::answer_into`]); only ever written.
    commands: &'a mut [MaybeUninit<ActuatorCommand>],
    /// The references used (empty: not kept).
    used: &'a mut [ReferenceSample],
    saturated: u64,
    rejected: u64,
    /// Commands with a health flag, and per subsystem.
    flagged: u64,
    flags: [u64; 4],
}

impl<L: ControlLaw> Split for Lanes<'_, L> {
    fn len(&self) -> usize {
        self.members.len()
    }

    fn split_at(self, mid: usize) -> (Self, Self) {
        let (m0, m1) = self.members.split_at_mut(mid);
        let (c0, c1) = self.commands.split_at_mut(mid);
        let (u0, u1) = if self.used.is_empty() {
            (&mut [][..], &mut [][..])
        } else {
            self.used.split_at_mut(mid)
        };
        let part = |first, members, commands, used| Lanes {
            first,
            members,
            commands,
            used,
            saturated: 0,
            rejected: 0,
            flagged: 0,
            flags: [0; 4],
        };
        (
            part(self.first, m0, c0, u0),
            part(self.first + mid, m1, c1, u1),
        )
    }
}

impl<L: ControlLaw> Lanes<'_, L> {
    /// Step 4 for the range: each vehicle's command for its entry of `batch`.
    fn answer(&mut self, batch: &[VehicleState], c: &AnswerContext, faults: &Injector) {
        let k = c.tick;
        let states = batch.get(self.first..).unwrap_or(&[]);
        for (j, (state, member)) in states.iter().zip(self.members.iter_mut()).enumerate() {
            let i = self.first + j;
            let reference = match &c.shared {
                Some(r) => {
                    let mut r = *r;
                    r.position = shifted(r.position, &member.offset);
                    r
                }
                None => {
                    // Stale or missing reference: hover, no extrapolation: at the last reference
                    // position, or where the vehicle is when this controller has none yet.
                    let (position, psi) = if c.tracking {
                        (
                            shifted(c.last_ref.position, &member.offset),
                            c.last_ref.psi[0],
                        )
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
            let mut command = if state.is_finite() {
                let out = member.law.compute(state, &reference);
                if out.saturation != 0 {
                    self.saturated += 1;
                }
                if out.health != 0 {
                    self.flagged += 1;
                    for (n, bit) in self.flags.iter_mut().zip(shared_types::health::SUBSYSTEMS) {
                        *n += u64::from(out.health & bit != 0);
                    }
                }
                out.to_command(state, &reference)
            } else {
                // The plant refuses it for this vehicle alone (its failsafe decides).
                self.rejected += 1;
                ActuatorCommand {
                    header: Header::new(k, c.sim_time_ns),
                    state_seq: k,
                    u: [f64::NAN; 4],
                    ..ActuatorCommand::default()
                }
            };
            command.header.seq = c.seq;
            command.header.flags = c.flags & FLAG_LOCKSTEP;
            command.header.vehicle = i as u32;
            command.header.vehicles = c.vehicles;
            if c.poison && faults.poisons_vehicle(i as u32) {
                command.u[0] = f64::NAN;
            }
            self.commands[j].write(command);
            if let Some(used) = self.used.get_mut(j) {
                *used = reference;
            }
        }
    }
}

/// `s` seen as slots to write.
fn as_uninit<T: Copy>(s: &mut [T]) -> &mut [MaybeUninit<T>] {
    // SAFETY: MaybeUninit<T> has the layout of T, and the lanes only ever write initialised
    // values into these slots (never `MaybeUninit::uninit()`), so `s` stays initialised.
    unsafe { &mut *(s as *mut [T] as *mut [MaybeUninit<T>]) }
}

#[derive(Clone)]
pub struct ControllerNode<L: ControlLaw> {
    members: Vec<Member<L>>,
    vehicles: u32,
    lead: u64,
    refs: References,
    references: Inbox,
    pending: Option<Taken>,
    expected: Option<u64>,
    counts: Counts,
    last_ref: ReferenceSample,
    /// This controller has tracked a valid reference (one that joins in flight hovers where
    /// the vehicles are until its first reference arrives).
    tracking: bool,
    requested: u64,
    asked_from: Option<u64>,
    faults: Injector,
    commands: Vec<ActuatorCommand>,
    used: Vec<ReferenceSample>,
}

/// `base` moved by `offset` (a zero offset leaves every bit, the sign of zero included).
fn shifted(base: [f64; 3], offset: &[f64; 3]) -> [f64; 3] {
    let mut p = base;
    for (p, o) in p.iter_mut().zip(offset) {
        if *o != 0.0 {
            *p += o;
        }
    }
    p
}

impl<L: ControlLaw> ControllerNode<L> {
    /// A node for one vehicle around `law` for `scenario` (its planner lead and
    /// `[faults.command]`).
    pub fn new(law: L, scenario: &Scenario) -> Self {
        Self::fleet(vec![(law, [0.0; 3])], scenario)
    }

    /// A node for a fleet: one (law, reference offset) per vehicle, in index order.
    pub fn fleet(laws: Vec<(L, [f64; 3])>, scenario: &Scenario) -> Self {
        let n = laws.len();
        let vehicles = n as u32;
        Self {
            members: laws
                .into_iter()
                .map(|(law, offset)| Member { law, offset })
                .collect(),
            vehicles,
            lead: u64::from(scenario.planner.lead_ticks),
            refs: References::new(),
            references: Inbox::new("the planner", "controller", vehicles),
            pending: None,
            expected: None,
            counts: counts_with_health(),
            last_ref: ReferenceSample::default(),
            tracking: false,
            requested: 0,
            asked_from: None,
            faults: Injector::new(&scenario.faults.command),
            commands: vec![ActuatorCommand::default(); n],
            used: vec![ReferenceSample::default(); n],
        }
    }

    /// Fleet size N.
    pub fn vehicles(&self) -> u32 {
        self.vehicles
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
    pub fn on_reference(&mut self, r: &ReferenceSample) -> Result<(), Refusal> {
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

    /// A state sample from the plant (one entry per vehicle): the newest one taken is
    /// answered; the ones it replaces are skipped, holes in the sequence are gaps. A peer of
    /// another contract or fleet size is an error.
    pub fn take_state(&mut self, batch: &[VehicleState]) -> Result<(), Refusal> {
        for s in batch {
            check_contract(s, self.vehicles, "the plant", "controller")?;
        }
        self.counts.states_received += 1;
        let whole = batch.len() == self.members.len()
            && batch.iter().enumerate().all(|(i, s)| {
                s.header.vehicle as usize == i && s.header.seq == batch[0].header.seq
            });
        let Some(first) = batch.first().filter(|_| whole) else {
            self.counts.states_rejected += 1;
            self.pending = Some(Taken::Rejected {
                publish_time_ns: batch.first().map_or(0, |s| s.header.publish_time_ns),
            });
            return Ok(());
        };
        let h = first.header;
        if let Some(e) = self.expected {
            if h.seq > e {
                self.counts.state_gaps += h.seq - e;
            }
        }
        self.expected = Some(h.seq + 1);
        if matches!(self.pending, Some(Taken::Answer { .. })) {
            self.counts.states_skipped += 1;
        }
        self.pending = Some(if h.flags & FLAG_END_OF_RUN != 0 {
            Taken::EndOfRun
        } else {
            Taken::Answer {
                seq: h.seq,
                sim_time_ns: h.sim_time_ns,
                publish_time_ns: h.publish_time_ns,
                flags: h.flags,
            }
        });
        Ok(())
    }

    /// What the newest state sample taken since the last call asks for.
    pub fn next_state(&mut self) -> Option<Taken> {
        self.pending.take()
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

    /// The commands for `batch` (the sample [`ControllerNode::take_state`] took last, one
    /// entry per vehicle), in [`ControllerNode::commands`]; their references in
    /// [`ControllerNode::references`].
    pub fn answer(&mut self, batch: &[VehicleState]) -> Answer {
        self.answer_on(&mut Crew::alone(), batch)
    }

    /// [`ControllerNode::answer`], the vehicles' laws computed in chunks shared by `crew` (the
    /// same commands whatever the crew).
    pub fn answer_on(&mut self, crew: &mut Crew, batch: &[VehicleState]) -> Answer {
        let mut commands = std::mem::take(&mut self.commands);
        let answer = self.answer_into(crew, batch, as_uninit(&mut commands));
        self.commands = commands;
        answer
    }

    /// [`ControllerNode::answer_on`], the commands written into `out` (one slot per vehicle,
    /// every one written: a loan of the command service, written in place) instead of the
    /// node's own. The caller stamps the receive, compute and publish times.
    pub fn answer_into(
        &mut self,
        crew: &mut Crew,
        batch: &[VehicleState],
        out: &mut [MaybeUninit<ActuatorCommand>],
    ) -> Answer {
        assert_eq!(
            out.len(),
            self.members.len(),
            "one command slot per vehicle"
        );
        // Only a whole fleet's states are answered (ControllerNode::take_state takes no
        // other): every slot is then written.
        let Some(first) = batch.first().filter(|_| batch.len() == out.len()) else {
            return Answer {
                publish: false,
                held_reference: false,
                then_request: None,
            };
        };
        let h = first.header;
        let k = h.seq;
        let shared = match self.refs.get(k) {
            // A reference counts only for its own tick: same sequence number, same time.
            Some(r) if r.header.sim_time_ns == h.sim_time_ns => {
                self.last_ref = *r;
                self.tracking = true;
                Some(*r)
            }
            _ => {
                self.counts.held_references += 1;
                None
            }
        };
        let action = self.faults.before_publish(k);
        // The command sample's own sequence number, over the samples published (consecutive,
        // so recorders find a lost one; a sample dropped by fault injection is not lost).
        let seq = self.counts.commands_computed - self.faults.dropped;
        let context = AnswerContext {
            tick: k,
            sim_time_ns: h.sim_time_ns,
            flags: h.flags,
            seq,
            vehicles: self.vehicles,
            shared,
            tracking: self.tracking,
            last_ref: self.last_ref,
            poison: action == Action::Poison,
        };
        let faults = &self.faults;
        let whole = Lanes {
            first: 0,
            members: &mut self.members,
            commands: out,
            used: &mut self.used,
            saturated: 0,
            rejected: 0,
            flagged: 0,
            flags: [0; 4],
        };
        let (saturated, rejected, flagged, flags) =
            if crew.threads() == 1 || whole.len() <= MIN_PIECE {
                // One thread: the fleet in one piece.
                let mut lanes = whole;
                lanes.answer(batch, &context, faults);
                (lanes.saturated, lanes.rejected, lanes.flagged, lanes.flags)
            } else {
                let mut pieces = pieces::<_, PIECES>(whole, MIN_PIECE);
                crew.for_each_chunk_mut(&mut pieces, 1, |_, piece| {
                    if let Some(lanes) = &mut piece[0] {
                        lanes.answer(batch, &context, faults);
                    }
                });
                pieces
                    .iter()
                    .flatten()
                    .fold((0, 0, 0, [0; 4]), |(s, r, f, mut n), lanes| {
                        for (a, b) in n.iter_mut().zip(lanes.flags) {
                            *a += b;
                        }
                        (
                            s + lanes.saturated,
                            r + lanes.rejected,
                            f + lanes.flagged,
                            n,
                        )
                    })
            };
        self.counts.saturated_commands += saturated;
        if flagged > 0 {
            *self.counts.health_flagged_commands.get_or_insert(0) += flagged;
            let by_subsystem = self.counts.health_flags.get_or_insert([0; 4]);
            for (a, b) in by_subsystem.iter_mut().zip(flags) {
                *a += b;
            }
            self.counts.first_health_flag_tick.get_or_insert(k);
        }
        self.counts.vehicle_states_rejected += rejected;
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
            publish: action != Action::Drop,
            held_reference: shared.is_none(),
            then_request,
        }
    }

    /// The commands of the last [`ControllerNode::answer`], one per vehicle (the caller stamps
    /// the receive, compute and publish times of the sample).
    pub fn commands(&self) -> &[ActuatorCommand] {
        &self.commands
    }

    /// The same, to stamp.
    pub fn commands_mut(&mut self) -> &mut [ActuatorCommand] {
        &mut self.commands
    }

    /// Whether the references used are kept for [`ControllerNode::references`] (default: yes;
    /// a process that does not log them turns it off).
    pub fn keep_references(&mut self, keep: bool) {
        self.used = if keep {
            vec![ReferenceSample::default(); self.members.len()]
        } else {
            Vec::new()
        };
    }

    /// The references of the last [`ControllerNode::answer`], one per vehicle (the hover point
    /// where the reference was missing); empty when not kept.
    pub fn references(&self) -> &[ReferenceSample] {
        &self.used
    }

    /// Has tracked a reference (a hover then holds its last position).
    pub fn tracking(&self) -> bool {
        self.tracking
    }

    /// The last reference tracked (the shared one, without a vehicle's offset).
    pub fn last_reference(&self) -> &ReferenceSample {
        &self.last_ref
    }

    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// The law of vehicle 0.
    pub fn law(&self) -> &L {
        &self.members[0].law
    }

    /// The law of vehicle 0, for a caller that keeps it (benchmarks).
    pub fn into_law(self) -> L {
        self.members
            .into_iter()
            .next()
            .map(|m| m.law)
            .expect("a node has at least one vehicle")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ControlOutput;
    use shared_types::CONTRACT_VERSION;

    /// A law that answers u1 = the reference's x, so a test sees which reference was used.
    #[derive(Clone)]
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

    fn state_of(k: u64, vehicle: u32, vehicles: u32) -> VehicleState {
        let mut s = VehicleState {
            header: Header::new(k, k * 1_000_000),
            position: [0.5, -0.25, 0.0],
            ..Default::default()
        };
        s.header.version = CONTRACT_VERSION;
        s.header.vehicle = vehicle;
        s.header.vehicles = vehicles;
        s.euler[2] = 0.125;
        s
    }

    fn state(k: u64) -> VehicleState {
        state_of(k, 0, 1)
    }

    fn reference_of(k: u64, x: f64, vehicles: u32) -> ReferenceSample {
        let mut r = ReferenceSample {
            header: Header::new(k, k * 1_000_000),
            position: [x, 0.0, 1.0],
            ..Default::default()
        };
        r.header.version = CONTRACT_VERSION;
        r.header.vehicles = vehicles;
        r
    }

    fn reference(k: u64, x: f64) -> ReferenceSample {
        reference_of(k, x, 1)
    }

    /// Takes state `k` of a one-vehicle fleet and answers it: the answer and the command.
    fn fly(n: &mut ControllerNode<Echo>, k: u64) -> (Answer, ActuatorCommand) {
        let batch = [state(k)];
        n.take_state(&batch).unwrap();
        let Some(Taken::Answer { seq, .. }) = n.next_state() else {
            panic!("state {k} not answered")
        };
        assert_eq!(seq, k);
        let a = n.answer(&batch);
        (a, n.commands()[0])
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
        let (a, c) = fly(&mut n, 7);
        assert_eq!(c.u[0], 7.0);
        assert_eq!(c.state_seq, 7);
        assert_eq!((c.header.vehicle, c.header.vehicles), (0, 1));
        assert!(!a.held_reference && a.publish);
        assert_eq!(a.then_request, None);
        // Past half the lead: the next window is asked for, once.
        let (a, _) = fly(&mut n, 51);
        assert_eq!(
            a.then_request,
            Some(Window {
                from: 100,
                horizon: 151
            })
        );
        assert_eq!(fly(&mut n, 52).0.then_request, None);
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
        let (a, c) = fly(&mut n, 500);
        assert!(a.held_reference);
        assert_eq!(c.u, [0.5, -0.25, 0.0, 0.125]);
        n.on_reference(&reference(501, 3.0)).unwrap();
        assert_eq!(fly(&mut n, 501).1.u[0], 3.0);
        // A gap in the references (the planner stalled): hold the last reference position.
        let (a, c) = fly(&mut n, 502);
        assert!(a.held_reference);
        assert_eq!(c.u, [3.0, 0.0, 1.0, 0.0]);
        assert_eq!(n.counts().held_references, 2);
    }

    #[test]
    fn a_reference_of_another_time_is_not_used() {
        let mut n = ControllerNode::new(Echo, &scenario());
        let mut r = reference(3, 9.0);
        r.header.sim_time_ns += 1;
        n.on_reference(&r).unwrap();
        assert!(fly(&mut n, 3).0.held_reference);
    }

    #[test]
    fn non_finite_samples_are_refused_and_counted() {
        let mut n = ControllerNode::new(Echo, &scenario());
        let mut r = reference(0, 1.0);
        r.jerk[2] = f64::INFINITY;
        n.on_reference(&r).unwrap();
        assert!(!n.has_reference(0));
        assert_eq!(n.counts().rejected_references, 1);
        // A non-finite state entry is answered with a NaN command, which the plant refuses for
        // that vehicle alone.
        let mut s = state(0);
        s.velocity[0] = f64::NAN;
        n.take_state(&[s]).unwrap();
        assert!(matches!(n.next_state(), Some(Taken::Answer { .. })));
        n.answer(&[s]);
        assert!(n.commands()[0].u.iter().all(|u| u.is_nan()));
        assert_eq!(n.counts().vehicle_states_rejected, 1);
        // A sample without its vehicles in order is refused whole.
        n.take_state(&[]).unwrap();
        assert!(matches!(n.next_state(), Some(Taken::Rejected { .. })));
        assert_eq!(n.counts().states_rejected, 1);
        let mut end = state(1);
        end.header.flags |= FLAG_END_OF_RUN;
        n.take_state(&[end]).unwrap();
        assert_eq!(n.next_state(), Some(Taken::EndOfRun));
    }

    #[test]
    fn another_contract_version_or_fleet_size_is_an_error_naming_both() {
        let mut n = ControllerNode::new(Echo, &scenario());
        let mut s = state(0);
        s.header.version = 7;
        let e = n.take_state(&[s]).unwrap_err();
        assert!(e.to_string().contains("v7"), "{e}");
        let mut r = reference(0, 1.0);
        r.header.version = 8;
        assert!(matches!(
            n.on_reference(&r).unwrap_err(),
            Refusal::Version(v) if v.theirs == 8
        ));
        let s = state_of(0, 0, 16);
        let e = n.take_state(&[s]).unwrap_err().to_string();
        assert!(e.contains("16 vehicles") && e.contains("for 1"), "{e}");
    }

    #[test]
    fn gaps_and_skips_are_counted_and_the_newest_state_is_answered() {
        let mut n = ControllerNode::new(Echo, &scenario());
        n.take_state(&[state(0)]).unwrap();
        n.take_state(&[state(1)]).unwrap();
        n.take_state(&[state(4)]).unwrap();
        assert!(matches!(n.next_state(), Some(Taken::Answer { seq: 4, .. })));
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
            let (a, c) = fly(&mut n, k);
            if a.publish {
                seqs.push(c.header.seq);
            }
        }
        assert_eq!(seqs, (0..seqs.len() as u64).collect::<Vec<_>>());
        assert_eq!(
            n.counts().commands_sent + n.counts().fault_dropped_commands,
            9
        );
    }

    #[test]
    fn each_vehicle_flies_the_shared_reference_at_its_offset_and_a_poisoned_one_alone() {
        let mut s = scenario();
        s.faults.command.nan_at = Some(2);
        s.faults.command.vehicles = vec![1];
        let offsets = [[0.0; 3], [0.0, 2.0, 0.0], [0.0, 0.0, -1.5]];
        let mut n = ControllerNode::fleet(offsets.iter().map(|o| (Echo, *o)).collect(), &s);
        for k in 0..10 {
            n.on_reference(&reference_of(k, 10.0 + k as f64, 3))
                .unwrap();
        }
        for k in 0..3 {
            let batch: Vec<_> = (0..3).map(|i| state_of(k, i, 3)).collect();
            n.take_state(&batch).unwrap();
            assert!(matches!(n.next_state(), Some(Taken::Answer { .. })));
            assert!(!n.answer(&batch).held_reference);
            let x = 10.0 + k as f64;
            let c = n.commands();
            assert_eq!(c[0].u[..3], [x, 0.0, 1.0]);
            assert_eq!(c[2].u[..3], [x, 0.0, -0.5]);
            assert_eq!(n.references()[1].position, [x, 2.0, 1.0]);
            if k == 2 {
                assert!(c[1].u[0].is_nan(), "vehicle 1 poisoned at tick 2");
            } else {
                assert_eq!(c[1].u[..3], [x, 2.0, 1.0]);
            }
            for (i, c) in c.iter().enumerate() {
                assert_eq!(
                    (c.header.vehicle, c.header.vehicles, c.state_seq),
                    (i as u32, 3, k)
                );
            }
        }
        // Entries out of order are not this fleet's sample.
        let mut batch: Vec<_> = (0..3).map(|i| state_of(3, i, 3)).collect();
        batch.swap(0, 1);
        n.take_state(&batch).unwrap();
        assert!(matches!(n.next_state(), Some(Taken::Rejected { .. })));
    }

    #[test]
    fn answers_on_a_crew_are_bit_identical_to_answers_on_one_thread() {
        let mut s = scenario();
        s.fleet.vehicles = 40;
        s.faults.command.nan_at = Some(3);
        s.faults.command.vehicles = vec![5];
        let mut one = crate::fleet_from_scenario(&s).unwrap();
        let mut two = one.clone();
        // Writes into slots of its own (as a loan's), and keeps no references.
        let mut three = one.clone();
        three.keep_references(false);
        let mut slots = vec![MaybeUninit::new(ActuatorCommand::default()); 40];
        let mut crew = Crew::with_helper("test-helper", || {}).unwrap();
        for k in 0..200 {
            let r = reference_of(k, 0.01 * k as f64, 40);
            one.on_reference(&r).unwrap();
            two.on_reference(&r).unwrap();
            three.on_reference(&r).unwrap();
        }
        for k in 0..100 {
            let batch: Vec<_> = (0..40u32)
                .map(|i| {
                    let mut st = state_of(k, i, 40);
                    st.position[1] += 0.1 * f64::from(i);
                    st.velocity[0] = 1e-3 * (k as f64) * f64::from(i % 5);
                    if i == 9 && k % 10 == 0 {
                        st.position[2] = f64::NAN;
                    }
                    st
                })
                .collect();
            one.take_state(&batch).unwrap();
            two.take_state(&batch).unwrap();
            assert_eq!(one.next_state(), two.next_state());
            let a = one.answer(&batch);
            let b = two.answer_on(&mut crew, &batch);
            assert_eq!(a, b);
            three.take_state(&batch).unwrap();
            assert!(three.next_state().is_some());
            for slot in slots.iter_mut() {
                slot.write(ActuatorCommand {
                    u: [f64::INFINITY; 4],
                    ..ActuatorCommand::default()
                });
            }
            assert_eq!(three.answer_into(&mut crew, &batch, &mut slots), a);
            // SAFETY: every slot was written above (and again by answer_into).
            let written: Vec<ActuatorCommand> =
                slots.iter().map(|c| unsafe { c.assume_init() }).collect();
            assert_eq!(format!("{:?}", one.commands()), format!("{written:?}"));
            assert!(three.references().is_empty());
            // Part of a fleet is not answered (and nothing is written).
            assert!(
                !three
                    .answer_into(&mut crew, &batch[..39], &mut slots)
                    .publish
            );
            assert_eq!(
                format!("{:?}", one.commands()),
                format!("{:?}", two.commands())
            );
            assert_eq!(
                format!("{:?}", one.references()),
                format!("{:?}", two.references())
            );
        }
        assert_eq!(one.counts(), two.counts());
        assert_eq!(one.counts().vehicle_states_rejected, 10);
        assert!(one.counts().fault_poisoned_commands > 0);
    }
}
