//! Figures of a fleet's flight log (a log made with [`flightlog::FlightLog::new_fleet`]).
//!
//! [`render_fleet`] writes, into one folder:
//!
//! | file                     | content                                                          |
//! |--------------------------|------------------------------------------------------------------|
//! | `fleet_fig5_path_xy.png` | Fig. 5 for every lane: each drawn vehicle's flown x-y path, the  |
//! |                          | reference path of the lanes (dashed), the trees                  |
//! | `fleet_errors.png`       | each vehicle's RMS and max of the position error over t >= 5 s,  |
//! |                          | the vehicles sorted by RMS, best on the left                     |
//! | `fleet_errors.csv`       | the same numbers: `vehicle,rms_m,max_m,samples`, in chart order  |
//!
//! The log is read once, as a stream ([`read_fleet`]): per vehicle only sums and a decimated
//! path are kept, never the states themselves, so a fleet of thousands of vehicles over a long
//! run needs little memory. At most [`MAX_DRAWN`] vehicles are drawn in the path figure (chosen
//! evenly over the fleet, the first and the last always among them; the caption says how many),
//! each decimated to at most [`MAX_POINTS_PER_VEHICLE`] points. The error summary covers every
//! vehicle.
//!
//! The position error of vehicle i at tick k is |p - p_ref|: p from the fleet state of tick k,
//! p_ref the reference (x, y, z) of the fleet command answering that state (its `state_seq` is
//! k). A state with no answering command, or a command whose state is not in the log, adds
//! nothing.
//!
//! A log of one finished file is read on several threads at once (one contiguous run of chunks
//! each, merged in file order); a file cut short (its writer was killed) is read on one thread up
//! to its last complete chunk.
//!
//! The figures share the look of [`crate::figures`]: the embedded font, the tab10 colours,
//! measured quantities solid and references dashed.

use crate::{
    captioned, chart_builder, draw_lines, extents, panel_with_strip, styled_mesh, text_style,
    usable, Area, BoxError, Bucket, Extent, FigureError, Pen, Swatch, Tree, AXIS_DESC_PX, BLUE,
    GREEN, GREY, ORANGE, PURPLE, RED, REFERENCE, TICKS, TICK_PX, TREE_FILL,
};
use flightlog::fleet::{field, names, wire_type};
use flightlog::messages::fold_messages;
use flightlog::read::FleetRead;
use flightlog::{topics, LogError};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde_json::Value;
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The fleet's Fig. 5: the x-y plane.
pub const FLEET_FIG5_PATH_XY: &str = "fleet_fig5_path_xy.png";
/// The per-vehicle error summary, as a chart.
pub const FLEET_ERRORS: &str = "fleet_errors.png";
/// The per-vehicle error summary, as a table.
pub const FLEET_ERRORS_CSV: &str = "fleet_errors.csv";
/// Header of [`FLEET_ERRORS_CSV`].
pub const FLEET_ERRORS_CSV_HEADER: &str = "vehicle,rms_m,max_m,samples";

/// Most vehicles drawn in the path figure.
pub const MAX_DRAWN: usize = 64;
/// The error summary covers the states at and after this time, s (the take-off left out).
pub const ERRORS_FROM_S: f64 = 5.0;
/// Decimation buckets of a drawn path; each keeps at most 6 samples.
const PATH_BUCKETS: usize = 166;
/// Upper bound on the points kept (and drawn) per vehicle path or reference path.
pub const MAX_POINTS_PER_VEHICLE: usize = 6 * PATH_BUCKETS;
/// Up to this many drawn vehicles, every lane's reference is drawn; beyond, only the first and
/// the last drawn vehicle's (dozens of dashed lines would hide the flown paths).
const ALL_REFERENCES_UP_TO: usize = 16;
/// Up to this many drawn vehicles, each path is labelled with its vehicle index.
const LABELS_UP_TO: usize = 16;
/// Ticks of states kept to pair the commands that answer them.
const PAIR_WINDOW: usize = 64;
/// Up to this many vehicles, the error chart's ticks name each vehicle.
const NAMED_TICKS_UP_TO: usize = 40;
/// Up to this many vehicles, the error chart marks each vehicle with a dot.
const DOTS_UP_TO: usize = 200;

/// Colours of the vehicle paths, cycled by drawing order (matplotlib's tab10).
const VEHICLE_COLOURS: [RGBColor; 10] = [
    BLUE,
    ORANGE,
    GREEN,
    RED,
    PURPLE,
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Pixel size of both figures.
pub const SIZE: (u32, u32) = crate::SIZE;

// ---------------------------------------------------------------------------------------------
// What is kept of the log.

/// One vehicle's position error over t >= [`ERRORS_FROM_S`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleError {
    pub vehicle: u32,
    /// RMS of |p - p_ref|, m (NaN without samples).
    pub rms_m: f64,
    /// Largest |p - p_ref|, m (NaN without samples).
    pub max_m: f64,
    /// States paired with their command.
    pub samples: u64,
}

/// A drawn vehicle's decimated paths in the x-y plane.
#[derive(Debug, Clone, PartialEq)]
pub struct DrawnVehicle {
    pub vehicle: u32,
    /// Flown path (x, y), m, in time order.
    pub path: Vec<(f64, f64)>,
    /// Reference path (x_ref, y_ref) of its commands, m, in time order.
    pub reference: Vec<(f64, f64)>,
}

/// What the fleet figures show, read from a log by [`read_fleet`].
#[derive(Debug, Clone, Default)]
pub struct FleetFigures {
    /// Fleet size the log declares.
    pub vehicles: u32,
    /// Fleet state messages (ticks) read.
    pub ticks: u64,
    /// Every vehicle seen, by vehicle index.
    pub errors: Vec<VehicleError>,
    /// The drawn vehicles, by vehicle index.
    pub drawn: Vec<DrawnVehicle>,
    pub trees: Vec<Tree>,
    /// How far the read went.
    pub read: FleetRead,
}

impl FleetFigures {
    /// The vehicles with samples sorted by RMS, best first (ties by vehicle index), then those
    /// without samples by index.
    pub fn ranked(&self) -> Vec<VehicleError> {
        let mut v = self.errors.clone();
        v.sort_by(|a, b| {
            (a.samples == 0)
                .cmp(&(b.samples == 0))
                .then(a.rms_m.total_cmp(&b.rms_m))
                .then(a.vehicle.cmp(&b.vehicle))
        });
        v
    }

    /// The error table ([`FLEET_ERRORS_CSV`]): a header, then one row per vehicle, in the
    /// order of [`FleetFigures::ranked`].
    pub fn errors_csv(&self) -> String {
        let mut s = format!("{FLEET_ERRORS_CSV_HEADER}\n");
        for e in self.ranked() {
            let _ = writeln!(s, "{},{},{},{}", e.vehicle, e.rms_m, e.max_m, e.samples);
        }
        s
    }
}

/// The vehicles drawn out of `n`: all of them up to [`MAX_DRAWN`], else [`MAX_DRAWN`] evenly
/// spread from 0 to n - 1.
pub fn drawn_vehicles(n: u32) -> Vec<u32> {
    let n = u64::from(n);
    let m = MAX_DRAWN as u64;
    if n <= m {
        return (0..n as u32).collect();
    }
    (0..m).map(|i| (i * (n - 1) / (m - 1)) as u32).collect()
}

// ---------------------------------------------------------------------------------------------
// Streaming decimation.

/// The min/max decimation of [`crate::figures`], for a stream of unknown length: buckets of
/// `stride` samples; when [`PATH_BUCKETS`] buckets are full, neighbours are merged in pairs and
/// the stride doubles. Ends, peaks and envelope survive; at most [`MAX_POINTS_PER_VEHICLE`]
/// points come out. Samples that are not finite are left out.
#[derive(Debug, Clone)]
struct Decimator {
    stride: u64,
    in_last: u64,
    /// Samples taken, the index of the next one.
    n: u64,
    buckets: Vec<Bucket>,
}

impl Default for Decimator {
    fn default() -> Self {
        Self {
            stride: 1,
            in_last: 0,
            n: 0,
            buckets: Vec::new(),
        }
    }
}

impl Decimator {
    fn add(&mut self, p: (f64, f64)) {
        if !(usable(p.0) && usable(p.1)) {
            return;
        }
        let i = self.n;
        self.n += 1;
        match self.buckets.last_mut() {
            Some(b) if self.in_last < self.stride => {
                b.add(i, p);
                self.in_last += 1;
            }
            _ => {
                if self.buckets.len() >= PATH_BUCKETS {
                    self.halve();
                }
                self.buckets.push(Bucket::new(i, p));
                self.in_last = 1;
            }
        }
    }

    fn halve(&mut self) {
        self.buckets = self
            .buckets
            .chunks(2)
            .map(|c| match c {
                [a, b] => a.merge(b),
                [a] => *a,
                _ => unreachable!(),
            })
            .collect();
        self.stride *= 2;
    }

    /// Appends the samples of `later` (taken after all of these).
    fn append(&mut self, later: &Decimator) {
        let offset = self.n;
        self.buckets.extend(later.buckets.iter().map(|b| {
            let mut b = *b;
            for pick in &mut b.0 {
                pick.0 += offset;
            }
            b
        }));
        self.n += later.n;
        self.stride = self.stride.max(later.stride);
        while self.buckets.len() > PATH_BUCKETS {
            self.halve();
        }
        // Further samples start a new bucket.
        self.in_last = self.stride;
    }

    fn points(&self) -> Vec<(f64, f64)> {
        let mut out = Vec::with_capacity(self.buckets.len() * 6);
        for b in &self.buckets {
            b.points(&mut out);
        }
        out
    }
}

// ---------------------------------------------------------------------------------------------
// The accumulator: one pass over the fleet messages.

#[derive(Debug, Clone, Copy, Default)]
struct ErrorSum {
    sum_sq: f64,
    max: f64,
    samples: u64,
}

impl ErrorSum {
    fn add(&mut self, e: f64) {
        self.sum_sq += e * e;
        self.max = self.max.max(e);
        self.samples += 1;
    }

    fn merge(&mut self, o: &ErrorSum) {
        self.sum_sq += o.sum_sq;
        self.max = self.max.max(o.max);
        self.samples += o.samples;
    }
}

/// One tick of states kept for pairing: positions by vehicle index (NaN: no entry).
#[derive(Debug)]
struct Tick {
    seq: u64,
    t: f64,
    positions: Vec<[f64; 3]>,
}

/// A command entry whose state was not seen (yet).
#[derive(Debug, Clone, Copy)]
struct Orphan {
    state_seq: u64,
    vehicle: u32,
    reference: [f64; 3],
}

#[derive(Debug, Clone)]
struct Lane {
    vehicle: u32,
    path: Decimator,
    reference: Decimator,
}

/// The head of a fleet message.
#[derive(Debug, Clone, Copy, Default)]
struct Head {
    seq: u64,
    t: f64,
    vehicles: u32,
}

#[derive(Debug, Default)]
struct Accumulator {
    vehicles: u32,
    /// Vehicle index to its lane in `lanes` (drawn vehicles only).
    slots: Vec<Option<usize>>,
    lanes: Vec<Lane>,
    errors: Vec<ErrorSum>,
    /// Vehicles seen (an entry in a state or a command).
    seen: Vec<bool>,
    ticks: u64,
    /// The latest states, oldest first.
    ring: VecDeque<Tick>,
    spare: Vec<Vec<[f64; 3]>>,
    first_state_seq: Option<u64>,
    /// Commands answering states older than the first state read here (the states are in the
    /// part of the log read before): paired when the parts are merged.
    head_orphans: Vec<Orphan>,
    /// Commands answering states not read yet.
    orphans: Vec<Orphan>,
    trees: Option<Vec<Tree>>,
    messages: u64,
    // Decoding buffers, reused.
    states: Vec<(u32, [f64; 3])>,
    commands: Vec<(u32, u64, [f64; 3])>,
}

impl Accumulator {
    fn start(&mut self, vehicles: u32) {
        if !self.slots.is_empty() || self.vehicles != 0 {
            return;
        }
        self.vehicles = vehicles;
        let drawn = drawn_vehicles(vehicles);
        self.slots = vec![None; vehicles as usize];
        for (k, &v) in drawn.iter().enumerate() {
            self.slots[v as usize] = Some(k);
        }
        self.lanes = drawn
            .into_iter()
            .map(|vehicle| Lane {
                vehicle,
                path: Decimator::default(),
                reference: Decimator::default(),
            })
            .collect();
    }

    fn see(&mut self, vehicle: u32) {
        let v = vehicle as usize;
        if v >= self.seen.len() {
            self.seen.resize(v + 1, false);
            self.errors.resize(v + 1, ErrorSum::default());
        }
        self.seen[v] = true;
    }

    fn lane(&mut self, vehicle: u32) -> Option<&mut Lane> {
        let k = (*self.slots.get(vehicle as usize)?)?;
        self.lanes.get_mut(k)
    }

    /// Handles one message of the log.
    fn message(&mut self, topic: &str, encoding: &str, data: &[u8]) -> Result<(), LogError> {
        match (topic, encoding) {
            (topics::FLEET_STATE, "protobuf") => {
                let head = decode_state(data, &mut self.states)?;
                self.messages += 1;
                self.on_states(head);
            }
            (topics::FLEET_COMMAND, "protobuf") => {
                let head = decode_command(data, &mut self.commands)?;
                self.messages += 1;
                self.on_commands(head);
            }
            (topics::FLEET_CYCLE, "protobuf") => self.messages += 1,
            (topics::SCENE, "json") if self.trees.is_none() => {
                self.trees = Some(scene_trees(&serde_json::from_slice(data)?));
            }
            _ => {}
        }
        Ok(())
    }

    fn on_states(&mut self, head: Head) {
        self.start(head.vehicles);
        self.ticks += 1;
        let states = std::mem::take(&mut self.states);
        let width = states
            .iter()
            .map(|&(v, _)| v as usize + 1)
            .max()
            .unwrap_or(0)
            .max(self.vehicles as usize);
        let mut positions = self.spare.pop().unwrap_or_default();
        positions.clear();
        positions.resize(width, [f64::NAN; 3]);
        for &(v, p) in &states {
            self.see(v);
            positions[v as usize] = p;
            if let Some(lane) = self.lane(v) {
                lane.path.add((p[0], p[1]));
            }
        }
        self.states = states;
        self.first_state_seq.get_or_insert(head.seq);
        let tick = Tick {
            seq: head.seq,
            t: head.t,
            positions,
        };
        // Commands that came before their state.
        if !self.orphans.is_empty() {
            let orphans = std::mem::take(&mut self.orphans);
            for o in &orphans {
                if o.state_seq == tick.seq {
                    pair(&mut self.errors, &tick, o);
                }
            }
            self.orphans = orphans
                .into_iter()
                .filter(|o| o.state_seq > tick.seq)
                .collect();
        }
        self.ring.push_back(tick);
        if self.ring.len() > PAIR_WINDOW {
            if let Some(old) = self.ring.pop_front() {
                self.spare.push(old.positions);
            }
        }
    }

    fn on_commands(&mut self, head: Head) {
        self.start(head.vehicles);
        let commands = std::mem::take(&mut self.commands);
        // Index into the ring of the last state found (the entries of a message usually all
        // answer the same state).
        let mut found: Option<(u64, usize)> = None;
        for &(vehicle, state_seq, reference) in &commands {
            self.see(vehicle);
            if let Some(lane) = self.lane(vehicle) {
                lane.reference.add((reference[0], reference[1]));
            }
            let at = match found {
                Some((seq, k)) if seq == state_seq => Some(k),
                _ => {
                    let k = self.ring.iter().rposition(|t| t.seq == state_seq);
                    if let Some(k) = k {
                        found = Some((state_seq, k));
                    }
                    k
                }
            };
            let o = Orphan {
                state_seq,
                vehicle,
                reference,
            };
            match at {
                Some(k) => pair(&mut self.errors, &self.ring[k], &o),
                None if self.first_state_seq.is_none_or(|f| state_seq < f) => {
                    self.head_orphans.push(o)
                }
                None if self.ring.back().is_none_or(|t| state_seq > t.seq) => self.orphans.push(o),
                // Its state is not in the log.
                None => {}
            }
        }
        self.commands = commands;
    }

    /// This part of the log followed by `later`, the part read after it.
    fn merge(mut self, later: Accumulator) -> Accumulator {
        if self.vehicles == 0 {
            self.start(later.vehicles);
        }
        for o in &later.head_orphans {
            match self.ring.iter().find(|t| t.seq == o.state_seq) {
                Some(t) => pair(&mut self.errors, t, o),
                None if self.first_state_seq.is_none_or(|f| o.state_seq < f) => {
                    self.head_orphans.push(*o)
                }
                None => {}
            }
        }
        if later.errors.len() > self.errors.len() {
            self.errors.resize(later.errors.len(), ErrorSum::default());
            self.seen.resize(later.errors.len(), false);
        }
        for (v, e) in later.errors.iter().enumerate() {
            self.errors[v].merge(e);
            self.seen[v] |= later.seen[v];
        }
        for lane in &later.lanes {
            match self.lanes.iter_mut().find(|l| l.vehicle == lane.vehicle) {
                Some(mine) => {
                    mine.path.append(&lane.path);
                    mine.reference.append(&lane.reference);
                }
                None => self.lanes.push(lane.clone()),
            }
        }
        self.ticks += later.ticks;
        self.messages += later.messages;
        if later.first_state_seq.is_some() {
            self.first_state_seq = self.first_state_seq.or(later.first_state_seq);
            self.ring = later.ring;
            self.orphans = later.orphans;
        }
        if self.trees.is_none() {
            self.trees = later.trees;
        }
        self
    }

    fn finish(self, read: FleetRead) -> FleetFigures {
        let errors = self
            .errors
            .iter()
            .enumerate()
            .filter(|&(v, _)| self.seen[v])
            .map(|(v, e)| {
                let (rms_m, max_m) = if e.samples == 0 {
                    (f64::NAN, f64::NAN)
                } else {
                    ((e.sum_sq / e.samples as f64).sqrt(), e.max)
                };
                VehicleError {
                    vehicle: v as u32,
                    rms_m,
                    max_m,
                    samples: e.samples,
                }
            })
            .collect();
        let mut drawn: Vec<DrawnVehicle> = self
            .lanes
            .iter()
            .filter(|l| l.path.n > 0 || l.reference.n > 0)
            .map(|l| DrawnVehicle {
                vehicle: l.vehicle,
                path: l.path.points(),
                reference: l.reference.points(),
            })
            .collect();
        drawn.sort_by_key(|d| d.vehicle);
        FleetFigures {
            vehicles: self.vehicles,
            ticks: self.ticks,
            errors,
            drawn,
            trees: self.trees.unwrap_or_default(),
            read,
        }
    }
}

/// Adds the error of the command entry `o` against its state in `tick`.
fn pair(errors: &mut [ErrorSum], tick: &Tick, o: &Orphan) {
    let Some(p) = tick.positions.get(o.vehicle as usize) else {
        return;
    };
    // (A NaN time is not late.)
    let late = tick.t >= ERRORS_FROM_S;
    if !late || p[0].is_nan() {
        return;
    }
    let e = ((p[0] - o.reference[0]).powi(2)
        + (p[1] - o.reference[1]).powi(2)
        + (p[2] - o.reference[2]).powi(2))
    .sqrt();
    if usable(e) {
        if let Some(sum) = errors.get_mut(o.vehicle as usize) {
            sum.add(e);
        }
    }
}

/// The trees of a `/quadsim/scene` message.
fn scene_trees(v: &Value) -> Vec<Tree> {
    let f = |v: &Value, key: &str| v.pointer(key).and_then(Value::as_f64).unwrap_or(f64::NAN);
    v["trees"]
        .as_array()
        .map(|trees| {
            trees
                .iter()
                .map(|t| Tree {
                    centre: [f(t, "/centre/x"), f(t, "/centre/y")],
                    size: [f(t, "/size/x"), f(t, "/size/y")],
                })
                .collect()
        })
        .unwrap_or_default()
}

// ---------------------------------------------------------------------------------------------
// Decoding: only the fields the figures need (the full decoder is `flightlog::read`). This is
// the hot loop of a large fleet's log: small error type, one-byte fast paths.

/// Why a message did not decode.
#[derive(Debug, Clone, Copy)]
struct Bad(&'static str);

#[derive(Debug, Clone, Copy)]
enum Val<'a> {
    Int(u64),
    F64(f64),
    Bytes(&'a [u8]),
    Other,
}

struct Pb<'a> {
    buf: &'a [u8],
}

impl<'a> Pb<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Self { buf }
    }

    #[inline(always)]
    fn varint(&mut self) -> Result<u64, Bad> {
        // Keys, vehicle indices and lengths below 128: one byte.
        if let Some((&b, rest)) = self.buf.split_first() {
            if b < 0x80 {
                self.buf = rest;
                return Ok(u64::from(b));
            }
        }
        self.varint_long()
    }

    fn varint_long(&mut self) -> Result<u64, Bad> {
        let mut v = 0u64;
        for i in 0..10 {
            let Some((&b, rest)) = self.buf.split_first() else {
                return Err(Bad("a varint runs past the end"));
            };
            self.buf = rest;
            v |= u64::from(b & 0x7f) << (7 * i);
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err(Bad("a varint is longer than 10 bytes"))
    }

    #[inline(always)]
    fn take(&mut self, n: usize) -> Result<&'a [u8], Bad> {
        if n > self.buf.len() {
            return Err(Bad("a field runs past the end"));
        }
        let (head, rest) = self.buf.split_at(n);
        self.buf = rest;
        Ok(head)
    }

    /// The next field, None at the end.
    #[inline(always)]
    fn next_field(&mut self) -> Result<Option<(u32, Val<'a>)>, Bad> {
        if self.buf.is_empty() {
            return Ok(None);
        }
        let key = self.varint()?;
        let number = (key >> 3) as u32;
        let value = match (key & 7) as u8 {
            wire_type::VARINT => Val::Int(self.varint()?),
            wire_type::FIXED64 => Val::F64(f64::from_le_bytes(self.take(8)?.try_into().unwrap())),
            wire_type::LEN => {
                let n = usize::try_from(self.varint()?).unwrap_or(usize::MAX);
                Val::Bytes(self.take(n)?)
            }
            wire_type::FIXED32 => {
                self.take(4)?;
                Val::Other
            }
            _ => return Err(Bad("unknown wire type")),
        };
        Ok(Some((number, value)))
    }

    /// Reads the head fields; false when `number` is not one.
    #[inline(always)]
    fn head(head: &mut Head, number: u32, value: Val<'_>) -> Result<bool, Bad> {
        match (number, value) {
            (field::fleet::SEQ, Val::Int(v)) => head.seq = v,
            (field::fleet::T, Val::F64(v)) => head.t = v,
            (field::fleet::VEHICLES, Val::Int(v)) => head.vehicles = v as u32,
            (field::fleet::SEQ | field::fleet::T | field::fleet::VEHICLES, _) => {
                return Err(Bad("a head field has the wrong wire type"))
            }
            _ => return Ok(false),
        }
        Ok(true)
    }
}

/// The doubles numbered 1..=N of a small message (`Vector3`, `XyzPsi`).
#[inline(always)]
fn doubles<const N: usize>(buf: &[u8]) -> Result<[f64; N], Bad> {
    // The writer's form: every field present, in order (key byte, 8 bytes).
    if buf.len() == 9 * N && (0..N).all(|i| buf[9 * i] == ((i as u8 + 1) << 3 | wire_type::FIXED64))
    {
        return Ok(std::array::from_fn(|i| {
            f64::from_le_bytes(buf[9 * i + 1..9 * i + 9].try_into().unwrap())
        }));
    }
    let mut out = [0.0; N];
    let mut pb = Pb::new(buf);
    while let Some((number, value)) = pb.next_field()? {
        if (1..=N as u32).contains(&number) {
            let Val::F64(x) = value else {
                return Err(Bad("a coordinate is not a double"));
            };
            out[number as usize - 1] = x;
        }
    }
    Ok(out)
}

fn decode_error(message: &'static str) -> impl Fn(Bad) -> LogError {
    move |b| LogError::Decode {
        message,
        reason: b.0.to_string(),
    }
}

/// A `quadsim.FleetState`: its head, and (vehicle, position) per entry into `out`.
fn decode_state(buf: &[u8], out: &mut Vec<(u32, [f64; 3])>) -> Result<Head, LogError> {
    out.clear();
    decode_state_inner(buf, out).map_err(decode_error(names::FLEET_STATE))
}

fn decode_state_inner(buf: &[u8], out: &mut Vec<(u32, [f64; 3])>) -> Result<Head, Bad> {
    let mut head = Head::default();
    let mut pb = Pb::new(buf);
    while let Some((number, value)) = pb.next_field()? {
        if Pb::head(&mut head, number, value)? || number != field::fleet_state::ENTRIES {
            continue;
        }
        let Val::Bytes(entry) = value else {
            return Err(Bad("an entry is not a message"));
        };
        let (mut vehicle, mut position) = (0u32, [0.0; 3]);
        let mut e = Pb::new(entry);
        while let Some((number, value)) = e.next_field()? {
            use field::vehicle_state::{POSITION, VEHICLE};
            match (number, value) {
                (VEHICLE, Val::Int(v)) => vehicle = v as u32,
                (POSITION, Val::Bytes(b)) => position = doubles(b)?,
                (VEHICLE | POSITION, _) => return Err(Bad("a field has the wrong wire type")),
                _ => {}
            }
        }
        out.push((vehicle, position));
    }
    Ok(head)
}

/// A `quadsim.FleetCommand`: its head, and (vehicle, state_seq, reference x, y, z) per entry.
fn decode_command(buf: &[u8], out: &mut Vec<(u32, u64, [f64; 3])>) -> Result<Head, LogError> {
    out.clear();
    decode_command_inner(buf, out).map_err(decode_error(names::FLEET_COMMAND))
}

fn decode_command_inner(buf: &[u8], out: &mut Vec<(u32, u64, [f64; 3])>) -> Result<Head, Bad> {
    let mut head = Head::default();
    let mut pb = Pb::new(buf);
    while let Some((number, value)) = pb.next_field()? {
        if Pb::head(&mut head, number, value)? || number != field::fleet_command::ENTRIES {
            continue;
        }
        let Val::Bytes(entry) = value else {
            return Err(Bad("an entry is not a message"));
        };
        let (mut vehicle, mut state_seq, mut reference) = (0u32, 0u64, [0.0; 3]);
        let mut e = Pb::new(entry);
        while let Some((number, value)) = e.next_field()? {
            use field::command::{REFERENCE, STATE_SEQ, VEHICLE};
            match (number, value) {
                (VEHICLE, Val::Int(v)) => vehicle = v as u32,
                (STATE_SEQ, Val::Int(v)) => state_seq = v,
                (REFERENCE, Val::Bytes(b)) => {
                    // XyzPsi is numbered z, x, y, psi.
                    let [z, x, y, _psi] = doubles::<4>(b)?;
                    reference = [x, y, z];
                }
                (VEHICLE | STATE_SEQ | REFERENCE, _) => {
                    return Err(Bad("a field has the wrong wire type"))
                }
                _ => {}
            }
        }
        out.push((vehicle, state_seq, reference));
    }
    Ok(head)
}

// ---------------------------------------------------------------------------------------------
// Reading the log.

/// Reads what the fleet figures show from the log `path` and its later segments, in one pass.
/// `None` when the log holds no fleet message (a one-vehicle log). A file cut short is read up
/// to its last complete chunk (`read.truncated` and `read.read_error` say so); a fleet message
/// that does not decode is an error.
pub fn read_fleet(path: &Path) -> Result<Option<FleetFigures>, LogError> {
    let (total, end) = fold_messages(
        path,
        is_fleet_topic,
        |acc: &mut Accumulator, m| acc.message(m.topic, m.encoding, m.data),
        Accumulator::merge,
    )?;
    if total.messages == 0 {
        return Ok(None);
    }
    let read = FleetRead {
        messages: total.messages,
        truncated: end.truncated,
        read_error: end.read_error,
    };
    Ok(Some(total.finish(read)))
}

fn is_fleet_topic(topic: &str) -> bool {
    matches!(
        topic,
        topics::FLEET_STATE | topics::FLEET_COMMAND | topics::FLEET_CYCLE
    )
}

// ---------------------------------------------------------------------------------------------
// Drawing.

/// Writes [`FLEET_FIG5_PATH_XY`], [`FLEET_ERRORS`] and [`FLEET_ERRORS_CSV`] into `out_dir`
/// (created if missing) and returns the files written, in that order. `title` is shown in the
/// captions (e.g. the log's name).
pub fn render_fleet(
    out_dir: &Path,
    data: &FleetFigures,
    title: &str,
) -> Result<Vec<PathBuf>, FigureError> {
    std::fs::create_dir_all(out_dir).map_err(|source| FigureError::CreateDir {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let fig5 = out_dir.join(FLEET_FIG5_PATH_XY);
    crate::write_png(&fig5, SIZE, |root| fleet_fig5(root, data, title))?;
    let errors = out_dir.join(FLEET_ERRORS);
    crate::write_png(&errors, SIZE, |root| fleet_errors(root, data, title))?;
    let csv = out_dir.join(FLEET_ERRORS_CSV);
    std::fs::write(&csv, data.errors_csv()).map_err(|source| FigureError::Write {
        path: csv.clone(),
        source,
    })?;
    Ok(vec![fig5, errors, csv])
}

/// The vehicles whose reference is drawn: every drawn one when few, else the first and last.
fn with_reference(data: &FleetFigures) -> Vec<u32> {
    let drawn: Vec<u32> = data.drawn.iter().map(|d| d.vehicle).collect();
    if drawn.len() <= ALL_REFERENCES_UP_TO {
        drawn
    } else {
        let mut v = vec![drawn[0], drawn[drawn.len() - 1]];
        v.dedup();
        v
    }
}

/// Fig. 5 for the fleet: every drawn vehicle's flown path, the lanes' references, the trees.
fn fleet_fig5(root: &Area, data: &FleetFigures, title: &str) -> Result<(), BoxError> {
    let n_drawn = data.drawn.len();
    let seen = data.errors.len().max(data.vehicles as usize);
    let which = if n_drawn < seen {
        format!("{n_drawn} of {seen} vehicles, evenly chosen")
    } else {
        format!("all {seen} vehicles")
    };
    let area = captioned(
        root,
        &crate::caption(
            &format!("Fig. 5, fleet: flown paths in the x-y plane ({which})"),
            title,
        ),
    )?;
    let refs = with_reference(data);
    let ref_label = match refs.as_slice() {
        [] => "reference paths".to_string(),
        r if r.len() == n_drawn && n_drawn > 2 => "reference path of every lane".to_string(),
        [a] => format!("reference path of vehicle {a}"),
        [a, b] => format!("reference paths of vehicles {a} and {b}"),
        _ => "reference paths".to_string(),
    };
    let width = if n_drawn <= LABELS_UP_TO { 3 } else { 2 };
    let pen = |k: usize| Pen {
        colour: VEHICLE_COLOURS[k % VEHICLE_COLOURS.len()],
        width,
        dashed: false,
    };
    let reference_pen = Pen {
        width: 2,
        ..REFERENCE
    };
    let entries = [
        (
            "flown paths (x, y), a colour per vehicle".to_string(),
            Swatch::Line(pen(0)),
        ),
        (ref_label, Swatch::Line(reference_pen)),
        ("trees (footprints)".to_string(), Swatch::Fill(TREE_FILL)),
    ];
    let area = panel_with_strip(&area, "", &entries)?;

    let trees = crate::footprints(&data.trees);
    let references: Vec<&DrawnVehicle> = data
        .drawn
        .iter()
        .filter(|d| refs.contains(&d.vehicle))
        .collect();
    let (x, y) = extents(
        data.drawn
            .iter()
            .map(|d| &d.path)
            .chain(references.iter().map(|d| &d.reference)),
    );
    let mut chart = crate::xy_map(&area, x, y, &trees)?;
    for (k, d) in data.drawn.iter().enumerate() {
        draw_lines(&mut chart, std::slice::from_ref(&d.path), pen(k))?;
    }
    for d in &references {
        draw_lines(
            &mut chart,
            std::slice::from_ref(&d.reference),
            reference_pen,
        )?;
    }
    if n_drawn <= LABELS_UP_TO {
        let style = text_style(TICK_PX).pos(Pos::new(HPos::Left, VPos::Center));
        for (k, d) in data.drawn.iter().enumerate() {
            if let Some(&end) = d.path.last() {
                chart.draw_series(std::iter::once(
                    EmptyElement::at(end)
                        + Text::new(
                            format!("{}", d.vehicle),
                            (6, 0),
                            style.clone().color(&pen(k).colour),
                        ),
                ))?;
            }
        }
    }
    Ok(())
}

/// A length in metres for a label, 3 significant digits.
fn metres(v: f64) -> String {
    if v == 0.0 {
        "0 m".to_string()
    } else if (1e-2..1e3).contains(&v.abs()) {
        let decimals = (2 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.decimals$} m")
    } else {
        format!("{v:.2e} m")
    }
}

/// The error summary: RMS and max of |p - p_ref| per vehicle, sorted by RMS, log y axis.
fn fleet_errors(root: &Area, data: &FleetFigures, title: &str) -> Result<(), BoxError> {
    let ranked: Vec<VehicleError> = data
        .ranked()
        .into_iter()
        .filter(|e| e.samples > 0)
        .collect();
    let missing = data.errors.len() - ranked.len();
    let area = captioned(
        root,
        &crate::caption(
            &format!(
                "Fleet: position error |p \u{2212} p_ref| per vehicle over t \u{2265} {ERRORS_FROM_S} s, best to worst"
            ),
            title,
        ),
    )?;
    let mut label = match (ranked.first(), ranked.last()) {
        (Some(best), Some(worst)) => format!(
            "best: vehicle {} (RMS {}), worst: vehicle {} (RMS {})",
            best.vehicle,
            metres(best.rms_m),
            worst.vehicle,
            metres(worst.rms_m)
        ),
        _ => "no vehicle has a state after 5 s paired with its command".to_string(),
    };
    if missing > 0 {
        let _ = write!(label, "; {missing} without samples left out");
    }
    let rms_pen = Pen {
        colour: BLUE,
        width: 2,
        dashed: false,
    };
    let max_pen = Pen {
        colour: ORANGE,
        width: 2,
        dashed: false,
    };
    let entries = [
        ("RMS".to_string(), Swatch::Line(rms_pen)),
        ("max".to_string(), Swatch::Line(max_pen)),
    ];
    let area = panel_with_strip(&area, &label, &entries)?;

    let n = ranked.len();
    let rms: Vec<(f64, f64)> = ranked
        .iter()
        .enumerate()
        .map(|(i, e)| (i as f64, e.rms_m))
        .collect();
    let max: Vec<(f64, f64)> = ranked
        .iter()
        .enumerate()
        .map(|(i, e)| (i as f64, e.max_m))
        .collect();
    let mut e = Extent::EMPTY;
    for &(_, v) in rms.iter().chain(&max) {
        if v > 0.0 {
            e.include(v);
        }
    }
    let range = e.log_range(2.0, 1e-6..1.0);
    let floor = range.start;
    let clamp = |l: &[(f64, f64)]| -> Vec<(f64, f64)> {
        l.iter().map(|&(i, v)| (i, v.max(floor))).collect()
    };
    let (rms, max) = (clamp(&rms), clamp(&max));
    let x = -0.5..(n.max(1) as f64 - 0.5);
    let named = n <= NAMED_TICKS_UP_TO;
    let x_desc = if named {
        "vehicle (sorted by RMS, best on the left)"
    } else {
        "rank by RMS (1 = best)"
    };
    let vehicle_at = |r: &f64| -> String {
        let r = *r;
        let i = r.round();
        if (r - i).abs() > 1e-6 || i < 0.0 || i as usize >= n {
            return String::new();
        }
        if named {
            ranked[i as usize].vehicle.to_string()
        } else {
            format!("{}", i as usize + 1)
        }
    };
    let mut chart = chart_builder(&area).build_cartesian_2d(x, range.log_scale())?;
    styled_mesh!(chart, x_desc, "|p \u{2212} p_ref| [m]")
        .x_labels(if named { n.max(2) } else { TICKS })
        .x_label_formatter(&vehicle_at)
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()?;
    draw_lines(&mut chart, std::slice::from_ref(&max), max_pen)?;
    draw_lines(&mut chart, std::slice::from_ref(&rms), rms_pen)?;
    if n <= DOTS_UP_TO {
        for (line, colour) in [(&max, ORANGE), (&rms, BLUE)] {
            chart.draw_series(line.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
        }
    }
    // Name the two ends on the chart too.
    if let (Some(best), Some(worst)) = (ranked.first(), ranked.last()) {
        let text = |s: String, at: (f64, f64), h: HPos| {
            EmptyElement::at(at)
                + Text::new(
                    s,
                    (if matches!(h, HPos::Left) { 8 } else { -8 }, -14),
                    text_style(TICK_PX)
                        .pos(Pos::new(h, VPos::Center))
                        .color(&GREY),
                )
        };
        chart.draw_series(std::iter::once(text(
            format!("vehicle {}", best.vehicle),
            rms[0],
            HPos::Left,
        )))?;
        if n > 1 {
            chart.draw_series(std::iter::once(text(
                format!("vehicle {}", worst.vehicle),
                rms[n - 1],
                HPos::Right,
            )))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use flightlog::fleet::{encode_fleet_command, encode_fleet_state};
    use flightlog::FlightLog;
    use shared_types::{ActuatorCommand, Header, VehicleState};

    const N: u32 = 5;
    const TICKS: u64 = 10;

    /// The error |p - p_ref| of vehicle `v` at tick `k` is 0.625 * scale(v, k) (along (3, 4, 0)),
    /// and 62.5 before 5 s (t = k s), which the summary must leave out.
    fn scale(v: u32, k: u64) -> f64 {
        if k < 5 {
            return 100.0;
        }
        match v {
            0 => 2.0,
            1 => 0.0,
            2 if k % 2 == 1 => 4.0,
            2 => 0.0,
            3 => 1.0,
            _ => 3.0,
        }
    }

    fn reference(v: u32, k: u64) -> [f64; 4] {
        [k as f64, 2.0 * f64::from(v), 1.0, 0.0]
    }

    fn header(seq: u64, k: u64, v: u32) -> Header {
        Header {
            vehicle: v,
            vehicles: N,
            ..Header::new(seq, k * 1_000_000_000)
        }
    }

    /// Tick k: every vehicle's state and command, vehicles listed from the last.
    fn tick(k: u64) -> (Vec<VehicleState>, Vec<ActuatorCommand>) {
        let states = (0..N)
            .rev()
            .map(|v| {
                let r = reference(v, k);
                let s = 0.125 * scale(v, k);
                VehicleState {
                    header: header(k, k, v),
                    position: [r[0] + 3.0 * s, r[1] + 4.0 * s, r[2]],
                    ..Default::default()
                }
            })
            .collect();
        let commands = (0..N)
            .rev()
            .map(|v| ActuatorCommand {
                header: header(100 + k, k, v),
                state_seq: k,
                reference: reference(v, k),
                ..Default::default()
            })
            .collect();
        (states, commands)
    }

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("quadsim-fleet-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write_log(path: &Path) {
        let mut log = FlightLog::create_fleet(path, &serde_json::json!({}), N).unwrap();
        for k in 0..TICKS {
            let (states, commands) = tick(k);
            log.write_fleet_states(&states).unwrap();
            log.write_fleet_commands(&commands, Some(true)).unwrap();
        }
        log.finish().unwrap();
    }

    /// (vehicle, rms, max, samples) expected, best first.
    fn expected() -> Vec<(u32, f64, f64, u64)> {
        vec![
            (1, 0.0, 0.0, 5),
            (3, 0.625, 0.625, 5),
            (0, 1.25, 1.25, 5),
            (4, 1.875, 1.875, 5),
            // Three samples of 2.5 and two of 0: sqrt(3 * 6.25 / 5).
            (2, 3.75f64.sqrt(), 2.5, 5),
        ]
    }

    #[test]
    fn errors_per_vehicle_from_a_log_sorted_best_first() {
        let dir = temp_dir("errors");
        let log = dir.join("flight.mcap");
        write_log(&log);
        let fleet = read_fleet(&log).unwrap().expect("a fleet log");
        assert_eq!((fleet.vehicles, fleet.ticks), (N, TICKS));
        assert!(!fleet.read.truncated);
        let ranked: Vec<_> = fleet
            .ranked()
            .iter()
            .map(|e| (e.vehicle, e.rms_m, e.max_m, e.samples))
            .collect();
        for (got, want) in ranked.iter().zip(expected()) {
            assert_eq!(got.0, want.0, "{ranked:?}");
            assert!((got.1 - want.1).abs() < 1e-12, "{got:?} {want:?}");
            assert!((got.2 - want.2).abs() < 1e-12, "{got:?} {want:?}");
            assert_eq!(got.3, want.3);
        }
        assert_eq!(ranked.len(), N as usize);

        let files = render_fleet(&dir, &fleet, "test").unwrap();
        let names: Vec<_> = files
            .iter()
            .map(|f| f.file_name().unwrap().to_str().unwrap().to_string())
            .collect();
        assert_eq!(names, [FLEET_FIG5_PATH_XY, FLEET_ERRORS, FLEET_ERRORS_CSV]);
        let csv = std::fs::read_to_string(dir.join(FLEET_ERRORS_CSV)).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some(FLEET_ERRORS_CSV_HEADER));
        for (line, want) in lines.zip(expected()) {
            let f: Vec<&str> = line.split(',').collect();
            assert_eq!(f[0].parse::<u32>().unwrap(), want.0, "{csv}");
            assert!(
                (f[1].parse::<f64>().unwrap() - want.1).abs() < 1e-12,
                "{csv}"
            );
            assert!(
                (f[2].parse::<f64>().unwrap() - want.2).abs() < 1e-12,
                "{csv}"
            );
            assert_eq!(f[3].parse::<u64>().unwrap(), want.3, "{csv}");
        }
        assert_eq!(csv.lines().count(), 1 + N as usize);
        for png in [FLEET_FIG5_PATH_XY, FLEET_ERRORS] {
            let bytes = std::fs::read(dir.join(png)).unwrap();
            assert!(bytes.starts_with(b"\x89PNG"), "{png}");
            // A blank 1200 x 800 PNG compresses to a few kB; lines, text and trees take more.
            assert!(bytes.len() > 20_000, "{png}: {} bytes", bytes.len());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_one_vehicle_log_is_not_a_fleet_log() {
        let dir = temp_dir("single");
        let log = dir.join("flight.mcap");
        FlightLog::create(&log, &serde_json::json!({}))
            .unwrap()
            .finish()
            .unwrap();
        assert!(read_fleet(&log).unwrap().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The messages of the fixture, encoded.
    fn messages() -> Vec<(&'static str, Vec<u8>)> {
        let mut out = Vec::new();
        for k in 0..TICKS {
            let (states, commands) = tick(k);
            let mut buf = Vec::new();
            encode_fleet_state(&mut buf, N, &states);
            out.push((topics::FLEET_STATE, buf));
            let mut buf = Vec::new();
            encode_fleet_command(&mut buf, N, &commands, Some(true));
            out.push((topics::FLEET_COMMAND, buf));
        }
        out
    }

    fn accumulate(messages: &[(&'static str, Vec<u8>)]) -> Accumulator {
        let mut acc = Accumulator::default();
        for (topic, data) in messages {
            acc.message(topic, "protobuf", data).unwrap();
        }
        acc
    }

    #[test]
    fn parts_read_apart_and_merged_give_the_same_summary() {
        let all = messages();
        let whole = accumulate(&all).finish(FleetRead::default());
        // Every cut, including between a state and the commands answering it.
        for cut in 0..=all.len() {
            let merged = accumulate(&all[..cut])
                .merge(accumulate(&all[cut..]))
                .finish(FleetRead::default());
            assert_eq!(merged.errors, whole.errors, "cut {cut}");
            assert_eq!(merged.drawn, whole.drawn, "cut {cut}");
            assert_eq!(merged.ticks, TICKS);
        }
        // Three parts.
        let merged = accumulate(&all[..5])
            .merge(accumulate(&all[5..12]))
            .merge(accumulate(&all[12..]))
            .finish(FleetRead::default());
        assert_eq!(merged.errors, whole.errors);
    }

    #[test]
    fn streaming_decimation_keeps_ends_and_peaks_and_bounds_the_count() {
        let n = 1_000_000u64;
        let sample = |i: u64| {
            let t = i as f64 * 1e-3;
            (t, if i == 123_457 { 50.0 } else { t.sin() })
        };
        let mut d = Decimator::default();
        for i in 0..n {
            d.add(sample(i));
        }
        let points = d.points();
        assert!(points.len() <= MAX_POINTS_PER_VEHICLE, "{}", points.len());
        assert!(points.len() > MAX_POINTS_PER_VEHICLE / 3);
        assert!(points.iter().any(|&(_, y)| y == 50.0), "the spike survives");
        assert_eq!(points[0], sample(0));
        assert_eq!(*points.last().unwrap(), sample(n - 1));
        assert!(points.windows(2).all(|w| w[0].0 < w[1].0), "time order");

        // Two halves appended: the same bound, ends and spike.
        let (mut a, mut b) = (Decimator::default(), Decimator::default());
        for i in 0..n {
            if i < n / 3 { &mut a } else { &mut b }.add(sample(i));
        }
        a.append(&b);
        let joined = a.points();
        assert!(joined.len() <= MAX_POINTS_PER_VEHICLE);
        assert!(joined.iter().any(|&(_, y)| y == 50.0));
        assert_eq!(joined[0], sample(0));
        assert_eq!(*joined.last().unwrap(), sample(n - 1));
        assert!(joined.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn drawn_vehicles_are_capped_and_spread() {
        assert_eq!(drawn_vehicles(3), vec![0, 1, 2]);
        let d = drawn_vehicles(1000);
        assert_eq!(d.len(), MAX_DRAWN);
        assert_eq!((d[0], d[MAX_DRAWN - 1]), (0, 999));
        assert!(d.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(drawn_vehicles(64).len(), 64);
    }
}
