//! Reading a flight log back (any run's `flight.mcap`, finished or cut short by a kill).

use super::messages::{for_each_message, Message};
use super::{topics, LogError};
use serde_json::Value;
use shared_types::trajectory::Row;
use std::collections::BTreeMap;
use std::path::Path;

/// A tree's footprint: an axis-aligned rectangle in the x-y plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tree {
    /// Centre (x, y), m.
    pub centre: [f64; 2],
    /// Size (along x, along y), m.
    pub size: [f64; 2],
}

impl From<&planner::Tree> for Tree {
    fn from(t: &planner::Tree) -> Self {
        Self {
            centre: t.centre,
            size: t.size,
        }
    }
}

/// A gap recorded in `/quadsim/gap`.
#[derive(Debug, Clone, PartialEq)]
pub struct Gap {
    pub topic: String,
    pub expected_seq: u64,
    pub received_seq: u64,
    pub missing: u64,
}

/// What a flight log holds, decoded.
#[derive(Debug, Clone, Default)]
pub struct Flight {
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Lowest and highest MCAP sequence number per topic (completeness: `hi - lo + 1`
    /// messages were sent on a topic numbered consecutively).
    pub sequences: BTreeMap<String, (u64, u64)>,
    /// The trajectory.csv rows: state k with the command applied after it.
    pub rows: Vec<Row>,
    pub trees: Vec<Tree>,
    /// Reference path in the x-y plane (from `/scene/path`).
    pub path: Vec<[f64; 2]>,
    /// Per-cycle latencies in us: round trip, plant wake jitter, deadline slack.
    pub round_trip_us: Vec<f64>,
    pub wake_jitter_us: Vec<f64>,
    pub deadline_slack_us: Vec<f64>,
    pub gaps: Vec<Gap>,
    /// The readings the sensor samples of [`topics::SENSORS`] held, by kind (`imu`,
    /// `barometer`, `magnetometer`, `fix`).
    pub sensor_readings: BTreeMap<String, u64>,
    /// Statuses of [`topics::ESTIMATE_STATUS`] that carry the estimate's error against the
    /// true state.
    pub estimation_errors: u64,
    /// The run description of `/quadsim/run`.
    pub run: Value,
    /// The file had no summary (its writer was killed); `read_error` says where it stopped.
    pub truncated: bool,
    pub read_error: Option<String>,
}

fn f(v: &Value, key: &str) -> f64 {
    v.pointer(key).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

fn xyz(v: &Value, key: &str) -> [f64; 3] {
    [
        f(v, &format!("{key}/x")),
        f(v, &format!("{key}/y")),
        f(v, &format!("{key}/z")),
    ]
}

#[derive(Clone, Copy)]
struct StateRec {
    t: f64,
    position: [f64; 3],
    euler: [f64; 3],
}

#[derive(Clone, Copy)]
struct CommandRec {
    reference: [f64; 4],
    u: [f64; 4],
}

/// Reads the log `path` and its later segments (`flight.001.mcap`, ... see
/// [`super::segments`]) as one; a file cut short is read up to its last complete chunk.
pub fn read_flight(path: &Path) -> Result<Flight, LogError> {
    let mut flight = Flight::default();
    let mut states: BTreeMap<u64, StateRec> = BTreeMap::new();
    let mut commands: BTreeMap<u64, CommandRec> = BTreeMap::new();
    let mut outcomes: BTreeMap<u64, bool> = BTreeMap::new();
    // Path messages by their index: every segment repeats the ones its window overlaps.
    let mut path_parts: BTreeMap<u64, Vec<[f64; 2]>> = BTreeMap::new();
    let end = for_each_message(path, |m| {
        read_message(
            m,
            &mut flight,
            &mut states,
            &mut commands,
            &mut outcomes,
            &mut path_parts,
        )
    })?;
    flight.truncated = end.truncated;
    flight.read_error = end.read_error;
    // Path parts in order; each repeats the previous one's last point.
    for points in path_parts.values() {
        let skip = usize::from(!flight.path.is_empty());
        flight.path.extend(points.iter().skip(skip));
    }
    // Rows: every state whose cycle was settled, with the command held after it.
    let mut held = CommandRec {
        reference: [0.0; 4],
        u: [0.0; 4],
    };
    for (seq, applied) in &outcomes {
        let Some(s) = states.get(seq) else { continue };
        if *applied {
            if let Some(c) = commands.get(seq) {
                held = *c;
            }
        }
        flight.rows.push(Row {
            t: s.t,
            position: s.position,
            euler: s.euler,
            reference: held.reference,
            u: held.u,
        });
    }
    Ok(flight)
}

fn read_message(
    m: Message<'_>,
    flight: &mut Flight,
    states: &mut BTreeMap<u64, StateRec>,
    commands: &mut BTreeMap<u64, CommandRec>,
    outcomes: &mut BTreeMap<u64, bool>,
    path_parts: &mut BTreeMap<u64, Vec<[f64; 2]>>,
) -> Result<(), LogError> {
    let topic = m.topic.to_string();
    *flight.counts.entry(topic.clone()).or_insert(0) += 1;
    let seq = u64::from(m.sequence);
    flight
        .sequences
        .entry(topic.clone())
        .and_modify(|(lo, hi)| {
            *lo = (*lo).min(seq);
            *hi = (*hi).max(seq);
        })
        .or_insert((seq, seq));
    // The topics the flight is made of. The fleet topics are read by [`visit_fleet`]; the
    // fleet's 3D view is large and holds nothing the flight needs, nor do the others.
    const READ: [&str; 9] = [
        topics::STATE,
        topics::COMMAND,
        topics::CYCLE,
        topics::GAP,
        topics::SCENE,
        topics::PATH,
        topics::SENSORS,
        topics::ESTIMATE_STATUS,
        topics::RUN,
    ];
    if !READ.contains(&topic.as_str()) {
        return Ok(());
    }
    let Some(v) = m.json()? else {
        return Ok(());
    };
    match topic.as_str() {
        topics::STATE => {
            let seq = v["seq"].as_u64().unwrap_or(0);
            let e = &v["euler"];
            states.insert(
                seq,
                StateRec {
                    t: f(&v, "/t"),
                    position: xyz(&v, "/position"),
                    euler: [f(e, "/phi"), f(e, "/theta"), f(e, "/psi")],
                },
            );
        }
        topics::COMMAND => {
            let seq = v["seq"].as_u64().unwrap_or(0);
            let r = &v["reference"];
            commands.insert(
                seq,
                CommandRec {
                    reference: [f(r, "/x"), f(r, "/y"), f(r, "/z"), f(r, "/psi")],
                    u: [f(&v, "/u1"), f(&v, "/u2"), f(&v, "/u3"), f(&v, "/u4")],
                },
            );
        }
        topics::CYCLE => {
            let seq = v["seq"].as_u64().unwrap_or(0);
            outcomes.insert(seq, v["outcome"] == "on_time");
            for (key, list) in [
                ("round_trip_us", &mut flight.round_trip_us),
                ("wake_jitter_us", &mut flight.wake_jitter_us),
                ("deadline_slack_us", &mut flight.deadline_slack_us),
            ] {
                if let Some(x) = v[key].as_f64() {
                    list.push(x);
                }
            }
        }
        topics::GAP => flight.gaps.push(Gap {
            topic: v["topic"].as_str().unwrap_or("?").to_string(),
            expected_seq: v["expected_seq"].as_u64().unwrap_or(0),
            received_seq: v["received_seq"].as_u64().unwrap_or(0),
            missing: v["missing"].as_u64().unwrap_or(0),
        }),
        topics::SCENE => {
            if let Some(trees) = v["trees"].as_array() {
                flight.trees = trees
                    .iter()
                    .map(|t| Tree {
                        centre: [f(t, "/centre/x"), f(t, "/centre/y")],
                        size: [f(t, "/size/x"), f(t, "/size/y")],
                    })
                    .collect();
            }
        }
        topics::PATH => {
            if let Some(points) = v
                .pointer("/entities/0/lines/0/points")
                .and_then(Value::as_array)
            {
                path_parts.insert(
                    u64::from(m.sequence),
                    points.iter().map(|p| [f(p, "/x"), f(p, "/y")]).collect(),
                );
            }
        }
        topics::SENSORS => {
            for name in v["present"].as_array().into_iter().flatten() {
                let name = name.as_str().unwrap_or("?").to_string();
                *flight.sensor_readings.entry(name).or_insert(0) += 1;
            }
        }
        topics::ESTIMATE_STATUS => {
            flight.estimation_errors += u64::from(v.get("position_error").is_some());
        }
        // The first segment's run description (later ones add their index).
        topics::RUN if flight.run.is_null() => flight.run = v,
        _ => {}
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The fleet topics (protobuf, see [`super::fleet`])

use super::fleet::{self, field, wire_type};

/// One vehicle's entry of a `quadsim.FleetState`, in the units of the wire sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StateEntry {
    pub vehicle: u32,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub euler: [f64; 3],
    pub body_rates: [f64; 3],
    pub rotor_speeds: [f64; 4],
}

/// One tick of the fleet's states.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FleetState {
    pub seq: u64,
    /// Simulation time, s.
    pub t: f64,
    /// Fleet size of the log.
    pub vehicles: u32,
    pub entries: Vec<StateEntry>,
}

/// One vehicle's entry of a `quadsim.FleetCommand`; the arrays are ordered as in
/// `ActuatorCommand` (`lyapunov` V_z, V_x, V_y, V_psi; `reference` x, y, z, psi).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CommandEntry {
    pub vehicle: u32,
    pub state_seq: u64,
    pub u: [f64; 4],
    pub saturation: u32,
    pub lyapunov: [f64; 4],
    pub reference: [f64; 4],
    /// Whether the plant applied the command on time; None when the recorder did not learn it.
    pub applied: Option<bool>,
}

/// One tick of the fleet's commands; `seq` is the commands' own number.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FleetCommand {
    pub seq: u64,
    pub t: f64,
    pub vehicles: u32,
    pub entries: Vec<CommandEntry>,
}

/// One vehicle's entry of a `quadsim.FleetCycle`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CycleEntry {
    pub vehicle: u32,
    /// Outcome `on_time` (else `held`: the plant held the previous command).
    pub on_time: bool,
    /// The command applied over the cycle (u1..u4).
    pub applied_u: [f64; 4],
}

/// One tick's cycle reports: the fleet's durations (us, None when not measured) and cumulative
/// counts, an entry per vehicle.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FleetCycle {
    pub seq: u64,
    pub t: f64,
    pub vehicles: u32,
    pub round_trip_us: Option<f64>,
    pub wake_jitter_us: Option<f64>,
    pub deadline_slack_us: Option<f64>,
    pub host_stalls: u64,
    pub loop_misses: u64,
    pub slips: u64,
    pub entries: Vec<CycleEntry>,
}

/// A decoded message of a fleet topic.
#[derive(Debug, Clone, PartialEq)]
pub enum FleetMessage {
    State(FleetState),
    Command(FleetCommand),
    Cycle(FleetCycle),
}

/// One field read off the protobuf wire.
#[derive(Debug, Clone, Copy)]
enum Wire<'a> {
    Varint(u64),
    Fixed64(u64),
    Len(&'a [u8]),
    /// Skipped: no fleet field is 32-bit fixed.
    Fixed32,
}

/// The fields of one protobuf message, in wire order.
struct Fields<'a> {
    buf: &'a [u8],
    message: &'static str,
}

fn decode_error(message: &'static str, reason: impl Into<String>) -> LogError {
    LogError::Decode {
        message,
        reason: reason.into(),
    }
}

impl<'a> Fields<'a> {
    fn new(buf: &'a [u8], message: &'static str) -> Self {
        Self { buf, message }
    }

    fn error(&self, reason: impl Into<String>) -> LogError {
        decode_error(self.message, reason)
    }

    fn varint(&mut self) -> Result<u64, LogError> {
        let mut v = 0u64;
        for i in 0..10 {
            let Some((&b, rest)) = self.buf.split_first() else {
                return Err(self.error("a varint runs past the end"));
            };
            self.buf = rest;
            v |= u64::from(b & 0x7f) << (7 * i);
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err(self.error("a varint is longer than 10 bytes"))
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], LogError> {
        if n > self.buf.len() {
            return Err(self.error("a field runs past the end"));
        }
        let (head, rest) = self.buf.split_at(n);
        self.buf = rest;
        Ok(head)
    }

    /// The next field (number and value), None at the end of the message.
    fn next_field(&mut self) -> Option<Result<(u32, Wire<'a>), LogError>> {
        if self.buf.is_empty() {
            return None;
        }
        Some(self.read_field())
    }

    fn read_field(&mut self) -> Result<(u32, Wire<'a>), LogError> {
        let key = self.varint()?;
        let number = u32::try_from(key >> 3).map_err(|_| self.error("field number too large"))?;
        let value = match (key & 7) as u8 {
            wire_type::VARINT => Wire::Varint(self.varint()?),
            wire_type::FIXED64 => {
                Wire::Fixed64(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
            }
            wire_type::LEN => {
                let n = self.varint()?;
                let n = usize::try_from(n).map_err(|_| self.error("length too large"))?;
                Wire::Len(self.take(n)?)
            }
            wire_type::FIXED32 => {
                self.take(4)?;
                Wire::Fixed32
            }
            other => return Err(self.error(format!("field {number}: wire type {other}"))),
        };
        Ok((number, value))
    }
}

/// Reads every field of `buf` with `on_field`; a field `on_field` does not know is skipped (a
/// newer writer may add fields).
fn each_field<'a>(
    buf: &'a [u8],
    message: &'static str,
    mut on_field: impl FnMut(u32, Wire<'a>) -> Result<(), LogError>,
) -> Result<(), LogError> {
    let mut fields = Fields::new(buf, message);
    while let Some(f) = fields.next_field() {
        let (number, value) = f?;
        on_field(number, value)?;
    }
    Ok(())
}

fn wrong(message: &'static str, number: u32, value: Wire<'_>) -> LogError {
    decode_error(
        message,
        format!("field {number} has the wrong wire type ({value:?})"),
    )
}

fn as_f64(message: &'static str, number: u32, value: Wire<'_>) -> Result<f64, LogError> {
    match value {
        Wire::Fixed64(bits) => Ok(f64::from_bits(bits)),
        other => Err(wrong(message, number, other)),
    }
}

fn as_u64(message: &'static str, number: u32, value: Wire<'_>) -> Result<u64, LogError> {
    match value {
        Wire::Varint(v) => Ok(v),
        other => Err(wrong(message, number, other)),
    }
}

fn as_u32(message: &'static str, number: u32, value: Wire<'_>) -> Result<u32, LogError> {
    // A uint32 is a varint truncated to 32 bits, as every protobuf reader takes it.
    Ok(as_u64(message, number, value)? as u32)
}

fn as_bytes<'a>(message: &'static str, number: u32, value: Wire<'a>) -> Result<&'a [u8], LogError> {
    match value {
        Wire::Len(b) => Ok(b),
        other => Err(wrong(message, number, other)),
    }
}

/// A message of N doubles numbered 1..=N (`Vector3`, `Euler`, `Rates`, `XyzPsi`), in field
/// number order.
fn doubles<const N: usize>(message: &'static str, buf: &[u8]) -> Result<[f64; N], LogError> {
    let mut out = [0.0; N];
    each_field(buf, message, |number, value| {
        if (1..=N as u32).contains(&number) {
            out[number as usize - 1] = as_f64(message, number, value)?;
        }
        Ok(())
    })?;
    Ok(out)
}

/// The head shared by the fleet messages: true when `number` was one of its fields.
fn head(
    message: &'static str,
    number: u32,
    value: Wire<'_>,
    seq: &mut u64,
    t: &mut f64,
    vehicles: &mut u32,
) -> Result<bool, LogError> {
    match number {
        field::fleet::SEQ => *seq = as_u64(message, number, value)?,
        field::fleet::T => *t = as_f64(message, number, value)?,
        field::fleet::VEHICLES => *vehicles = as_u32(message, number, value)?,
        _ => return Ok(false),
    }
    Ok(true)
}

fn decode_state_entry(buf: &[u8]) -> Result<StateEntry, LogError> {
    use field::vehicle_state::*;
    const M: &str = "quadsim.VehicleState";
    let mut e = StateEntry::default();
    let mut rotors = 0usize;
    each_field(buf, M, |number, value| {
        match number {
            VEHICLE => e.vehicle = as_u32(M, number, value)?,
            POSITION => e.position = doubles(M, as_bytes(M, number, value)?)?,
            VELOCITY => e.velocity = doubles(M, as_bytes(M, number, value)?)?,
            EULER => e.euler = doubles(M, as_bytes(M, number, value)?)?,
            BODY_RATES => e.body_rates = doubles(M, as_bytes(M, number, value)?)?,
            ROTOR_SPEEDS => {
                // Packed (one length-delimited run) or one double per field: readers take both.
                let mut push = |bits: u64| {
                    let slot = e.rotor_speeds.get_mut(rotors).ok_or_else(|| {
                        decode_error(M, "more than four rotor speeds".to_string())
                    })?;
                    *slot = f64::from_bits(bits);
                    rotors += 1;
                    Ok::<(), LogError>(())
                };
                match value {
                    Wire::Fixed64(bits) => push(bits)?,
                    Wire::Len(b) if b.len() % 8 == 0 => {
                        for chunk in b.chunks_exact(8) {
                            push(u64::from_le_bytes(chunk.try_into().unwrap()))?;
                        }
                    }
                    other => return Err(wrong(M, number, other)),
                }
            }
            _ => {}
        }
        Ok(())
    })?;
    Ok(e)
}

/// Decodes a `quadsim.FleetState`.
pub fn decode_fleet_state(buf: &[u8]) -> Result<FleetState, LogError> {
    const M: &str = fleet::names::FLEET_STATE;
    let mut m = FleetState::default();
    each_field(buf, M, |number, value| {
        if !head(M, number, value, &mut m.seq, &mut m.t, &mut m.vehicles)?
            && number == field::fleet_state::ENTRIES
        {
            m.entries
                .push(decode_state_entry(as_bytes(M, number, value)?)?);
        }
        Ok(())
    })?;
    Ok(m)
}

fn decode_command_entry(buf: &[u8]) -> Result<CommandEntry, LogError> {
    use field::command::*;
    const M: &str = "quadsim.Command";
    let mut e = CommandEntry::default();
    each_field(buf, M, |number, value| {
        match number {
            VEHICLE => e.vehicle = as_u32(M, number, value)?,
            STATE_SEQ => e.state_seq = as_u64(M, number, value)?,
            U1..=U4 => e.u[(number - U1) as usize] = as_f64(M, number, value)?,
            SATURATION => e.saturation = as_u32(M, number, value)?,
            LYAPUNOV => e.lyapunov = doubles(M, as_bytes(M, number, value)?)?,
            REFERENCE => {
                // XyzPsi is keyed z, x, y, psi; the reference is (x, y, z, psi).
                let [z, x, y, psi] = doubles(M, as_bytes(M, number, value)?)?;
                e.reference = [x, y, z, psi];
            }
            APPLIED => e.applied = Some(as_u64(M, number, value)? != 0),
            _ => {}
        }
        Ok(())
    })?;
    Ok(e)
}

/// Decodes a `quadsim.FleetCommand`.
pub fn decode_fleet_command(buf: &[u8]) -> Result<FleetCommand, LogError> {
    const M: &str = fleet::names::FLEET_COMMAND;
    let mut m = FleetCommand::default();
    each_field(buf, M, |number, value| {
        if !head(M, number, value, &mut m.seq, &mut m.t, &mut m.vehicles)?
            && number == field::fleet_command::ENTRIES
        {
            m.entries
                .push(decode_command_entry(as_bytes(M, number, value)?)?);
        }
        Ok(())
    })?;
    Ok(m)
}

fn decode_cycle_entry(buf: &[u8]) -> Result<CycleEntry, LogError> {
    use field::cycle_entry::*;
    const M: &str = "quadsim.CycleEntry";
    let mut e = CycleEntry::default();
    each_field(buf, M, |number, value| {
        match number {
            VEHICLE => e.vehicle = as_u32(M, number, value)?,
            OUTCOME => e.on_time = as_bytes(M, number, value)? == fleet::ON_TIME.as_bytes(),
            U1..=U4 => e.applied_u[(number - U1) as usize] = as_f64(M, number, value)?,
            _ => {}
        }
        Ok(())
    })?;
    Ok(e)
}

/// Decodes a `quadsim.FleetCycle`.
pub fn decode_fleet_cycle(buf: &[u8]) -> Result<FleetCycle, LogError> {
    use field::fleet_cycle::*;
    const M: &str = fleet::names::FLEET_CYCLE;
    let mut m = FleetCycle::default();
    each_field(buf, M, |number, value| {
        if head(M, number, value, &mut m.seq, &mut m.t, &mut m.vehicles)? {
            return Ok(());
        }
        match number {
            ROUND_TRIP_US => m.round_trip_us = Some(as_f64(M, number, value)?),
            WAKE_JITTER_US => m.wake_jitter_us = Some(as_f64(M, number, value)?),
            DEADLINE_SLACK_US => m.deadline_slack_us = Some(as_f64(M, number, value)?),
            HOST_STALLS => m.host_stalls = as_u64(M, number, value)?,
            LOOP_MISSES => m.loop_misses = as_u64(M, number, value)?,
            SLIPS => m.slips = as_u64(M, number, value)?,
            ENTRIES => m
                .entries
                .push(decode_cycle_entry(as_bytes(M, number, value)?)?),
            _ => {}
        }
        Ok(())
    })?;
    Ok(m)
}

/// How far a read of the fleet topics went.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FleetRead {
    /// Fleet messages decoded.
    pub messages: u64,
    /// A file had no summary or stopped mid-chunk (its writer was killed); `read_error` says
    /// where the read stopped.
    pub truncated: bool,
    pub read_error: Option<String>,
}

/// Decodes every message of the fleet topics of the log `path` and its later segments, in
/// file order, and hands each to `visit`. A file cut short is read up to its last complete
/// chunk, as [`read_flight`] does; a message that does not decode is an error.
pub fn visit_fleet(
    path: &Path,
    mut visit: impl FnMut(FleetMessage),
) -> Result<FleetRead, LogError> {
    let mut messages = 0;
    let end = for_each_message(path, |m| {
        if m.encoding != "protobuf" {
            return Ok(());
        }
        let message = match m.topic {
            topics::FLEET_STATE => FleetMessage::State(decode_fleet_state(m.data)?),
            topics::FLEET_COMMAND => FleetMessage::Command(decode_fleet_command(m.data)?),
            topics::FLEET_CYCLE => FleetMessage::Cycle(decode_fleet_cycle(m.data)?),
            _ => return Ok(()),
        };
        messages += 1;
        visit(message);
        Ok::<(), LogError>(())
    })?;
    Ok(FleetRead {
        messages,
        truncated: end.truncated,
        read_error: end.read_error,
    })
}

/// One vehicle's state at one tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrackPoint {
    pub seq: u64,
    /// Simulation time, s.
    pub t: f64,
    pub state: StateEntry,
}

/// The fleet states of a log, vehicle by vehicle.
#[derive(Debug, Clone, Default)]
pub struct FleetTracks {
    /// Each wanted vehicle's states in log order, by vehicle index.
    pub tracks: BTreeMap<u32, Vec<TrackPoint>>,
    /// The fleet size the log declares (that of its last fleet state message).
    pub vehicles: u32,
    pub read: FleetRead,
}

/// The states of the vehicles for which `wanted` is true, from the fleet state messages of the
/// log `path` (and its segments), one track per vehicle. A whole large fleet at 1 kHz does not
/// fit in memory: pick the vehicles, or go through [`visit_fleet`].
pub fn fleet_tracks(path: &Path, wanted: impl Fn(u32) -> bool) -> Result<FleetTracks, LogError> {
    let mut out = FleetTracks::default();
    out.read = visit_fleet(path, |m| {
        let FleetMessage::State(s) = m else { return };
        out.vehicles = s.vehicles;
        for state in s.entries.into_iter().filter(|e| wanted(e.vehicle)) {
            out.tracks
                .entry(state.vehicle)
                .or_default()
                .push(TrackPoint {
                    seq: s.seq,
                    t: s.t,
                    state,
                });
        }
    })?;
    Ok(out)
}
