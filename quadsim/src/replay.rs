//! Replay of a flight log through the controller (`quadsim replay`): the recorded states and
//! references are fed, tick by tick, to a controller built from the recorded scenario (or
//! another one), and every command is compared with the recorded one bit for bit.
//!
//! Which ticks are fed ([`plan`]): the controller's law has memory (the integrators, the
//! finite-difference variant, the health monitor's window), so the replay feeds exactly the
//! states the controller answered in the run, in the same order: the ticks of the logged
//! commands. A real-time run's controller may have skipped a state (a newer one was already
//! there): no command was computed for it, so it is not fed. A command the log lost (a hole in
//! the commands' own consecutive numbers) was computed for one of the ticks between its
//! neighbours: those ticks are fed (their states are in the log) but cannot be compared. A tick
//! whose state or reference is not in the log cannot be replayed at all, and is listed. A tick
//! the plant held (its command came late, `/quadsim/cycle` outcome `held`) has its command in
//! the log when it arrived later: it is fed and compared like any other.
//!
//! This module reads and compares; the controller is behind [`Controller`]: the library in
//! process ([`InProcess`]) or the real `controller-proc` over iceoryx2 (the binary's).

use controller::node::{ControllerNode, Taken};
use controller::Backstepping;
use figures::{self, Pen, Series, BLUE, ORANGE, RED};
use flightlog::messages::for_each_message;
use flightlog::{topics, LogError};
use serde_json::Value;
use shared_types::config::Scenario;
use shared_types::{
    health, saturation, ActuatorCommand, Header, ReferenceSample, VehicleState, CONTRACT_VERSION,
    FLAG_LOCKSTEP,
};
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::Path;

/// Errors of a replay.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error("flight log {path}: {what}")]
    Content { path: String, what: String },
    #[error("the recorded scenario of {path} is not valid: {reason}")]
    Scenario { path: String, reason: String },
    #[error("building the controller: {0}")]
    Controller(#[from] controller::ControllerError),
    #[error("the controller refused a replayed sample: {0}")]
    Refused(#[from] runtime::inbox::Refusal),
    #[error("the controller did not answer the state of tick {tick}")]
    NoAnswer { tick: u64 },
    #[error("writing {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("drawing {path}: {reason}")]
    Figure { path: String, reason: String },
    #[error("{0}")]
    Transport(String),
}

/// A command as the log holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedCommand {
    /// The command's own number (consecutive over the commands the controller published).
    pub number: u64,
    /// The tick k of the state it answers.
    pub tick: u64,
    pub sim_time_ns: u64,
    pub u: [f64; 4],
    pub saturation: u32,
    /// The health bits (from `/quadsim/health`; 0 where no message).
    pub health: u32,
    pub lyapunov: [f64; 4],
    pub reference: [f64; 4],
}

/// What a flight log holds for a replay.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// The run's scenario (`/quadsim/run`).
    pub scenario: Scenario,
    /// The contract version of the run (health flags are compared from version 4 on).
    pub contract_version: u64,
    /// "recorded" (the recorder process) or "in-process" (`quadsim sim`).
    pub mode: String,
    pub states: BTreeMap<u64, VehicleState>,
    pub references: BTreeMap<u64, ReferenceSample>,
    /// By number.
    pub commands: Vec<RecordedCommand>,
    /// Ticks whose cycle report says the plant held the previous command.
    pub held: BTreeSet<u64>,
    /// The file was cut short (its writer was killed).
    pub truncated: bool,
}

impl Recorded {
    /// Health flags are in the log (contract version 4 and later).
    pub fn has_health(&self) -> bool {
        self.contract_version >= 4
    }

    /// What of a command this log lets a replay compare.
    pub fn compared(&self) -> Compared {
        Compared {
            health: self.has_health(),
            // The recorder logs the command from the wire; an in-process log (`quadsim sim`)
            // ORs the plant's own rotor-limit flag into each command.
            saturation: if self.mode == "in-process" {
                !saturation::ROTOR_LIMIT
            } else {
                !0
            },
        }
    }

    /// The log holds the states the controller was given: always in a recorded log; an
    /// in-process log holds the true states, which differ from the controller's when
    /// `[plant.state_noise]` is on.
    pub fn states_are_the_controllers(&self) -> bool {
        self.mode != "in-process"
            || self.scenario.plant.state_noise == shared_types::config::StateNoiseConfig::default()
    }
}

/// What [`compare`] compares beyond u, the V's and the reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Compared {
    /// The health bits.
    pub health: bool,
    /// The saturation bits compared.
    pub saturation: u32,
}

impl Compared {
    /// Everything.
    pub const ALL: Compared = Compared {
        health: true,
        saturation: !0,
    };
}

fn number(v: &Value, key: &str) -> f64 {
    v.pointer(key).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

fn xyz(v: &Value, key: &str) -> [f64; 3] {
    ["x", "y", "z"].map(|c| number(v, &format!("{key}/{c}")))
}

fn four(v: &Value, key: &str) -> [f64; 4] {
    ["z", "x", "y", "psi"].map(|c| number(v, &format!("{key}/{c}")))
}

/// Reads the log `path` (and its later segments) for a replay. A fleet log is refused.
pub fn read(path: &Path) -> Result<Recorded, ReplayError> {
    let shown = path.display().to_string();
    let content = |what: String| ReplayError::Content {
        path: shown.clone(),
        what,
    };
    let mut run = Value::Null;
    let mut states = BTreeMap::new();
    let mut references = BTreeMap::new();
    let mut commands: BTreeMap<u64, RecordedCommand> = BTreeMap::new();
    let mut health_bits: BTreeMap<u64, u32> = BTreeMap::new();
    let mut held = BTreeSet::new();
    let mut fleet = false;
    let end = for_each_message(path, |m| {
        let topic = m.topic;
        if topic.starts_with("/quadsim/fleet/") {
            fleet = true;
            return Ok(());
        }
        let wanted = [
            topics::RUN,
            topics::STATE,
            topics::REFERENCE,
            topics::COMMAND,
            topics::CYCLE,
            topics::HEALTH,
        ];
        if !wanted.contains(&topic) {
            return Ok(());
        }
        let Some(v) = m.json()? else {
            return Ok(());
        };
        let seq = v["seq"].as_u64();
        let t_ns = m.log_time;
        match topic {
            topics::RUN if run.is_null() => run = v,
            topics::STATE => {
                let Some(k) = seq else { return Ok(()) };
                let e = &v["euler"];
                let b = &v["body_rates"];
                let rotors: Vec<f64> = v["rotor_speeds"]
                    .as_array()
                    .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
                    .unwrap_or_default();
                let mut rotor_speeds = [f64::NAN; 4];
                for (r, x) in rotor_speeds.iter_mut().zip(rotors) {
                    *r = x;
                }
                states.insert(
                    k,
                    VehicleState {
                        header: state_header(k, t_ns),
                        position: xyz(&v, "/position"),
                        velocity: xyz(&v, "/velocity"),
                        euler: [number(e, "/phi"), number(e, "/theta"), number(e, "/psi")],
                        body_rates: [number(b, "/p"), number(b, "/q"), number(b, "/r")],
                        rotor_speeds,
                    },
                );
            }
            topics::REFERENCE => {
                let Some(k) = seq else { return Ok(()) };
                references.insert(
                    k,
                    ReferenceSample {
                        header: reference_header(k, t_ns),
                        position: xyz(&v, "/position"),
                        velocity: xyz(&v, "/velocity"),
                        acceleration: xyz(&v, "/acceleration"),
                        jerk: xyz(&v, "/jerk"),
                        snap: xyz(&v, "/snap"),
                        psi: [
                            number(&v, "/psi"),
                            number(&v, "/psi_dot"),
                            number(&v, "/psi_ddot"),
                        ],
                    },
                );
            }
            topics::COMMAND => {
                let Some(k) = seq else { return Ok(()) };
                let n = u64::from(m.sequence);
                let r = &v["reference"];
                commands.insert(
                    n,
                    RecordedCommand {
                        number: n,
                        tick: k,
                        sim_time_ns: t_ns,
                        u: ["/u1", "/u2", "/u3", "/u4"].map(|key| number(&v, key)),
                        saturation: v["saturation"].as_u64().unwrap_or(0) as u32,
                        health: 0,
                        lyapunov: four(&v, "/lyapunov"),
                        reference: [
                            number(r, "/x"),
                            number(r, "/y"),
                            number(r, "/z"),
                            number(r, "/psi"),
                        ],
                    },
                );
            }
            topics::CYCLE => {
                if let Some(k) = seq {
                    if v["outcome"] != "on_time" {
                        held.insert(k);
                    }
                }
            }
            topics::HEALTH => {
                if let Some(k) = seq {
                    health_bits.insert(k, v["health"].as_u64().unwrap_or(0) as u32);
                }
            }
            _ => {}
        }
        Ok::<(), ReplayError>(())
    })?;
    let truncated = end.truncated;
    if fleet {
        return Err(content(
            "is a fleet log: quadsim replay replays one-vehicle logs only".into(),
        ));
    }
    if run.is_null() {
        return Err(content(
            "has no /quadsim/run message (not a quadsim log?)".into(),
        ));
    }
    let scenario: Scenario =
        serde_json::from_value(run["scenario"].clone()).map_err(|e| ReplayError::Scenario {
            path: shown.clone(),
            reason: e.to_string(),
        })?;
    // Fault injection is the run's environment, not the controller's law: the replay's
    // controller answers every state (a dropped or delayed command would stall the lockstep).
    let scenario = Scenario {
        faults: Default::default(),
        ..scenario
    };
    scenario.validate().map_err(|e| ReplayError::Scenario {
        path: shown.clone(),
        reason: e.to_string(),
    })?;
    let mut commands: Vec<RecordedCommand> = commands.into_values().collect();
    for c in &mut commands {
        c.health = health_bits.get(&c.tick).copied().unwrap_or(0);
    }
    if commands.is_empty() {
        return Err(content("holds no command".into()));
    }
    Ok(Recorded {
        scenario,
        contract_version: run["contract_version"].as_u64().unwrap_or(0),
        mode: run["mode"].as_str().unwrap_or("?").to_string(),
        states,
        references,
        commands,
        held,
        truncated,
    })
}

/// The header of replayed state k (one vehicle, this binary's contract, lockstep).
pub fn state_header(k: u64, sim_time_ns: u64) -> Header {
    let mut h = Header::new(k, sim_time_ns);
    h.flags = FLAG_LOCKSTEP;
    h.version = CONTRACT_VERSION;
    h
}

/// The header of replayed reference k.
pub fn reference_header(k: u64, sim_time_ns: u64) -> Header {
    Header::new(k, sim_time_ns)
}

/// One tick to feed: the state's tick and, when it can be compared, the recorded command's
/// index in [`Recorded::commands`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    pub tick: u64,
    pub command: Option<usize>,
}

/// The ticks to feed and what could not be replayed or compared.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Plan {
    pub steps: Vec<Step>,
    /// Ticks that could not be replayed: their state or their reference is not in the log.
    pub unreplayable: Vec<u64>,
    /// Commands missing from the log (holes in their numbers): their ticks are fed, not compared.
    pub lost_commands: u64,
    /// Ticks fed without a recorded command to compare with (around a lost command).
    pub uncompared: Vec<u64>,
    /// States the controller did not answer in the run (it skipped them): not fed.
    pub skipped_by_controller: u64,
    /// Ticks the plant held, whose (late) command is in the log: fed and compared.
    pub held_compared: u64,
    /// Ticks the plant held without a command in the log.
    pub held_without_command: u64,
    /// Commands computed on a held (hover) reference in the run: the recorded reference of
    /// their tick is not the one the controller used; fed, not compared.
    pub held_reference: Vec<u64>,
}

/// The reference a command echoes equals the recorded reference of its tick.
fn echoes(c: &RecordedCommand, r: &ReferenceSample) -> bool {
    let used = [r.position[0], r.position[1], r.position[2], r.psi[0]];
    used.iter()
        .zip(&c.reference)
        .all(|(a, b)| a.to_bits() == b.to_bits())
}

/// Which ticks to feed, in order (see the module's documentation).
pub fn plan(rec: &Recorded) -> Plan {
    let mut p = Plan::default();
    let feedable = |k: u64| rec.states.contains_key(&k) && rec.references.contains_key(&k);
    // (number, tick) of the previous command; the run starts before command 0 and tick 0.
    let mut previous: Option<(u64, u64)> = None;
    for (i, c) in rec.commands.iter().enumerate() {
        let (next_number, first_tick) = previous.map_or((0, 0), |(n, k)| (n + 1, k + 1));
        if c.number > next_number {
            // Lost from the log: computed for some of the ticks in between.
            p.lost_commands += c.number - next_number;
            for k in first_tick..c.tick {
                if feedable(k) {
                    p.steps.push(Step {
                        tick: k,
                        command: None,
                    });
                    p.uncompared.push(k);
                } else {
                    p.unreplayable.push(k);
                }
            }
        } else {
            p.skipped_by_controller += c.tick.saturating_sub(first_tick);
        }
        if feedable(c.tick) {
            let compare = echoes(c, &rec.references[&c.tick]);
            if !compare {
                p.held_reference.push(c.tick);
            }
            p.steps.push(Step {
                tick: c.tick,
                command: compare.then_some(i),
            });
        } else {
            p.unreplayable.push(c.tick);
        }
        previous = Some((c.number, c.tick));
    }
    let answered: BTreeSet<u64> = rec.commands.iter().map(|c| c.tick).collect();
    for k in &rec.held {
        if answered.contains(k) {
            p.held_compared += 1;
        } else {
            p.held_without_command += 1;
        }
    }
    p
}

/// A controller that answers replayed states.
pub trait Controller {
    /// The command for `state` (tick k), whose reference is `reference`.
    fn answer(
        &mut self,
        state: &VehicleState,
        reference: &ReferenceSample,
    ) -> Result<ActuatorCommand, ReplayError>;
}

/// The controller library in this process: the same node `controller-proc` runs.
pub struct InProcess {
    node: ControllerNode<Backstepping>,
}

impl InProcess {
    pub fn new(scenario: &Scenario) -> Result<Self, ReplayError> {
        if scenario.fleet.vehicles != 1 {
            return Err(ReplayError::Transport(format!(
                "the scenario flies {} vehicles: quadsim replay replays one",
                scenario.fleet.vehicles
            )));
        }
        Ok(Self {
            node: controller::fleet_from_scenario(scenario)?,
        })
    }
}

impl Controller for InProcess {
    fn answer(
        &mut self,
        state: &VehicleState,
        reference: &ReferenceSample,
    ) -> Result<ActuatorCommand, ReplayError> {
        let k = state.header.seq;
        self.node.on_reference(reference)?;
        self.node.take_state(std::slice::from_ref(state))?;
        match self.node.next_state() {
            Some(Taken::Answer { .. }) => {}
            _ => return Err(ReplayError::NoAnswer { tick: k }),
        }
        self.node.answer(std::slice::from_ref(state));
        self.node
            .commands()
            .first()
            .copied()
            .ok_or(ReplayError::NoAnswer { tick: k })
    }
}

/// The first field where a replayed command differs from the recorded one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Difference {
    pub tick: u64,
    /// Simulation time of the tick, s.
    pub t: f64,
    pub field: &'static str,
    pub recorded: f64,
    pub replayed: f64,
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "tick {} (t = {:.3} s): {} recorded {:e} ({:#018x}), replayed {:e} ({:#018x})",
            self.tick,
            self.t,
            self.field,
            self.recorded,
            self.recorded.to_bits(),
            self.replayed,
            self.replayed.to_bits()
        )
    }
}

/// The fields compared, in order, as (name, recorded, replayed).
fn fields(
    rec: &RecordedCommand,
    got: &ActuatorCommand,
    what: Compared,
) -> [(&'static str, f64, f64); 14] {
    let health = if what.health {
        (f64::from(rec.health), f64::from(got.health))
    } else {
        (0.0, 0.0)
    };
    [
        ("u1", rec.u[0], got.u[0]),
        ("u2", rec.u[1], got.u[1]),
        ("u3", rec.u[2], got.u[2]),
        ("u4", rec.u[3], got.u[3]),
        (
            "saturation",
            f64::from(rec.saturation & what.saturation),
            f64::from(got.saturation & what.saturation),
        ),
        ("health", health.0, health.1),
        ("V_z", rec.lyapunov[0], got.lyapunov[0]),
        ("V_x", rec.lyapunov[1], got.lyapunov[1]),
        ("V_y", rec.lyapunov[2], got.lyapunov[2]),
        ("V_psi", rec.lyapunov[3], got.lyapunov[3]),
        ("x_ref", rec.reference[0], got.reference[0]),
        ("y_ref", rec.reference[1], got.reference[1]),
        ("z_ref", rec.reference[2], got.reference[2]),
        ("psi_ref", rec.reference[3], got.reference[3]),
    ]
}

/// Compares bit for bit (so that -0.0 differs from 0.0 and a NaN shows).
pub fn compare(rec: &RecordedCommand, got: &ActuatorCommand, what: Compared) -> Option<Difference> {
    fields(rec, got, what)
        .into_iter()
        .find(|(_, a, b)| a.to_bits() != b.to_bits())
        .map(|(field, recorded, replayed)| Difference {
            tick: rec.tick,
            t: rec.sim_time_ns as f64 * 1e-9,
            field,
            recorded,
            replayed,
        })
}

/// What a replay did.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    /// Ticks fed.
    pub replayed: u64,
    /// Commands compared.
    pub compared: u64,
    /// Compared commands that differed.
    pub differing: u64,
    pub first_difference: Option<Difference>,
    /// Every replayed command with its step (when kept).
    pub commands: Vec<(Step, ActuatorCommand)>,
}

/// Feeds the plan's steps to `controller`. `stop_at_difference`: stop at the first difference;
/// `keep`: keep every replayed command (for the CSV and the figures).
pub fn run(
    rec: &Recorded,
    plan: &Plan,
    controller: &mut dyn Controller,
    stop_at_difference: bool,
    keep: bool,
) -> Result<Outcome, ReplayError> {
    let mut out = Outcome::default();
    let what = rec.compared();
    for step in &plan.steps {
        let (Some(state), Some(reference)) =
            (rec.states.get(&step.tick), rec.references.get(&step.tick))
        else {
            continue;
        };
        let got = controller.answer(state, reference)?;
        out.replayed += 1;
        if let Some(i) = step.command {
            out.compared += 1;
            if let Some(d) = compare(&rec.commands[i], &got, what) {
                out.differing += 1;
                out.first_difference.get_or_insert(d);
                if stop_at_difference {
                    if keep {
                        out.commands.push((*step, got));
                    }
                    return Ok(out);
                }
            }
        }
        if keep {
            out.commands.push((*step, got));
        }
    }
    Ok(out)
}

/// Writes the replayed commands as CSV: tick, t, the replayed u1..u4, saturation, health and
/// V's, and the recorded u1..u4 where compared (empty otherwise).
pub fn write_csv(path: &Path, rec: &Recorded, out: &Outcome) -> Result<(), ReplayError> {
    let io = |source| ReplayError::Write {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(
        w,
        "tick,t,u1,u2,u3,u4,saturation,health,v_z,v_x,v_y,v_psi,recorded_u1,recorded_u2,recorded_u3,recorded_u4"
    )
    .map_err(io)?;
    for (step, c) in &out.commands {
        write!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            step.tick,
            c.header.sim_time_ns as f64 * 1e-9,
            c.u[0],
            c.u[1],
            c.u[2],
            c.u[3],
            c.saturation,
            c.health,
            c.lyapunov[0],
            c.lyapunov[1],
            c.lyapunov[2],
            c.lyapunov[3]
        )
        .map_err(io)?;
        match step.command.map(|i| rec.commands[i].u) {
            Some(u) => writeln!(w, ",{},{},{},{}", u[0], u[1], u[2], u[3]),
            None => writeln!(w, ",,,,"),
        }
        .map_err(io)?;
    }
    w.flush().map_err(io)
}

fn figure_error(path: &Path, e: impl std::fmt::Display) -> ReplayError {
    ReplayError::Figure {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// The comparison figure: recorded and replayed u1..u4 against time (left) and their
/// difference (right).
pub fn write_comparison_figure(
    path: &Path,
    rec: &Recorded,
    out: &Outcome,
    title: &str,
) -> Result<(), ReplayError> {
    let pairs: Vec<(f64, [f64; 4], [f64; 4])> = out
        .commands
        .iter()
        .filter_map(|(step, c)| {
            step.command.map(|i| {
                let r = &rec.commands[i];
                (r.sim_time_ns as f64 * 1e-9, r.u, c.u)
            })
        })
        .collect();
    let t = figures::time_extent(pairs.iter().map(|p| p.0));
    let names = ["u1 [N]", "u2 [N]", "u3 [N]", "u4 [N m]"];
    figures::write_png(path, (1800, 1600), |root| {
        let area = figures::captioned(
            root,
            &figures::caption("Replay: recorded and replayed commands", title),
        )?;
        let panels = area.split_evenly((4, 2));
        for (i, name) in names.iter().enumerate() {
            let recorded = Series::of_points("recorded", pairs.len(), Pen::solid(BLUE, 4), |j| {
                (pairs[j].0, pairs[j].1[i])
            });
            let replayed =
                Series::of_points("replayed", pairs.len(), Pen::dashed(ORANGE, 2), |j| {
                    (pairs[j].0, pairs[j].2[i])
                });
            figures::time_panel(
                &panels[2 * i],
                &format!("u{}", i + 1),
                name,
                t.clone(),
                &[recorded, replayed],
            )?;
            let difference = Series::of_points(
                "replayed - recorded",
                pairs.len(),
                Pen::solid(RED, 2),
                |j| (pairs[j].0, pairs[j].2[i] - pairs[j].1[i]),
            );
            figures::time_panel(
                &panels[2 * i + 1],
                &format!("u{} difference", i + 1),
                name,
                t.clone(),
                &[difference],
            )?;
        }
        Ok(())
    })
    .map_err(|e| figure_error(path, e))
}

/// The Lyapunov figure: log10 V of each subsystem against time, recorded (and replayed when
/// given), with the ticks the health monitor flagged drawn over them in red.
pub fn write_lyapunov_figure(
    path: &Path,
    rec: &Recorded,
    replayed: Option<&Outcome>,
    title: &str,
) -> Result<(), ReplayError> {
    let c = &rec.commands;
    let secs = |ns: u64| ns as f64 * 1e-9;
    let t = figures::time_extent(c.iter().map(|c| secs(c.sim_time_ns)));
    let log10 = |v: f64| if v > 0.0 { v.log10() } else { f64::NAN };
    figures::write_png(path, (1800, 1600), |root| {
        let area = figures::captioned(
            root,
            &figures::caption("Lyapunov functions and health flags", title),
        )?;
        let panels = area.split_evenly((4, 1));
        for (i, name) in health::NAMES.iter().enumerate() {
            let bit = health::SUBSYSTEMS[i];
            let mut series = vec![
                Series::of_points("V recorded", c.len(), Pen::solid(BLUE, 3), |j| {
                    (secs(c[j].sim_time_ns), log10(c[j].lyapunov[i]))
                }),
                Series::of_points("flagged (recorded)", c.len(), Pen::solid(RED, 6), |j| {
                    let v = if c[j].health & bit != 0 {
                        log10(c[j].lyapunov[i])
                    } else {
                        f64::NAN
                    };
                    (secs(c[j].sim_time_ns), v)
                }),
            ];
            if let Some(out) = replayed {
                let r = &out.commands;
                series.push(Series::of_points(
                    "V replayed",
                    r.len(),
                    Pen::dashed(ORANGE, 2),
                    |j| (secs(r[j].1.header.sim_time_ns), log10(r[j].1.lyapunov[i])),
                ));
                series.push(Series::of_points(
                    "flagged (replayed)",
                    r.len(),
                    Pen::solid(figures::PURPLE, 4),
                    |j| {
                        let v = if r[j].1.health & bit != 0 {
                            log10(r[j].1.lyapunov[i])
                        } else {
                            f64::NAN
                        };
                        (secs(r[j].1.header.sim_time_ns), v)
                    },
                ));
            }
            figures::time_panel(
                &panels[i],
                &format!("V_{name}"),
                "log10 V",
                t.clone(),
                &series,
            )?;
        }
        Ok(())
    })
    .map_err(|e| figure_error(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recorded(commands: &[(u64, u64)], states: &[u64]) -> Recorded {
        let mut rec = Recorded {
            scenario: Scenario::paper(),
            contract_version: u64::from(CONTRACT_VERSION),
            mode: "recorded".into(),
            states: BTreeMap::new(),
            references: BTreeMap::new(),
            commands: Vec::new(),
            held: BTreeSet::new(),
            truncated: false,
        };
        for &k in states {
            rec.states.insert(k, VehicleState::default());
            rec.references.insert(k, ReferenceSample::default());
        }
        for &(n, k) in commands {
            rec.commands.push(RecordedCommand {
                number: n,
                tick: k,
                sim_time_ns: k * 1_000_000,
                u: [0.0; 4],
                saturation: 0,
                health: 0,
                lyapunov: [0.0; 4],
                reference: [0.0; 4],
            });
        }
        rec
    }

    #[test]
    fn the_plan_feeds_the_answered_ticks_skips_the_skipped_and_lists_what_is_missing() {
        // Commands 0..=5 for ticks 0, 1, 3 (tick 2 skipped by the controller), then command 3
        // lost (for tick 4 or 5), command 4 for tick 6 whose state is missing, 5 for tick 7.
        let rec = recorded(
            &[(0, 0), (1, 1), (2, 3), (4, 6), (5, 7)],
            &[0, 1, 2, 3, 4, 5, 7],
        );
        let p = plan(&rec);
        let fed: Vec<(u64, bool)> = p
            .steps
            .iter()
            .map(|s| (s.tick, s.command.is_some()))
            .collect();
        assert_eq!(
            fed,
            [
                (0, true),
                (1, true),
                (3, true),
                (4, false),
                (5, false),
                (7, true)
            ]
        );
        assert_eq!(p.skipped_by_controller, 1);
        assert_eq!(p.lost_commands, 1);
        assert_eq!(p.uncompared, [4, 5]);
        assert_eq!(p.unreplayable, [6]);
    }

    #[test]
    fn a_command_computed_on_a_held_reference_is_fed_but_not_compared() {
        let mut rec = recorded(&[(0, 0), (1, 1)], &[0, 1]);
        rec.commands[1].reference[0] = 0.25;
        rec.held.insert(1);
        let p = plan(&rec);
        assert_eq!(p.held_reference, [1]);
        assert_eq!(p.steps[1].command, None);
        assert_eq!(p.held_compared, 1);
    }

    #[test]
    fn comparison_is_bit_for_bit_and_names_the_first_field() {
        let rec = recorded(&[(0, 7)], &[7]).commands[0];
        let mut got = ActuatorCommand::default();
        assert_eq!(compare(&rec, &got, Compared::ALL), None);
        got.lyapunov[2] = -0.0;
        let d = compare(&rec, &got, Compared::ALL).unwrap();
        assert_eq!((d.tick, d.field), (7, "V_y"));
        got.u[3] = 1e-300;
        assert_eq!(compare(&rec, &got, Compared::ALL).unwrap().field, "u4");
        let flagged = ActuatorCommand {
            health: health::LYAPUNOV_X,
            ..ActuatorCommand::default()
        };
        assert_eq!(
            compare(&rec, &flagged, Compared::ALL).unwrap().field,
            "health"
        );
        let without_health = Compared {
            health: false,
            ..Compared::ALL
        };
        assert_eq!(compare(&rec, &flagged, without_health), None);
        // An in-process log's plant-set rotor-limit bit is not compared.
        let clipped = ActuatorCommand {
            saturation: saturation::ROTOR_LIMIT,
            ..ActuatorCommand::default()
        };
        assert_eq!(
            compare(&rec, &clipped, Compared::ALL).unwrap().field,
            "saturation"
        );
        let in_process = Compared {
            saturation: !saturation::ROTOR_LIMIT,
            ..Compared::ALL
        };
        assert_eq!(compare(&rec, &clipped, in_process), None);
    }
}
