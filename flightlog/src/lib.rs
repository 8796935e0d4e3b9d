//! The flight log: one MCAP file per run that Foxglove opens with no plugin.
//!
//! The per-tick topics are protobuf with the schema embedded (a serialized FileDescriptorSet):
//! the one-vehicle topics one message per sample ([`proto`]: `/quadsim/state`,
//! `/quadsim/reference`, `/quadsim/command`, `/quadsim/tracking_error`, `/quadsim/cycle`, the
//! estimation topics, and `/tf` as Foxglove's well-known `foxglove.FrameTransform`), the fleet
//! topics one message per tick for every vehicle ([`fleet`]). The low-rate topics a user reads
//! as text are JSON with an embedded `jsonschema` schema (the run description, the scene, gaps,
//! health events: the quadsim schemas in `flightlog/schemas/quadsim/`; the 3D scene as
//! Foxglove's well-known `SceneUpdate` in `flightlog/schemas/foxglove/`, vendored, MIT). Log
//! time is the simulation time. The same writer serves the in-process run and the recorder
//! process, so every run leaves the same kind of file. Chunks are compressed whole, zstd level
//! -1 by default ([`ChunkCompression`]: `QUADSIM_LOG_COMPRESSION=zstd:<level>|lz4|none`), by the
//! crate's own MCAP writer (`mcap_out`); the `mcap` crate reads them;
//! [`FlightLog::flush`] closes the open chunk so that a writer killed afterwards leaves a file
//! whose flushed part a streaming reader still reads.
//!
//! The messages are encoded on the caller's thread and appended to the open chunk; the
//! compression of full chunks and the file run on a thread of its own once
//! [`FlightLog::in_background`] is asked for, fed by a bounded channel of chunks: a full channel
//! makes the caller wait (nothing is dropped), so the log stays lossless, and the writer's errors
//! come back from the next flush, full chunk or finish.
//!
//! A log made for a fleet ([`FlightLog::new_fleet`]) has, besides these, the fleet topics: one
//! protobuf message per topic per tick carrying every vehicle ([`fleet`]), and a decimated 3D
//! view of the fleet on `/scene/fleet`.
//!
//! A log made with [`Contents::sensors`] and [`Contents::estimator`] (a run with `[sensors]`
//! and `[estimator]`) also has the estimation topics, protobuf, one message per tick (a fleet's:
//! vehicle 0's): the sensor readings on [`topics::SENSORS`], the estimated state on
//! [`topics::ESTIMATE`] and its standard deviations, 3-sigma bounds and error against the true
//! state on [`topics::ESTIMATE_STATUS`] (docs/SENSORS.md, "In the log").

use mcap::records::MessageHeader;
use planner::Planner;
use serde::Serialize;
use serde_json::json;
use shared_types::{
    saturation, sensor, ActuatorCommand, CycleReport, EstimateStatus, Finite, ReferenceSample,
    SensorSample, VehicleState,
};
#[cfg(test)]
use shared_types::{NO_DURATION, OUTCOME_ON_TIME};
#[cfg(test)]
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender};
use std::thread::JoinHandle;

pub use mcap_out::ChunkCompression;
use mcap_out::{Chunk, McapFile};

pub mod fleet;
mod mcap_out;
pub mod messages;
pub mod proto;
pub mod read;
pub mod trajectory;

/// Errors of the flight log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("flight log {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("flight log: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("flight log: encoding a message: {0}")]
    Json(#[from] serde_json::Error),
    #[error("flight log: {0} is written only in a log made for a fleet (FlightLog::new_fleet)")]
    NotAFleetLog(&'static str),
    #[error("flight log: {0} is written only in a log made with it (flightlog::Contents)")]
    NotInThisLog(&'static str),
    #[error("flight log: decoding a {message} message: {reason}")]
    Decode {
        message: &'static str,
        reason: String,
    },
}

/// Topic names.
pub mod topics {
    pub const STATE: &str = "/quadsim/state";
    pub const REFERENCE: &str = "/quadsim/reference";
    pub const COMMAND: &str = "/quadsim/command";
    pub const TRACKING_ERROR: &str = "/quadsim/tracking_error";
    pub const CYCLE: &str = "/quadsim/cycle";
    pub const GAP: &str = "/quadsim/gap";
    /// Commands flagged by the Lyapunov health monitor (one message per flagged vehicle command).
    pub const HEALTH: &str = "/quadsim/health";
    pub const SCENE: &str = "/quadsim/scene";
    pub const RUN: &str = "/quadsim/run";
    pub const TF: &str = "/tf";
    pub const TREES: &str = "/scene/trees";
    pub const PATH: &str = "/scene/path";
    /// The fleet topics (protobuf, one message per tick for every vehicle).
    pub const FLEET_STATE: &str = "/quadsim/fleet/state";
    pub const FLEET_COMMAND: &str = "/quadsim/fleet/command";
    pub const FLEET_CYCLE: &str = "/quadsim/fleet/cycle";
    /// The fleet in 3D (Foxglove SceneUpdate, JSON), decimated by the caller.
    pub const SCENE_FLEET: &str = "/scene/fleet";
    /// The vehicle's own sensor readings (`[sensors]`), one message per tick.
    pub const SENSORS: &str = "/quadsim/sensors";
    /// The estimator's estimated state (`[estimator]`), schema as [`STATE`].
    pub const ESTIMATE: &str = "/quadsim/estimate";
    /// The estimate's standard deviations, 3-sigma bounds and error against the true state.
    pub const ESTIMATE_STATUS: &str = "/quadsim/estimate/status";
}

/// The JSON schemas, embedded at build time. Those of the per-tick topics describe the JSON
/// form the protobuf messages decode to ([`proto::decode`]; the tests check it against them).
mod schemas {
    #[cfg(test)]
    pub const VEHICLE_STATE: &str = include_str!("../schemas/quadsim/VehicleState.json");
    #[cfg(test)]
    pub const REFERENCE: &str = include_str!("../schemas/quadsim/ReferenceSample.json");
    #[cfg(test)]
    pub const COMMAND: &str = include_str!("../schemas/quadsim/ActuatorCommand.json");
    #[cfg(test)]
    pub const TRACKING_ERROR: &str = include_str!("../schemas/quadsim/TrackingError.json");
    #[cfg(test)]
    pub const CYCLE: &str = include_str!("../schemas/quadsim/Cycle.json");
    pub const GAP: &str = include_str!("../schemas/quadsim/Gap.json");
    pub const HEALTH: &str = include_str!("../schemas/quadsim/Health.json");
    pub const SCENE: &str = include_str!("../schemas/quadsim/Scene.json");
    pub const RUN: &str = include_str!("../schemas/quadsim/RunInfo.json");
    #[cfg(test)]
    pub const SENSORS: &str = include_str!("../schemas/quadsim/SensorSample.json");
    #[cfg(test)]
    pub const ESTIMATE_STATUS: &str = include_str!("../schemas/quadsim/EstimateStatus.json");
    pub const SCENE_UPDATE: &str = include_str!("../schemas/foxglove/SceneUpdate.json");
}

#[derive(Debug, Clone, Copy)]
struct Channels {
    state: u16,
    reference: u16,
    command: u16,
    error: u16,
    cycle: u16,
    gap: u16,
    health: u16,
    scene: u16,
    run: u16,
    tf: u16,
    trees: u16,
    path: u16,
}

/// The channels of the estimation topics (None: the log has no such topic).
#[derive(Debug, Clone, Copy, Default)]
struct EstimationChannels {
    sensors: Option<u16>,
    estimate: Option<u16>,
    status: Option<u16>,
}

/// What a log holds beyond the one-vehicle topics of [`FlightLog::new`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Contents {
    /// The log of a fleet of this many vehicles ([`FlightLog::new_fleet`]).
    pub fleet: Option<u32>,
    /// The sensor readings' topic [`topics::SENSORS`] (a run with `[sensors]`).
    pub sensors: bool,
    /// The estimator's topics [`topics::ESTIMATE`] and [`topics::ESTIMATE_STATUS`] (a run with
    /// `[estimator]`).
    pub estimator: bool,
}

impl Contents {
    /// The contents of a run of `scenario`'s fleet, sensors and estimator.
    pub fn of(scenario: &shared_types::config::Scenario) -> Self {
        let vehicles = scenario.fleet.vehicles;
        Self {
            fleet: (vehicles > 1).then_some(vehicles),
            sensors: scenario.sensors.enabled,
            estimator: scenario.estimator.enabled,
        }
    }
}

/// The channels of a fleet log, and its fleet size.
#[derive(Debug, Clone, Copy)]
struct FleetChannels {
    vehicles: u32,
    state: u16,
    command: u16,
    cycle: u16,
    scene: u16,
}

/// A channel of the log, as a live view advertises it: the same topic, schema and encodings as
/// in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelInfo {
    /// The channel's id in the file (the same in every segment).
    pub id: u16,
    pub topic: &'static str,
    /// `json` or `protobuf`.
    pub message_encoding: &'static str,
    pub schema_name: &'static str,
    /// `jsonschema` or `protobuf` (a serialized FileDescriptorSet).
    pub schema_encoding: &'static str,
    pub schema: &'static [u8],
}

/// Sees every message the log writes, as written (the live view, [`crate::live`]). It is called
/// on the writer's thread, so it must not wait: a tap that cannot keep up drops, and counts.
pub trait Tap: Send {
    /// The channels of a new file (the first segment, then each next one, with the same ids).
    fn channels(&mut self, channels: &[ChannelInfo]);
    /// One message: its channel id, MCAP sequence number, log time (ns of simulated time), and
    /// the bytes written to the file.
    fn message(&mut self, channel: u16, sequence: u64, log_time: u64, data: &[u8]);
}

/// Ring of recent states, to pair each command with its state for the tracking error (and
/// each estimator status with its state and estimate for the estimation error).
const STATE_RING: usize = 4096;

/// A state kept in a ring: its seq and what the errors need.
#[derive(Debug, Clone, Copy)]
struct Kept {
    seq: u64,
    position: [f64; 3],
    velocity: [f64; 3],
    euler: [f64; 3],
}

impl Kept {
    fn of(s: &VehicleState) -> Self {
        Self {
            seq: s.header.seq,
            position: s.position,
            velocity: s.velocity,
            euler: s.euler,
        }
    }
}

/// The entry of `ring` for `seq`, if it holds that one.
fn kept(ring: &[Option<Kept>], seq: u64) -> Option<Kept> {
    ring[(seq as usize) % STATE_RING].filter(|k| k.seq == seq)
}

/// Message counts per topic: the log's part of `recorder.json`. `states`, `commands` and
/// `cycles` count a fleet's messages themselves (one per tick), `*_entries` their vehicle
/// entries; `rejected` counts samples not logged because they held a non-finite number (in a
/// fleet log, one per vehicle entry left out of a fleet message); `decimated`, fleet samples
/// not written by design (a real-time fleet log keeps every `fleet_log_every`-th tick).
pub use shared_types::report::recorder::Messages as Counts;

/// The MCAP writer of a run.
pub struct FlightLog<W: Write + Seek> {
    writer: Sink<W>,
    /// How the chunks are compressed (the next segments' too).
    compression: ChunkCompression,
    /// The writer runs on a thread of its own (this function called first on it), and so will
    /// the next segment's.
    background: Option<fn()>,
    ch: Channels,
    fleet: Option<FleetChannels>,
    estimation: EstimationChannels,
    contents: Contents,
    buf: Vec<u8>,
    /// Recent true states (tracking errors, estimation errors) and estimates, by seq.
    states: Vec<Option<Kept>>,
    estimates: Vec<Option<Kept>>,
    counts: Counts,
    infos: Vec<ChannelInfo>,
    tap: Option<Box<dyn Tap>>,
}

/// The recorder's default segment length for a fleet of `vehicles`, s of simulated time: 600
/// up to 100 vehicles, then shorter in proportion (a segment's index grows with its chunks, and
/// a fleet's chunks come N times faster), never under 60.
pub fn default_segment_seconds(vehicles: u32) -> f64 {
    (600.0 * 100.0 / f64::from(vehicles.max(1))).clamp(60.0, 600.0)
}

/// A fleet's 3-D view (`/scene/fleet`) is logged every this many ticks (50 ms at 1 kHz): for
/// viewing, the fleet topics keep every tick.
pub const FLEET_SCENE_EVERY: u64 = 50;

/// Points per second of simulated time in the logged reference path.
pub const PATH_POINTS_PER_S: f64 = 20.0;
/// Most points in one `/scene/path` message (one minute of the path).
pub const PATH_SEGMENT: usize = 1200;

/// The JSON messages, serialized straight from borrowed fields (no `serde_json::Value` tree per
/// message). The per-tick ones (state, transform, reference, command, tracking error, cycle,
/// estimation) are protobuf now ([`proto`]); their JSON forms stay for the tests, which check
/// that the protobuf messages decode to exactly these.
mod msg {
    use serde::Serialize;

    #[derive(Serialize)]
    pub struct Xyz {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }

    impl From<&[f64; 3]> for Xyz {
        fn from(v: &[f64; 3]) -> Self {
            Self {
                x: v[0],
                y: v[1],
                z: v[2],
            }
        }
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Euler {
        pub phi: f64,
        pub theta: f64,
        pub psi: f64,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Rates {
        pub p: f64,
        pub q: f64,
        pub r: f64,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct State<'a> {
        pub seq: u64,
        pub t: f64,
        pub position: Xyz,
        pub velocity: Xyz,
        pub euler: Euler,
        pub body_rates: Rates,
        pub rotor_speeds: &'a [f64; 4],
    }

    #[derive(Serialize)]
    pub struct Stamp {
        pub sec: u64,
        pub nsec: u64,
    }

    #[derive(Serialize)]
    pub struct Quaternion {
        pub x: f64,
        pub y: f64,
        pub z: f64,
        pub w: f64,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Reference {
        pub seq: u64,
        pub t: f64,
        pub position: Xyz,
        pub velocity: Xyz,
        pub acceleration: Xyz,
        pub jerk: Xyz,
        pub snap: Xyz,
        pub psi: f64,
        pub psi_dot: f64,
        pub psi_ddot: f64,
    }

    /// Four values keyed x, y, z, psi: the Lyapunov values of the four subsystems, or a
    /// reference (position and yaw).
    #[derive(Serialize)]
    pub struct XyzPsi {
        pub z: f64,
        pub x: f64,
        pub y: f64,
        pub psi: f64,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Command {
        pub seq: u64,
        pub t: f64,
        pub u1: f64,
        pub u2: f64,
        pub u3: f64,
        pub u4: f64,
        pub saturation: u32,
        pub saturation_flags: Vec<&'static str>,
        pub lyapunov: XyzPsi,
        pub reference: XyzPsi,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub applied: Option<bool>,
    }

    #[derive(Serialize)]
    pub struct Health {
        pub seq: u64,
        pub t: f64,
        pub vehicle: u32,
        pub health: u32,
        pub subsystems: Vec<&'static str>,
        pub ratio: XyzPsi,
        pub lyapunov: XyzPsi,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct TrackingError {
        pub seq: u64,
        pub t: f64,
        pub x: f64,
        pub y: f64,
        pub z: f64,
        pub psi: f64,
    }

    /// The names of the [`shared_types::sensor`] bits of a bit set, in bit order, written
    /// straight into the message (no list built first).
    #[cfg(test)]
    pub struct Readings(pub u32);

    #[cfg(test)]
    impl Serialize for Readings {
        fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
            serializer.collect_seq(super::reading_names(self.0))
        }
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Imu {
        pub t: f64,
        pub gyro: Xyz,
        pub accel: Xyz,
        pub saturated: bool,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Barometer {
        pub t: f64,
        pub altitude: f64,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Magnetometer {
        pub t: f64,
        pub field: Xyz,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Fix {
        pub measured_t: f64,
        pub available_t: f64,
        pub position: Xyz,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Sensors<'a> {
        pub seq: u64,
        pub t: f64,
        pub present: Readings,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub imu: Option<Imu>,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub barometer: Option<Barometer>,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub magnetometer: Option<Magnetometer>,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub fix: Option<Fix>,
        pub rotor_speeds: &'a [f64; 4],
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Status {
        pub seq: u64,
        pub t: f64,
        pub position_sigma: Xyz,
        pub position_3sigma: Xyz,
        pub position_minus_3sigma: Xyz,
        pub velocity_sigma: Xyz,
        pub velocity_3sigma: Xyz,
        pub velocity_minus_3sigma: Xyz,
        pub attitude_sigma: Xyz,
        pub attitude_3sigma: Xyz,
        pub attitude_minus_3sigma: Xyz,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub position_error: Option<Xyz>,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub velocity_error: Option<Xyz>,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub attitude_error: Option<Xyz>,
        pub accel_bias: Xyz,
        pub gyro_bias: Xyz,
        pub rejected: u32,
        pub rejected_readings: Readings,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub compute_cpu_us: Option<f64>,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub sensors_to_publish_us: Option<f64>,
    }

    #[cfg(test)]
    #[derive(Serialize)]
    pub struct Cycle {
        pub seq: u64,
        pub t: f64,
        pub outcome: &'static str,
        pub host_stalls: u64,
        pub loop_misses: u64,
        pub slips: u64,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub round_trip_us: Option<f64>,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub wake_jitter_us: Option<f64>,
        #[serde(skip_serializing_if = "Option::is_none")]
        pub deadline_slack_us: Option<f64>,
    }
}

/// The fleet's 3D view: Foxglove SceneUpdate entities, serialized from plain structs.
mod scene {
    use super::msg::{Quaternion, Stamp, Xyz};
    use serde::ser::{SerializeSeq, Serializer};
    use serde::Serialize;
    use shared_types::{Finite, VehicleState};

    /// Airframe box (x, y, z), m: about a small quadrotor's span, flat.
    const AIRFRAME: [f64; 3] = [0.3, 0.3, 0.06];
    /// Heading arrow: shaft length and diameter, head length and diameter, m.
    const ARROW: [f64; 4] = [0.25, 0.02, 0.08, 0.06];

    #[derive(Serialize)]
    pub struct Update<'a> {
        pub deletions: [(); 0],
        pub entities: Entities<'a>,
    }

    /// The entities of the finite states, serialized one by one (no list built first).
    pub struct Entities<'a>(pub &'a [VehicleState]);

    impl Serialize for Entities<'_> {
        fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
            let mut seq = serializer.serialize_seq(None)?;
            for s in self.0.iter().filter(|s| s.is_finite()) {
                seq.serialize_element(&Entity::vehicle(s))?;
            }
            seq.end()
        }
    }

    /// The entity id `vehicle/<i>`, written straight into the message.
    pub struct VehicleId(pub u32);

    impl Serialize for VehicleId {
        fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
            serializer.collect_str(&format_args!("vehicle/{}", self.0))
        }
    }

    #[derive(Serialize)]
    pub struct Color {
        pub r: f64,
        pub g: f64,
        pub b: f64,
        pub a: f64,
    }

    #[derive(Serialize)]
    pub struct Pose {
        pub position: Xyz,
        pub orientation: Quaternion,
    }

    #[derive(Serialize)]
    pub struct Cube {
        pub pose: Pose,
        pub size: Xyz,
        pub color: Color,
    }

    #[derive(Serialize)]
    pub struct Arrow {
        pub pose: Pose,
        pub shaft_length: f64,
        pub shaft_diameter: f64,
        pub head_length: f64,
        pub head_diameter: f64,
        pub color: Color,
    }

    #[derive(Serialize)]
    pub struct Entity {
        pub timestamp: Stamp,
        pub frame_id: &'static str,
        pub id: VehicleId,
        pub lifetime: Stamp,
        pub frame_locked: bool,
        pub metadata: [(); 0],
        pub arrows: [Arrow; 1],
        pub cubes: [Cube; 1],
        pub spheres: [(); 0],
        pub cylinders: [(); 0],
        pub lines: [(); 0],
        pub triangles: [(); 0],
        pub texts: [(); 0],
        pub models: [(); 0],
    }

    fn pose(s: &VehicleState) -> Pose {
        let [x, y, z, w] = super::quaternion(&s.euler);
        Pose {
            position: (&s.position).into(),
            orientation: Quaternion { x, y, z, w },
        }
    }

    impl Entity {
        /// The entity `vehicle/<i>` of one vehicle's state.
        pub fn vehicle(s: &VehicleState) -> Self {
            let t = s.header.sim_time_ns;
            Self {
                timestamp: Stamp {
                    sec: t / 1_000_000_000,
                    nsec: t % 1_000_000_000,
                },
                frame_id: "world",
                id: VehicleId(s.header.vehicle),
                lifetime: Stamp { sec: 0, nsec: 0 },
                frame_locked: false,
                metadata: [],
                arrows: [Arrow {
                    pose: pose(s),
                    shaft_length: ARROW[0],
                    shaft_diameter: ARROW[1],
                    head_length: ARROW[2],
                    head_diameter: ARROW[3],
                    color: Color {
                        r: 0.9,
                        g: 0.2,
                        b: 0.1,
                        a: 1.0,
                    },
                }],
                cubes: [Cube {
                    pose: pose(s),
                    size: (&AIRFRAME).into(),
                    color: Color {
                        r: 0.2,
                        g: 0.4,
                        b: 0.9,
                        a: 0.9,
                    },
                }],
                spheres: [],
                cylinders: [],
                lines: [],
                triangles: [],
                texts: [],
                models: [],
            }
        }
    }
}

/// Microseconds of a duration in ns, None for [`NO_DURATION`] (absent values are omitted:
/// Foxglove's schema parser takes no nullable types).
#[cfg(test)]
fn opt_us(ns: u64) -> Option<f64> {
    (ns != NO_DURATION).then_some(ns as f64 * 1e-3)
}

/// A point of a foxglove line primitive.
#[derive(Debug, Clone, Copy, Serialize)]
struct Point {
    x: f64,
    y: f64,
    z: f64,
}

fn stamp(ns: u64) -> serde_json::Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// Quaternion (x, y, z, w) of the ZYX Euler angles (phi, theta, psi): q = q_z(psi) q_y(theta) q_x(phi).
pub fn quaternion(euler: &[f64; 3]) -> [f64; 4] {
    let (sp, cp) = (euler[0] / 2.0).sin_cos();
    let (st, ct) = (euler[1] / 2.0).sin_cos();
    let (ss, cs) = (euler[2] / 2.0).sin_cos();
    [
        sp * ct * cs - cp * st * ss,
        cp * st * cs + sp * ct * ss,
        cp * ct * ss - sp * st * cs,
        cp * ct * cs + sp * st * ss,
    ]
}

/// Names of the saturation bits, in bit order.
pub fn saturation_names(bits: u32) -> Vec<&'static str> {
    [
        (saturation::THRUST_MIN, "thrust_min"),
        (saturation::TILT_THETA, "tilt_theta"),
        (saturation::TILT_PHI, "tilt_phi"),
        (saturation::COSINE_GUARD, "cosine_guard"),
        (saturation::ROTOR_LIMIT, "rotor_limit"),
        (saturation::FAILSAFE, "failsafe"),
    ]
    .into_iter()
    .filter(|(b, _)| bits & b != 0)
    .map(|(_, n)| n)
    .collect()
}

/// Names of the readings' bits ([`shared_types::sensor`]), in bit order.
pub fn reading_names(bits: u32) -> impl Iterator<Item = &'static str> {
    [
        (sensor::IMU, "imu"),
        (sensor::BAROMETER, "barometer"),
        (sensor::MAGNETOMETER, "magnetometer"),
        (sensor::FIX, "fix"),
    ]
    .into_iter()
    .filter(move |(b, _)| bits & b != 0)
    .map(|(_, n)| n)
}

/// The rotation from the attitude `from` to the attitude `to` (ZYX Euler angles each) as a
/// rotation vector in `from`'s body frame, rad: Log(q_from^-1 q_to), the angle in [0, pi].
pub fn attitude_difference(from: &[f64; 3], to: &[f64; 3]) -> [f64; 3] {
    let [ax, ay, az, aw] = quaternion(from);
    let [bx, by, bz, bw] = quaternion(to);
    // conj(a) * b
    let w = aw * bw + ax * bx + ay * by + az * bz;
    let x = aw * bx - ax * bw - ay * bz + az * by;
    let y = aw * by + ax * bz - ay * bw - az * bx;
    let z = aw * bz - ax * by + ay * bx - az * bw;
    // The shorter way round: q and -q are the same rotation.
    let (w, v) = if w < 0.0 {
        (-w, [-x, -y, -z])
    } else {
        (w, [x, y, z])
    };
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n < 1e-12 {
        // Small angle: Log(q) = 2 v / w to first order.
        return v.map(|c| 2.0 * c / w.max(1e-300));
    }
    let angle = 2.0 * n.atan2(w);
    v.map(|c| c * angle / n)
}

impl FlightLog<BufWriter<File>> {
    /// Creates `path` (truncating it).
    pub fn create(path: &Path, run: &serde_json::Value) -> Result<Self, LogError> {
        let file = File::create(path).map_err(|source| LogError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::new(BufWriter::with_capacity(1 << 16, file), run)
    }

    /// Creates `path` (truncating it) as the log of a fleet of `vehicles` vehicles: see
    /// [`FlightLog::new_fleet`].
    pub fn create_fleet(
        path: &Path,
        run: &serde_json::Value,
        vehicles: u32,
    ) -> Result<Self, LogError> {
        let file = File::create(path).map_err(|source| LogError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::new_fleet(BufWriter::with_capacity(1 << 16, file), run, vehicles)
    }

    /// Creates `path` (truncating it) as [`FlightLog::create`] or, for `vehicles` > 1,
    /// [`FlightLog::create_fleet`], with a [`Tap`] (the live view): see
    /// [`FlightLog::new_tapped`].
    pub fn create_tapped(
        path: &Path,
        run: &serde_json::Value,
        vehicles: u32,
        tap: Box<dyn Tap>,
    ) -> Result<Self, LogError> {
        let file = File::create(path).map_err(|source| LogError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let fleet = (vehicles > 1).then_some(vehicles);
        Self::new_tapped(BufWriter::with_capacity(1 << 16, file), run, fleet, tap)
    }

    /// Creates `path` (truncating it) as the log of `contents`, with a [`Tap`] when given: see
    /// [`FlightLog::with_contents`].
    pub fn create_with(
        path: &Path,
        run: &serde_json::Value,
        contents: Contents,
        tap: Option<Box<dyn Tap>>,
    ) -> Result<Self, LogError> {
        let file = File::create(path).map_err(|source| LogError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::with_contents(BufWriter::with_capacity(1 << 16, file), run, contents, tap)
    }
}

impl<W: Write + Seek> FlightLog<W> {
    /// Starts a log; `run` is the free-form run description of the `/quadsim/run` message.
    pub fn new(w: W, run: &serde_json::Value) -> Result<Self, LogError> {
        Self::start(w, run, None)
    }

    /// Starts the log of a fleet of `vehicles` vehicles: every channel of [`FlightLog::new`],
    /// and the fleet topics, on which one message per tick carries every vehicle:
    /// [`topics::FLEET_STATE`], [`topics::FLEET_COMMAND`], [`topics::FLEET_CYCLE`] (protobuf,
    /// the schema embedded, see [`fleet`]) and the 3D view [`topics::SCENE_FLEET`].
    pub fn new_fleet(w: W, run: &serde_json::Value, vehicles: u32) -> Result<Self, LogError> {
        Self::start(w, run, Some(vehicles))
    }

    /// Starts the log of `contents`: the channels of [`FlightLog::new`], those of a fleet
    /// ([`FlightLog::new_fleet`]), and the estimation topics asked for; every message, from the
    /// first, is also handed to `tap` when given. The channels come in that order, so that a
    /// log without the estimation topics has the ids it had before they existed.
    pub fn with_contents(
        w: W,
        run: &serde_json::Value,
        contents: Contents,
        tap: Option<Box<dyn Tap>>,
    ) -> Result<Self, LogError> {
        Self::start_tapped(w, run, contents, tap)
    }

    /// A log of one vehicle (`fleet` None) is written exactly as it was before fleets existed.
    fn start(w: W, run: &serde_json::Value, fleet: Option<u32>) -> Result<Self, LogError> {
        let contents = Contents {
            fleet,
            ..Contents::default()
        };
        Self::start_tapped(w, run, contents, None)
    }

    /// [`FlightLog::start`] with a [`Tap`] that sees every message from the first (the run
    /// description) on.
    fn start_tapped(
        w: W,
        run: &serde_json::Value,
        contents: Contents,
        mut tap: Option<Box<dyn Tap>>,
    ) -> Result<Self, LogError> {
        let fleet = contents.fleet;
        let compression = ChunkCompression::from_env()?;
        let mut writer = McapFile::new(w, concat!("quadsim ", env!("CARGO_PKG_VERSION")))?;
        writer.set_compression(compression)?;
        let mut infos = Vec::new();
        let mut channel = |topic: &'static str,
                           name: &'static str,
                           (encoding, schema): (&'static str, &'static [u8])|
         -> Result<u16, LogError> {
            let schema_encoding = if encoding == "json" {
                "jsonschema"
            } else {
                "protobuf"
            };
            let id = writer.add_schema(name, schema_encoding, schema)?;
            let id = writer.add_channel(id, topic, encoding)?;
            infos.push(ChannelInfo {
                id,
                topic,
                message_encoding: encoding,
                schema_name: name,
                schema_encoding,
                schema,
            });
            Ok(id)
        };
        let json = |schema: &'static str| ("json", schema.as_bytes());
        let pb = ("protobuf", proto::descriptor_bytes());
        let ch = Channels {
            state: channel(topics::STATE, proto::VEHICLE_STATE.full_name, pb)?,
            reference: channel(topics::REFERENCE, proto::REFERENCE_SAMPLE.full_name, pb)?,
            command: channel(topics::COMMAND, proto::ACTUATOR_COMMAND.full_name, pb)?,
            error: channel(topics::TRACKING_ERROR, proto::TRACKING_ERROR.full_name, pb)?,
            cycle: channel(topics::CYCLE, proto::CYCLE.full_name, pb)?,
            gap: channel(topics::GAP, "quadsim.Gap", json(schemas::GAP))?,
            health: channel(topics::HEALTH, "quadsim.Health", json(schemas::HEALTH))?,
            scene: channel(topics::SCENE, "quadsim.Scene", json(schemas::SCENE))?,
            run: channel(topics::RUN, "quadsim.RunInfo", json(schemas::RUN))?,
            tf: channel(
                topics::TF,
                proto::FRAME_TRANSFORM.full_name,
                ("protobuf", proto::FRAME_TRANSFORM_DESCRIPTOR),
            )?,
            trees: channel(
                topics::TREES,
                "foxglove.SceneUpdate",
                json(schemas::SCENE_UPDATE),
            )?,
            path: channel(
                topics::PATH,
                "foxglove.SceneUpdate",
                json(schemas::SCENE_UPDATE),
            )?,
        };
        let fleet_pb = ("protobuf", fleet::descriptor_bytes());
        let fleet = match fleet {
            None => None,
            Some(vehicles) => Some(FleetChannels {
                vehicles,
                scene: channel(
                    topics::SCENE_FLEET,
                    "foxglove.SceneUpdate",
                    json(schemas::SCENE_UPDATE),
                )?,
                state: channel(topics::FLEET_STATE, fleet::names::FLEET_STATE, fleet_pb)?,
                command: channel(topics::FLEET_COMMAND, fleet::names::FLEET_COMMAND, fleet_pb)?,
                cycle: channel(topics::FLEET_CYCLE, fleet::names::FLEET_CYCLE, fleet_pb)?,
            }),
        };
        let estimation = EstimationChannels {
            sensors: contents
                .sensors
                .then(|| channel(topics::SENSORS, proto::SENSOR_SAMPLE.full_name, pb))
                .transpose()?,
            estimate: contents
                .estimator
                .then(|| channel(topics::ESTIMATE, proto::VEHICLE_STATE.full_name, pb))
                .transpose()?,
            status: contents
                .estimator
                .then(|| {
                    channel(
                        topics::ESTIMATE_STATUS,
                        proto::ESTIMATE_STATUS.full_name,
                        pb,
                    )
                })
                .transpose()?,
        };
        let mut log = Self {
            writer: Sink::here(writer),
            compression,
            background: None,
            ch,
            fleet,
            estimation,
            contents,
            buf: Vec::with_capacity(4096),
            states: vec![None; STATE_RING],
            estimates: vec![None; STATE_RING],
            counts: Counts::default(),
            infos,
            tap: None,
        };
        if let Some(tap) = tap.as_mut() {
            tap.channels(&log.infos);
        }
        log.tap = tap;
        log.put(ch.run, 0, 0, run)?;
        Ok(log)
    }

    /// Starts a log (of a fleet of `fleet` vehicles, or of one vehicle) whose every message,
    /// from the first, is also handed to `tap` (the live view). The file is the same as without.
    pub fn new_tapped(
        w: W,
        run: &serde_json::Value,
        fleet: Option<u32>,
        tap: Box<dyn Tap>,
    ) -> Result<Self, LogError> {
        let contents = Contents {
            fleet,
            ..Contents::default()
        };
        Self::start_tapped(w, run, contents, Some(tap))
    }

    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// The channels of this file.
    pub fn channels(&self) -> &[ChannelInfo] {
        &self.infos
    }

    fn put<T: Serialize>(
        &mut self,
        channel: u16,
        seq: u64,
        log_time: u64,
        msg: &T,
    ) -> Result<(), LogError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg)?;
        self.put_buf(channel, seq, log_time)
    }

    /// Writes the message encoded in `buf` on `channel`.
    fn put_buf(&mut self, channel: u16, seq: u64, log_time: u64) -> Result<(), LogError> {
        let header = MessageHeader {
            channel_id: channel,
            sequence: seq as u32,
            log_time,
            publish_time: log_time,
        };
        self.writer.write(&header, &self.buf)?;
        if let Some(tap) = self.tap.as_mut() {
            tap.message(channel, seq, log_time, &self.buf);
        }
        Ok(())
    }

    /// The photogrammetric scene: `/quadsim/scene`, the trees as cylinders and the reference path
    /// as a line (Foxglove SceneUpdate), at log time 0.
    pub fn write_scene(&mut self, planner: &Planner, duration: f64) -> Result<(), LogError> {
        self.write_scene_window(planner, duration, None)
    }

    /// [`FlightLog::write_scene`] for one segment of a long run: the reference path's messages
    /// that overlap `window` (seconds of simulated time) only, so that a segment's scene stays
    /// small however long the run.
    pub fn write_scene_window(
        &mut self,
        planner: &Planner,
        duration: f64,
        window: Option<(f64, f64)>,
    ) -> Result<(), LogError> {
        let g = planner.geometry();
        let s = planner.slalom();
        let m = |v: &planner::Measured| json!({"value": v.value, "sigma": v.sigma});
        let trees: Vec<_> = g
            .trees
            .iter()
            .map(|t| {
                json!({"index": t.index, "centre": {"x": t.centre[0], "y": t.centre[1]},
                       "size": {"x": t.size[0], "y": t.size[1]}})
            })
            .collect();
        let scene = json!({
            "w_f": m(&g.w_f), "w_s1": m(&g.w_s1), "w_s2": m(&g.w_s2), "t_t": m(&g.t_t),
            "f_ref": m(&g.frequency()),
            "amplitude": s.amplitude(), "speed": s.speed(), "altitude": s.altitude(),
            "trees": trees,
        });
        self.put(self.ch.scene, 0, 0, &scene)?;

        let identity = json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                              "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
        let entity = |id: &str,
                      cylinders: Vec<serde_json::Value>,
                      lines: Vec<serde_json::Value>| {
            json!({
                "timestamp": stamp(0), "frame_id": "world", "id": id,
                "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
                "arrows": [], "cubes": [], "spheres": [], "cylinders": cylinders, "lines": lines,
                "triangles": [], "texts": [], "models": [],
            })
        };
        // Trees are taller than the flight altitude: 3 m cylinders standing on the ground.
        let height = 3.0;
        let cylinders: Vec<_> = g
            .trees
            .iter()
            .map(|t| {
                json!({
                    "pose": {"position": {"x": t.centre[0], "y": t.centre[1], "z": height / 2.0},
                             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                    "size": {"x": t.size[0], "y": t.size[1], "z": height},
                    "bottom_scale": 1.0, "top_scale": 1.0,
                    "color": {"r": 0.13, "g": 0.55, "b": 0.13, "a": 0.9},
                })
            })
            .collect();
        let trees = json!({"deletions": [], "entities": [entity("trees", cylinders, vec![])]});
        self.put(self.ch.trees, 0, 0, &trees)?;

        // The reference path at PATH_POINTS_PER_S, in messages of at most PATH_SEGMENT points
        // (entities reference_path/0, /1, ...; each segment starts where the previous ended), so
        // that a long run's path never becomes one message as large as the run.
        let n = (duration * PATH_POINTS_PER_S).ceil().max(2.0) as usize;
        let mut first = 0usize;
        let mut segment = 0usize;
        while first < n {
            let last = (first + PATH_SEGMENT).min(n);
            let (from, to) = (
                duration * first as f64 / n as f64,
                duration * last as f64 / n as f64,
            );
            if window.is_some_and(|(a, b)| to < a || from > b) {
                first = last;
                segment += 1;
                continue;
            }
            let points: Vec<Point> = (first..=last)
                .map(|i| {
                    let p = planner.at_time(duration * i as f64 / n as f64).position;
                    Point {
                        x: p[0],
                        y: p[1],
                        z: p[2],
                    }
                })
                .collect();
            let line = json!({
                "type": 0, "pose": identity, "thickness": 0.03, "scale_invariant": false,
                "points": points, "color": {"r": 0.9, "g": 0.6, "b": 0.1, "a": 1.0},
                "colors": [], "indices": [],
            });
            let id = format!("reference_path/{segment}");
            let path = json!({"deletions": [], "entities": [entity(&id, vec![], vec![line])]});
            self.put(self.ch.path, segment as u64, 0, &path)?;
            first = last;
            segment += 1;
        }
        Ok(())
    }

    /// A state sample, and the world -> body transform.
    pub fn write_state(&mut self, s: &VehicleState) -> Result<(), LogError> {
        if !s.is_finite() {
            self.counts.rejected += 1;
            return Ok(());
        }
        let t = s.header.sim_time_ns;
        proto::encode_state(&mut self.buf, s);
        self.put_buf(self.ch.state, s.header.seq, t)?;
        proto::encode_frame_transform(&mut self.buf, s);
        self.put_buf(self.ch.tf, s.header.seq, t)?;
        self.keep_truth(s);
        self.counts.states += 1;
        Ok(())
    }

    /// A reference sample (logged at its own simulation time).
    pub fn write_reference(&mut self, r: &ReferenceSample) -> Result<(), LogError> {
        if !r.is_finite() {
            self.counts.rejected += 1;
            return Ok(());
        }
        proto::encode_reference(&mut self.buf, r);
        self.put_buf(self.ch.reference, r.header.seq, r.header.sim_time_ns)?;
        self.counts.references += 1;
        Ok(())
    }

    /// A command; `applied`: whether the plant applied it on time (None: not known). Also the
    /// tracking error of its state, when that state was logged.
    pub fn write_command(
        &mut self,
        c: &ActuatorCommand,
        applied: Option<bool>,
    ) -> Result<(), LogError> {
        if !c.is_finite() {
            self.counts.rejected += 1;
            return Ok(());
        }
        let t = c.header.sim_time_ns;
        proto::encode_command(&mut self.buf, c, applied);
        // The MCAP sequence is the command's own (consecutive) number, so that a reader finds a
        // lost command from the file alone; the message's `seq` is the state it answers.
        self.put_buf(self.ch.command, c.header.seq, t)?;
        self.counts.commands += 1;
        self.write_health(c)?;
        // A fleet log's ring holds vehicle 0's states ([`FlightLog::keep_truth`]): no tracking
        // error is written for a fleet.
        if self.fleet.is_some() {
            return Ok(());
        }
        if let Some(s) = kept(&self.states, c.state_seq) {
            let (seq, p, psi) = (s.seq, s.position, s.euler[2]);
            let r = c.reference;
            let e = [p[0] - r[0], p[1] - r[1], p[2] - r[2], psi - r[3]];
            proto::encode_tracking_error(&mut self.buf, seq, t, e);
            self.put_buf(self.ch.error, seq, t)?;
            self.counts.tracking_errors += 1;
        }
        Ok(())
    }

    /// A health message on [`topics::HEALTH`] when the command carries a health flag (its
    /// MCAP sequence is the message's own count, so that a lost one shows).
    pub fn write_health(&mut self, c: &ActuatorCommand) -> Result<(), LogError> {
        if c.health == 0 {
            return Ok(());
        }
        let four = |v: &[f64; 4]| msg::XyzPsi {
            z: v[0],
            x: v[1],
            y: v[2],
            psi: v[3],
        };
        let t = c.header.sim_time_ns;
        let health = msg::Health {
            seq: c.state_seq,
            t: secs(t),
            vehicle: c.header.vehicle,
            health: c.health,
            subsystems: shared_types::health::names(c.health).collect(),
            ratio: four(&c.lyapunov_ratio),
            lyapunov: four(&c.lyapunov),
        };
        self.put(self.ch.health, self.counts.health, t, &health)?;
        self.counts.health += 1;
        Ok(())
    }

    /// A cycle report of the plant.
    pub fn write_cycle(&mut self, c: &CycleReport) -> Result<(), LogError> {
        if !c.is_finite() {
            self.counts.rejected += 1;
            return Ok(());
        }
        proto::encode_cycle(&mut self.buf, c);
        self.put_buf(self.ch.cycle, c.header.seq, c.header.sim_time_ns)?;
        self.counts.cycles += 1;
        Ok(())
    }

    /// Keeps `s` as the true state of its tick, for the estimation error of its estimator
    /// status and the tracking error of its command. [`FlightLog::write_state`] keeps every
    /// state it writes; a fleet log's writer keeps vehicle 0's state of every tick here (its
    /// fleet states may be decimated, its estimation topics are not).
    pub fn keep_truth(&mut self, s: &VehicleState) {
        if s.is_finite() {
            self.states[(s.header.seq as usize) % STATE_RING] = Some(Kept::of(s));
        }
    }

    /// The estimation channel `ch`, or the error naming `topic` for a log made without it.
    fn estimation_channel(ch: Option<u16>, topic: &'static str) -> Result<u16, LogError> {
        ch.ok_or(LogError::NotInThisLog(topic))
    }

    /// A sensor sample on [`topics::SENSORS`] (the log must have been made with
    /// [`Contents::sensors`]): each reading the sample holds, as an object of its own, at the
    /// sample's tick. A sample that holds a non-finite number is counted in
    /// [`Counts::rejected`] and not written.
    pub fn write_sensors(&mut self, s: &SensorSample) -> Result<(), LogError> {
        let ch = Self::estimation_channel(self.estimation.sensors, topics::SENSORS)?;
        if !s.is_finite() {
            self.counts.rejected += 1;
            return Ok(());
        }
        let has = |bit: u32| s.present & bit != 0;
        proto::encode_sensors(&mut self.buf, s);
        self.put_buf(ch, s.header.seq, s.header.sim_time_ns)?;
        self.counts.sensors += 1;
        for (bit, n) in [
            (sensor::IMU, &mut self.counts.imu_readings),
            (sensor::BAROMETER, &mut self.counts.barometer_readings),
            (sensor::MAGNETOMETER, &mut self.counts.magnetometer_readings),
            (sensor::FIX, &mut self.counts.fix_readings),
        ] {
            *n += u64::from(has(bit));
        }
        Ok(())
    }

    /// An estimated state on [`topics::ESTIMATE`] (schema as [`topics::STATE`]'s; the log must
    /// have been made with [`Contents::estimator`]), kept for the error of its status.
    pub fn write_estimate(&mut self, s: &VehicleState) -> Result<(), LogError> {
        let ch = Self::estimation_channel(self.estimation.estimate, topics::ESTIMATE)?;
        if !s.is_finite() {
            self.counts.rejected += 1;
            return Ok(());
        }
        proto::encode_state(&mut self.buf, s);
        self.put_buf(ch, s.header.seq, s.header.sim_time_ns)?;
        self.estimates[(s.header.seq as usize) % STATE_RING] = Some(Kept::of(s));
        self.counts.estimates += 1;
        Ok(())
    }

    /// An estimator status on [`topics::ESTIMATE_STATUS`]: the standard deviations and their
    /// 3-sigma bounds, and, when the estimate and the true state of its tick were written (or
    /// kept) before, the estimate's error against the truth (estimate minus truth; for the
    /// attitude the rotation from the true attitude to the estimate, body frame). The timing
    /// fields are written when measured (a process's; not in process).
    pub fn write_estimate_status(&mut self, s: &EstimateStatus) -> Result<(), LogError> {
        let ch = Self::estimation_channel(self.estimation.status, topics::ESTIMATE_STATUS)?;
        if !s.is_finite() {
            self.counts.rejected += 1;
            return Ok(());
        }
        let seq = s.header.seq;
        let t = s.header.sim_time_ns;
        let truth = kept(&self.states, seq);
        let estimate = kept(&self.estimates, seq);
        let pair = truth.zip(estimate);
        let diff = |a: &[f64; 3], b: &[f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let publish = s.header.publish_time_ns;
        let received = s.sensors_received_ns;
        let status = proto::Status {
            seq,
            t_ns: t,
            position_sigma: s.position_sigma,
            velocity_sigma: s.velocity_sigma,
            attitude_sigma: s.attitude_sigma,
            position_error: pair.map(|(t, e)| diff(&e.position, &t.position)),
            velocity_error: pair.map(|(t, e)| diff(&e.velocity, &t.velocity)),
            attitude_error: pair.map(|(t, e)| attitude_difference(&t.euler, &e.euler)),
            accel_bias: s.accel_bias,
            gyro_bias: s.gyro_bias,
            rejected: s.rejected,
            compute_cpu_us: (s.compute_cpu_ns > 0).then_some(s.compute_cpu_ns as f64 * 1e-3),
            sensors_to_publish_us: (received > 0 && publish >= received)
                .then(|| (publish - received) as f64 * 1e-3),
        };
        proto::encode_estimate_status(&mut self.buf, &status);
        self.put_buf(ch, seq, t)?;
        self.counts.estimate_statuses += 1;
        self.counts.estimation_errors += u64::from(pair.is_some());
        Ok(())
    }

    fn fleet_channels(&self, what: &'static str) -> Result<FleetChannels, LogError> {
        self.fleet.ok_or(LogError::NotAFleetLog(what))
    }

    /// Writes the encoded message in `buf` on `channel`, stamped with the first sample's header.
    fn put_encoded(&mut self, channel: u16, header: &shared_types::Header) -> Result<(), LogError> {
        let header = MessageHeader {
            channel_id: channel,
            sequence: header.seq as u32,
            log_time: header.sim_time_ns,
            publish_time: header.sim_time_ns,
        };
        self.writer.write(&header, &self.buf)?;
        if let Some(tap) = self.tap.as_mut() {
            tap.message(
                channel,
                u64::from(header.sequence),
                header.log_time,
                &self.buf,
            );
        }
        Ok(())
    }

    /// One tick of the fleet's states (one state per vehicle, in any order): one
    /// `quadsim.FleetState` on [`topics::FLEET_STATE`], at the first state's time. A state that
    /// holds a non-finite number is left out of the message and counted in
    /// [`Counts::rejected`]: the other vehicles' states of the tick are still worth having, and
    /// the controller rejects that vehicle's state the same way. Nothing is written for an
    /// empty slice. Counts one state message and [`Counts::state_entries`] per entry written.
    pub fn write_fleet_states(&mut self, states: &[VehicleState]) -> Result<(), LogError> {
        let ch = self.fleet_channels(topics::FLEET_STATE)?;
        let Some(first) = states.first() else {
            return Ok(());
        };
        let done = fleet::encode_fleet_state(&mut self.buf, ch.vehicles, states);
        self.put_encoded(ch.state, &first.header)?;
        self.counts.states += 1;
        self.counts.state_entries += done.entries;
        self.counts.rejected += done.rejected;
        Ok(())
    }

    /// One tick of the fleet's commands: one `quadsim.FleetCommand` on
    /// [`topics::FLEET_COMMAND`]; `applied` as in [`FlightLog::write_command`], for every entry.
    /// Non-finite commands are left out and counted as in [`FlightLog::write_fleet_states`].
    /// No tracking error is written for a fleet: the fleet states and commands hold what it is
    /// computed from.
    pub fn write_fleet_commands(
        &mut self,
        commands: &[ActuatorCommand],
        applied: Option<bool>,
    ) -> Result<(), LogError> {
        let ch = self.fleet_channels(topics::FLEET_COMMAND)?;
        let Some(first) = commands.first() else {
            return Ok(());
        };
        let done = fleet::encode_fleet_command(&mut self.buf, ch.vehicles, commands, applied);
        self.put_encoded(ch.command, &first.header)?;
        self.counts.commands += 1;
        self.counts.command_entries += done.entries;
        self.counts.rejected += done.rejected;
        for c in commands {
            if c.is_finite() {
                self.write_health(c)?;
            }
        }
        Ok(())
    }

    /// One tick of the plant's cycle reports: one `quadsim.FleetCycle` on
    /// [`topics::FLEET_CYCLE`] (the durations and counts of the first report, an entry per
    /// vehicle); non-finite reports are left out and counted as in
    /// [`FlightLog::write_fleet_states`].
    pub fn write_fleet_cycles(&mut self, cycles: &[CycleReport]) -> Result<(), LogError> {
        let ch = self.fleet_channels(topics::FLEET_CYCLE)?;
        let Some(first) = cycles.first() else {
            return Ok(());
        };
        let done = fleet::encode_fleet_cycle(&mut self.buf, ch.vehicles, cycles);
        self.put_encoded(ch.cycle, &first.header)?;
        self.counts.cycles += 1;
        self.counts.cycle_entries += done.entries;
        self.counts.rejected += done.rejected;
        Ok(())
    }

    /// A fleet sample received and deliberately not written (decimation): counted in
    /// [`Counts::decimated`].
    pub fn skip_fleet_sample(&mut self) {
        self.counts.decimated += 1;
    }

    /// The fleet in 3D: one Foxglove SceneUpdate on [`topics::SCENE_FLEET`] with an entity
    /// `vehicle/<i>` per vehicle (frame `world`, as `/tf` and the trees): a flat box for the
    /// airframe at the vehicle's position and attitude, and an arrow along its body x axis for
    /// the heading. Each update replaces the entities of the previous one. This is for the eye,
    /// not for analysis: the caller decimates (the recorder calls it every 50 ms of simulated
    /// time); non-finite states are left out (not counted: their fleet state counts them).
    pub fn write_fleet_scene(&mut self, states: &[VehicleState]) -> Result<(), LogError> {
        let ch = self.fleet_channels(topics::SCENE_FLEET)?;
        let Some(first) = states.first() else {
            return Ok(());
        };
        let t = first.header.sim_time_ns;
        let update = scene::Update {
            deletions: [],
            entities: scene::Entities(states),
        };
        self.put(ch.scene, first.header.seq, t, &update)
    }

    /// A gap in a topic's sequence numbers: samples `expected..received` never arrived.
    pub fn write_gap(
        &mut self,
        topic: &str,
        t_ns: u64,
        expected: u64,
        received: u64,
    ) -> Result<(), LogError> {
        let missing = received.saturating_sub(expected);
        let msg = json!({"topic": topic, "t": secs(t_ns), "expected_seq": expected,
                         "received_seq": received, "missing": missing});
        self.put(self.ch.gap, self.counts.gaps, t_ns, &msg)?;
        self.counts.gaps += 1;
        self.counts.missing += missing;
        match topic {
            topics::STATE | topics::FLEET_STATE => self.counts.missing_states += missing,
            topics::COMMAND | topics::FLEET_COMMAND => self.counts.missing_commands += missing,
            topics::REFERENCE => self.counts.missing_references += missing,
            topics::CYCLE | topics::FLEET_CYCLE => self.counts.missing_cycles += missing,
            topics::SENSORS => self.counts.missing_sensors += missing,
            topics::ESTIMATE => self.counts.missing_estimates += missing,
            topics::ESTIMATE_STATUS => self.counts.missing_estimate_statuses += missing,
            _ => {}
        }
        Ok(())
    }

    /// Ends this file (summary and footer) and goes on in `w`, a new complete MCAP with the same
    /// channels and the run description `run`: one segment of a long run. The counts go on, and
    /// so does the ring of states that pairs commands with their tracking error.
    pub fn next_segment<W2: Write + Seek + Send + 'static>(
        self,
        w: W2,
        run: &serde_json::Value,
    ) -> Result<FlightLog<W2>, LogError> {
        let (next, this) = self.split_segment(w, run)?;
        this.finish()?;
        Ok(next)
    }

    /// [`FlightLog::next_segment`] in two steps: goes on in `w` at once, and returns this file,
    /// whose summary and footer are still to write ([`Unfinished::finish`]), for a thread that
    /// does not hold up the one that logs (the summary of a large segment takes milliseconds).
    ///
    /// A log whose writer runs in the background ([`FlightLog::in_background`]) goes on in a
    /// new background writer.
    pub fn split_segment<W2: Write + Seek + Send + 'static>(
        mut self,
        w: W2,
        run: &serde_json::Value,
    ) -> Result<(FlightLog<W2>, Unfinished<W>), LogError> {
        let tap = self.tap.take();
        let mut next = FlightLog::start_tapped(w, run, self.contents, tap)?;
        if next.compression != self.compression {
            next.set_compression(self.compression)?;
        }
        if let Some(init) = self.background {
            next = next.in_background(init)?;
        }
        next.states = std::mem::take(&mut self.states);
        next.estimates = std::mem::take(&mut self.estimates);
        next.counts = self.counts;
        Ok((next, Unfinished(self.writer)))
    }

    /// Closes the open chunk and flushes it to the file: what is written so far survives a kill.
    /// A background writer does it after the records sent before, without making the caller
    /// wait.
    pub fn flush(&mut self) -> Result<(), LogError> {
        self.writer.flush()
    }

    /// How the chunks are compressed from now on (the open chunk is closed first), in this
    /// segment and the next. The default is [`ChunkCompression::ENV`]'s, else zstd level -1.
    pub fn set_compression(&mut self, c: ChunkCompression) -> Result<(), LogError> {
        self.writer.set_compression(c)?;
        self.compression = c;
        Ok(())
    }

    /// How the chunks are compressed.
    pub fn compression(&self) -> ChunkCompression {
        self.compression
    }

    /// Finishes the file and gives back the writer it was written into.
    #[cfg(test)]
    fn finish_into_inner(self) -> W {
        let mut file = self.writer.into_file().unwrap();
        file.finish().unwrap();
        file.into_inner()
    }

    /// Writes the summary and footer (after every record sent to a background writer), and
    /// returns the first error the writer met, if any.
    pub fn finish(self) -> Result<Counts, LogError> {
        let mut file = self.writer.into_file()?;
        file.finish()?;
        Ok(self.counts)
    }

    /// Moves the MCAP writer (its indexes and the compression of its chunks) to a thread of its
    /// own, which calls `init` first (e.g. to leave a real-time priority it would inherit). The
    /// messages are still encoded, counted and handed to the tap on the caller's thread; they
    /// are built into the open chunk there, and each full chunk ([`CHUNK_BYTES`]) goes to the
    /// writer through a bounded channel (at most [`CHUNKS_IN_FLIGHT`] chunks): when it is full
    /// the caller waits, so nothing is lost. The writer's first error comes back from the next
    /// call that hands it something ([`FlightLog::flush`], a full chunk) and from
    /// [`FlightLog::finish`].
    /// The next segments' writers ([`FlightLog::split_segment`]) run in the background too.
    pub fn in_background(mut self, init: fn()) -> Result<Self, LogError>
    where
        W: Send + 'static,
    {
        self.background = Some(init);
        if !matches!(self.writer.to, To::Here(_)) {
            return Ok(self);
        }
        let To::Here(file) = std::mem::replace(&mut self.writer.to, To::Gone) else {
            unreachable!("checked above")
        };
        self.writer.to = To::Thread(Background::start(*file, init)?);
        Ok(self)
    }
}

/// A segment whose summary and footer are still to write ([`FlightLog::split_segment`]).
pub struct Unfinished<W: Write + Seek>(Sink<W>);

impl<W: Write + Seek> Unfinished<W> {
    /// Writes the summary and footer (after every record sent to a background writer).
    pub fn finish(self) -> Result<(), LogError> {
        self.0.into_file()?.finish()?;
        Ok(())
    }
}

/// The open chunk is handed to the writer (compressed and written) once its records hold this
/// many bytes, uncompressed.
pub const CHUNK_BYTES: usize = 256 * 1024;
/// Chunks on their way to a background writer, at most, before the caller waits.
pub const CHUNKS_IN_FLIGHT: usize = 16;

/// Where a log's records go: the open chunk, built on the caller's thread, then the file, here
/// or on the thread that owns it.
struct Sink<W: Write> {
    chunk: Chunk,
    to: To<W>,
}

enum To<W: Write> {
    Here(Box<McapFile<W>>),
    Thread(Background<W>),
    /// Taken ([`Sink::into_file`]).
    Gone,
}

impl<W: Write> Sink<W> {
    fn here(file: McapFile<W>) -> Self {
        Self {
            chunk: Chunk::with_capacity(CHUNK_BYTES + 4096),
            to: To::Here(Box::new(file)),
        }
    }

    #[inline]
    fn write(&mut self, header: &MessageHeader, data: &[u8]) -> Result<(), LogError> {
        self.chunk
            .message(header.channel_id, header.sequence, header.log_time, data);
        if self.chunk.len() >= CHUNK_BYTES {
            self.seal()?;
        }
        Ok(())
    }

    /// Hands the open chunk to the file.
    fn seal(&mut self) -> Result<(), LogError> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        match &mut self.to {
            To::Here(f) => f.write_chunk(&mut self.chunk),
            To::Thread(b) => {
                let next = b
                    .free
                    .try_recv()
                    .unwrap_or_else(|_| Chunk::with_capacity(CHUNK_BYTES + 4096));
                let chunk = std::mem::replace(&mut self.chunk, next);
                b.send(Job::Chunk(chunk))
            }
            To::Gone => Err(gone()),
        }
    }

    /// Closes the open chunk and flushes the file.
    fn flush(&mut self) -> Result<(), LogError> {
        self.seal()?;
        match &mut self.to {
            To::Here(f) => f.flush(),
            To::Thread(b) => b.send(Job::Flush),
            To::Gone => Err(gone()),
        }
    }

    fn set_compression(&mut self, c: ChunkCompression) -> Result<(), LogError> {
        self.seal()?;
        match &mut self.to {
            To::Here(f) => f.set_compression(c),
            To::Thread(b) => b.send(Job::Compression(c)),
            To::Gone => Err(gone()),
        }
    }

    /// The file, once every record is written to it.
    fn into_file(mut self) -> Result<McapFile<W>, LogError> {
        self.seal()?;
        match std::mem::replace(&mut self.to, To::Gone) {
            To::Here(f) => Ok(*f),
            To::Thread(b) => b.stop(),
            To::Gone => Err(gone()),
        }
    }
}

impl<W: Write> Drop for Sink<W> {
    /// A log dropped unfinished still writes what it holds (its file is finished then).
    fn drop(&mut self) {
        if !matches!(self.to, To::Gone) {
            let _ = self.seal();
        }
    }
}

fn gone() -> LogError {
    LogError::Io {
        path: "(the flight log's writer thread)".into(),
        source: std::io::Error::other("the writer stopped after an error"),
    }
}

/// What a background writer is sent.
enum Job {
    /// A full chunk, to compress and write.
    Chunk(Chunk),
    Flush,
    Compression(ChunkCompression),
}

/// The handle of a background writer.
struct Background<W: Write> {
    jobs: Option<SyncSender<Job>>,
    /// Emptied chunks coming back, for reuse (no allocation per chunk once warm).
    free: Receiver<Chunk>,
    thread: Option<JoinHandle<Result<McapFile<W>, LogError>>>,
}

impl<W: Write> Background<W> {
    fn start(mut file: McapFile<W>, init: fn()) -> Result<Self, LogError>
    where
        W: Send + 'static,
    {
        let (jobs, inbox) = std::sync::mpsc::sync_channel::<Job>(CHUNKS_IN_FLIGHT);
        let (give_back, free) = std::sync::mpsc::sync_channel::<Chunk>(CHUNKS_IN_FLIGHT + 2);
        let thread = std::thread::Builder::new()
            .name("flight-log".into())
            .spawn(move || -> Result<McapFile<W>, LogError> {
                init();
                for job in inbox {
                    match job {
                        Job::Chunk(mut chunk) => {
                            file.write_chunk(&mut chunk)?;
                            let _ = give_back.try_send(chunk);
                        }
                        Job::Flush => file.flush()?,
                        Job::Compression(c) => file.set_compression(c)?,
                    }
                }
                Ok(file)
            })
            .map_err(|source| LogError::Io {
                path: "(the flight log's writer thread)".into(),
                source,
            })?;
        Ok(Self {
            jobs: Some(jobs),
            free,
            thread: Some(thread),
        })
    }

    fn send(&mut self, job: Job) -> Result<(), LogError> {
        let sent = self.jobs.as_ref().map(|j| j.send(job).is_ok());
        if sent == Some(true) {
            return Ok(());
        }
        // The thread stopped: it says why.
        match self.join() {
            Err(e) => Err(e),
            Ok(_) => Err(gone()),
        }
    }

    /// Waits for the thread to write every chunk sent, and takes its file back.
    fn stop(mut self) -> Result<McapFile<W>, LogError> {
        self.join()
    }

    fn join(&mut self) -> Result<McapFile<W>, LogError> {
        drop(self.jobs.take());
        match self.thread.take() {
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(LogError::Io {
                    path: "(the flight log's writer thread)".into(),
                    source: std::io::Error::other("the thread panicked"),
                })
            }),
            None => Err(gone()),
        }
    }
}

/// File of segment `index` of the log `first` (`flight.mcap`): the first segment is `first`
/// itself, then `flight.001.mcap`, `flight.002.mcap`, ... in order.
pub fn segment_path(first: &Path, index: usize) -> std::path::PathBuf {
    if index == 0 {
        return first.to_path_buf();
    }
    let stem = first
        .file_stem()
        .map_or_else(|| "flight".into(), |s| s.to_string_lossy().to_string());
    first.with_file_name(format!("{stem}.{index:03}.mcap"))
}

/// The segment files of the log `first` that exist, in order.
pub fn segments(first: &Path) -> Vec<std::path::PathBuf> {
    let mut files = vec![first.to_path_buf()];
    for i in 1.. {
        let p = segment_path(first, i);
        // An empty file is the next segment's, created ahead by a recorder that was stopped
        // before it began.
        if std::fs::metadata(&p).map_or(true, |m| m.len() == 0) {
            break;
        }
        files.push(p);
    }
    files
}

/// Gap detection of one topic: expects consecutive sequence numbers.
#[derive(Debug, Clone, Copy, Default)]
pub struct SeqCheck {
    next: Option<u64>,
}

impl SeqCheck {
    /// The newest sequence number seen.
    pub fn last(&self) -> Option<u64> {
        self.next.map(|n| n - 1)
    }

    /// Returns `Some(expected)` when `seq` skips samples (a gap `expected..seq`).
    pub fn check(&mut self, seq: u64) -> Option<u64> {
        let gap = match self.next {
            Some(e) if seq > e => Some(e),
            _ => None,
        };
        if self.next.is_none_or(|e| seq >= e) {
            self.next = Some(seq + 1);
        }
        gap
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_fleet_gets_shorter_segments() {
        assert_eq!(default_segment_seconds(1), 600.0);
        assert_eq!(default_segment_seconds(100), 600.0);
        assert_eq!(default_segment_seconds(200), 300.0);
        assert_eq!(default_segment_seconds(1000), 60.0);
        assert_eq!(default_segment_seconds(4096), 60.0);
    }

    #[test]
    fn quaternion_matches_the_rotation_matrix() {
        let e = [0.3, -0.5, 2.0];
        let [x, y, z, w] = quaternion(&e);
        let r = plant::dynamics::rotation(&e);
        // R(0,0) = 1 - 2(y^2 + z^2), R(1,0) = 2(xy + wz), R(2,1) = 2(yz + wx).
        assert!((r[(0, 0)] - (1.0 - 2.0 * (y * y + z * z))).abs() < 1e-12);
        assert!((r[(1, 0)] - 2.0 * (x * y + w * z)).abs() < 1e-12);
        assert!((r[(2, 1)] - 2.0 * (y * z + w * x)).abs() < 1e-12);
    }

    #[test]
    fn a_long_path_is_split_and_reads_back_whole() {
        let scenario = shared_types::config::Scenario::paper();
        let planner = Planner::from_scenario(&scenario).unwrap();
        // 150 s: 3000 intervals in segments of 1200, 1200 and 600.
        let duration = 150.0;
        let file = std::env::temp_dir().join(format!("quadsim-path-{}.mcap", std::process::id()));
        let mut log = FlightLog::create(&file, &json!({})).unwrap();
        log.write_scene(&planner, duration).unwrap();
        log.finish().unwrap();
        let flight = read::read_flight(&file).unwrap();
        let _ = std::fs::remove_file(&file);
        assert_eq!(flight.counts[topics::PATH], 3);
        let n = (duration * PATH_POINTS_PER_S) as usize;
        assert_eq!(flight.path.len(), n + 1);
        for (i, p) in flight.path.iter().enumerate() {
            let r = planner.at_time(duration * i as f64 / n as f64).position;
            assert_eq!(*p, [r[0], r[1]], "point {i}");
        }
    }

    /// What a tap saw: the channels of each file, and every message.
    #[derive(Default)]
    struct Seen {
        channels: Vec<Vec<ChannelInfo>>,
        messages: Vec<(u16, u64, u64, Vec<u8>)>,
    }

    struct Recording(std::sync::Arc<std::sync::Mutex<Seen>>);

    impl Tap for Recording {
        fn channels(&mut self, channels: &[ChannelInfo]) {
            self.0.lock().unwrap().channels.push(channels.to_vec());
        }
        fn message(&mut self, channel: u16, sequence: u64, log_time: u64, data: &[u8]) {
            let m = (channel, sequence, log_time, data.to_vec());
            self.0.lock().unwrap().messages.push(m);
        }
    }

    /// A short flight into `log`: the scene, states, commands, cycles, references, a gap; for
    /// a fleet, the fleet topics of three vehicles.
    fn fly<W: Write + Seek>(log: &mut FlightLog<W>, planner: &Planner, fleet: bool) {
        log.write_scene(planner, 2.0).unwrap();
        for k in 0..30u64 {
            let t = k * 1_000_000;
            let states: Vec<VehicleState> = (0..3)
                .map(|v| {
                    let mut s = VehicleState {
                        header: shared_types::Header::new(k, t),
                        position: [k as f64 * 0.01, 0.5, 1.0],
                        euler: [0.01, -0.02, 0.03],
                        ..Default::default()
                    };
                    s.header.vehicle = v;
                    s
                })
                .collect();
            let commands: Vec<ActuatorCommand> = states
                .iter()
                .map(|s| ActuatorCommand {
                    header: s.header,
                    state_seq: k,
                    u: [10.8, 0.0, 0.0, 0.0],
                    ..Default::default()
                })
                .collect();
            let cycles: Vec<CycleReport> = states
                .iter()
                .map(|s| CycleReport {
                    header: s.header,
                    ..Default::default()
                })
                .collect();
            let reference = ReferenceSample {
                header: shared_types::Header::new(k, t),
                ..Default::default()
            };
            if fleet {
                log.write_fleet_states(&states).unwrap();
                log.write_fleet_commands(&commands, Some(true)).unwrap();
                log.write_fleet_cycles(&cycles).unwrap();
                log.write_fleet_scene(&states).unwrap();
            } else {
                log.write_state(&states[0]).unwrap();
                log.write_command(&commands[0], Some(true)).unwrap();
                log.write_cycle(&cycles[0]).unwrap();
            }
            log.write_reference(&reference).unwrap();
        }
        log.write_gap(topics::STATE, 29_000_000, 30, 32).unwrap();
    }

    #[test]
    fn a_tap_sees_every_message_as_written_and_leaves_the_file_byte_identical() {
        let scenario = shared_types::config::Scenario::paper();
        let planner = Planner::from_scenario(&scenario).unwrap();
        let run = json!({"mode": "test"});
        for fleet in [None, Some(3)] {
            let mut plain =
                FlightLog::start(std::io::Cursor::new(Vec::new()), &run, fleet).unwrap();
            fly(&mut plain, &planner, fleet.is_some());
            let plain = plain.finish_into_inner().into_inner();

            let seen = std::sync::Arc::new(std::sync::Mutex::new(Seen::default()));
            let tap = Box::new(Recording(seen.clone()));
            let w = std::io::Cursor::new(Vec::new());
            let mut tapped = FlightLog::new_tapped(w, &run, fleet, tap).unwrap();
            let infos = tapped.channels().to_vec();
            fly(&mut tapped, &planner, fleet.is_some());
            let tapped = tapped.finish_into_inner().into_inner();
            assert!(plain == tapped, "the tap changed the file ({fleet:?})");

            let seen = seen.lock().unwrap();
            assert_eq!(seen.channels, vec![infos.clone()]);
            assert_eq!(infos.len(), if fleet.is_some() { 16 } else { 12 });
            let file: Vec<_> = mcap::MessageStream::new(&tapped)
                .unwrap()
                .map(|m| {
                    let m = m.unwrap();
                    let data = m.data.to_vec();
                    (m.channel.id, u64::from(m.sequence), m.log_time, data)
                })
                .collect();
            assert_eq!(seen.messages, file, "the tap saw every message as written");
            // Every channel carried something (a fleet's per-vehicle topics are its fleet topics).
            let single = [
                topics::STATE,
                topics::TF,
                topics::COMMAND,
                topics::TRACKING_ERROR,
                topics::CYCLE,
            ];
            for info in &infos {
                // Health messages are written for flagged commands only: none in this flight.
                if info.topic == topics::HEALTH || (fleet.is_some() && single.contains(&info.topic))
                {
                    continue;
                }
                assert!(file.iter().any(|m| m.0 == info.id), "{}", info.topic);
            }
        }
    }

    #[test]
    fn the_tap_follows_the_log_into_its_next_segment() {
        let run = json!({"mode": "test"});
        let seen = std::sync::Arc::new(std::sync::Mutex::new(Seen::default()));
        let tap = Box::new(Recording(seen.clone()));
        let w = std::io::Cursor::new(Vec::new());
        let log = FlightLog::new_tapped(w, &run, None, tap).unwrap();
        let mut next = log
            .next_segment(std::io::Cursor::new(Vec::new()), &run)
            .unwrap();
        next.write_state(&VehicleState::default()).unwrap();
        let seen = seen.lock().unwrap();
        assert_eq!(seen.channels.len(), 2, "one channel list per file");
        assert_eq!(
            seen.channels[0], seen.channels[1],
            "the same ids in every file"
        );
        let topics_seen: Vec<_> = seen
            .messages
            .iter()
            .map(|m| seen.channels[0].iter().find(|c| c.id == m.0).unwrap().topic)
            .collect();
        assert_eq!(
            topics_seen,
            [topics::RUN, topics::RUN, topics::STATE, topics::TF],
            "each file's run description, then the state and its transform"
        );
    }

    /// The JSON schema of the JSON form of a protobuf one-vehicle topic (not `/tf`).
    fn json_schema_of(topic: &str) -> Option<&'static str> {
        Some(match topic {
            topics::STATE | topics::ESTIMATE => schemas::VEHICLE_STATE,
            topics::REFERENCE => schemas::REFERENCE,
            topics::COMMAND => schemas::COMMAND,
            topics::TRACKING_ERROR => schemas::TRACKING_ERROR,
            topics::CYCLE => schemas::CYCLE,
            topics::SENSORS => schemas::SENSORS,
            topics::ESTIMATE_STATUS => schemas::ESTIMATE_STATUS,
            _ => return None,
        })
    }

    /// Checks `v` against the subset of JSON Schema the quadsim schemas use (types,
    /// properties, required, additionalProperties, items and their counts, enums, minimum).
    fn conforms(schema: &serde_json::Value, v: &serde_json::Value, at: &str) -> Result<(), String> {
        use serde_json::Value;
        let fail = |what: &str| Err(format!("{at}: {what} ({v})"));
        match schema["type"].as_str() {
            Some("object") => {
                let Some(o) = v.as_object() else {
                    return fail("not an object");
                };
                let props = schema["properties"]
                    .as_object()
                    .cloned()
                    .unwrap_or_default();
                for key in schema["required"].as_array().into_iter().flatten() {
                    if !o.contains_key(key.as_str().unwrap()) {
                        return fail(&format!("{key} missing"));
                    }
                }
                for (key, value) in o {
                    match props.get(key) {
                        Some(p) => conforms(p, value, &format!("{at}.{key}"))?,
                        None if schema["additionalProperties"] == Value::Bool(false) => {
                            return fail(&format!("{key} not allowed"));
                        }
                        None => {}
                    }
                }
            }
            Some("array") => {
                let Some(a) = v.as_array() else {
                    return fail("not an array");
                };
                let n = a.len() as u64;
                if schema["minItems"].as_u64().is_some_and(|m| n < m)
                    || schema["maxItems"].as_u64().is_some_and(|m| n > m)
                {
                    return fail("item count");
                }
                if schema["uniqueItems"] == Value::Bool(true) {
                    for (i, x) in a.iter().enumerate() {
                        if a[..i].contains(x) {
                            return fail("repeated item");
                        }
                    }
                }
                for (i, x) in a.iter().enumerate() {
                    conforms(&schema["items"], x, &format!("{at}[{i}]"))?;
                }
            }
            Some("number") if !v.is_number() => return fail("not a number"),
            Some("integer") if !(v.is_u64() || v.is_i64()) => return fail("not an integer"),
            Some("string") if !v.is_string() => return fail("not a string"),
            Some("boolean") if !v.is_boolean() => return fail("not a boolean"),
            _ => {}
        }
        if let Some(values) = schema["enum"].as_array() {
            if !values.contains(v) {
                return fail("not in the enum");
            }
        }
        if let (Some(min), Some(x)) = (schema["minimum"].as_f64(), v.as_f64()) {
            if x < min {
                return fail("under the minimum");
            }
        }
        Ok(())
    }

    /// Tick k's true state, sensor sample (IMU every tick, the barometer every 20, the
    /// magnetometer every 10, a fix every 5, the IMU saturated at tick 7), estimate (the truth
    /// moved by known errors) and status (one fix rejected at tick 10) of vehicle `v`.
    fn estimation_tick(
        k: u64,
        v: u32,
    ) -> (VehicleState, SensorSample, VehicleState, EstimateStatus) {
        let mut header = shared_types::Header::new(k, k * 1_000_000);
        header.vehicle = v;
        let truth = VehicleState {
            header,
            position: [k as f64 * 0.01, 0.5, 1.0],
            velocity: [0.5, 0.0, 0.1],
            euler: [0.01, -0.02, 0.03],
            rotor_speeds: [520.0; 4],
            ..Default::default()
        };
        let mut present = sensor::IMU;
        for (every, bit) in [
            (20, sensor::BAROMETER),
            (10, sensor::MAGNETOMETER),
            (5, sensor::FIX),
        ] {
            if k.is_multiple_of(every) {
                present |= bit;
            }
        }
        if k == 7 {
            present |= sensor::IMU_SATURATED;
        }
        let sample = SensorSample {
            header,
            present,
            imu_time_ns: header.sim_time_ns,
            gyro: [0.01, 0.02, 0.03],
            accel: [0.0, 0.0, 9.81],
            barometer_time_ns: header.sim_time_ns,
            altitude: 1.0,
            magnetometer_time_ns: header.sim_time_ns,
            field: [21.0, 0.0, -43.0],
            fix_measured_ns: header.sim_time_ns.saturating_sub(5_000_000),
            fix_available_ns: header.sim_time_ns,
            fix_position: truth.position,
            rotor_speeds: truth.rotor_speeds,
            ..Default::default()
        };
        let estimate = VehicleState {
            position: [
                truth.position[0] + 0.001,
                truth.position[1] - 0.002,
                truth.position[2],
            ],
            velocity: [
                truth.velocity[0],
                truth.velocity[1] + 0.01,
                truth.velocity[2],
            ],
            euler: [truth.euler[0], truth.euler[1], truth.euler[2] + 0.004],
            ..truth
        };
        let status = EstimateStatus {
            header,
            position_sigma: [0.001, 0.002, 0.003],
            velocity_sigma: [0.01, 0.01, 0.02],
            attitude_sigma: [0.005, 0.005, 0.01],
            accel_bias: [0.1, 0.0, 0.0],
            gyro_bias: [0.0, 0.001, 0.0],
            rejected: if k == 10 { sensor::FIX } else { 0 },
            sensors_received_ns: 1_000,
            ..Default::default()
        };
        (truth, sample, estimate, status)
    }

    /// A log with every topic of `contents`, every message checked against its channel's
    /// schema; returns the messages by topic.
    fn fly_estimation(contents: Contents) -> BTreeMap<&'static str, Vec<serde_json::Value>> {
        let scenario = shared_types::config::Scenario::paper();
        let planner = Planner::from_scenario(&scenario).unwrap();
        let run = json!({"mode": "test", "prefix": "t_", "scenario": {}, "contract_version": 5,
                         "segment": 0, "segment_seconds": 0.0, "fleet_log_every": 1});
        let mut log =
            FlightLog::with_contents(std::io::Cursor::new(Vec::new()), &run, contents, None)
                .unwrap();
        let infos = log.channels().to_vec();
        let vehicles = contents.fleet.unwrap_or(1);
        fly(&mut log, &planner, contents.fleet.is_some());
        for k in 0..30u64 {
            let ticks: Vec<_> = (0..vehicles).map(|v| estimation_tick(k, v)).collect();
            let (truth, sample, estimate, mut status) = ticks[0];
            // The estimator's timing, as a process measures it, at tick 3.
            if k == 3 {
                status.header.publish_time_ns = 26_000;
                status.compute_cpu_ns = 12_500;
            }
            log.keep_truth(&truth);
            log.write_sensors(&sample).unwrap();
            // Tick 20's estimate is lost: its status has no error.
            if k != 20 {
                log.write_estimate(&estimate).unwrap();
            }
            log.write_estimate_status(&status).unwrap();
        }
        let bytes = log.finish_into_inner().into_inner();
        let mut by_topic: BTreeMap<&'static str, Vec<serde_json::Value>> = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let info = infos.iter().find(|c| c.id == m.channel.id).unwrap();
            // A protobuf one-vehicle message decodes to a JSON form that matches the JSON
            // schema of the topic's JSON form (`/tf`'s is Foxglove's protobuf form, with
            // `seconds` and `nanos`, not checked here; the fleet topics have their own tests).
            let (schema, v) = match info.message_encoding {
                "json" => (
                    serde_json::from_slice(info.schema).unwrap(),
                    serde_json::from_slice(&m.data).unwrap(),
                ),
                _ => match json_schema_of(info.topic) {
                    Some(schema) => (
                        serde_json::from_str(schema).unwrap(),
                        proto::decode_topic(info.topic, &m.data).unwrap().unwrap(),
                    ),
                    None => continue,
                },
            };
            conforms(&schema, &v, info.topic).unwrap();
            by_topic.entry(info.topic).or_default().push(v);
        }
        by_topic
    }

    #[test]
    fn the_estimation_topics_hold_each_reading_its_bounds_and_its_error_and_match_their_schemas() {
        for fleet in [None, Some(3)] {
            let contents = Contents {
                fleet,
                sensors: true,
                estimator: true,
            };
            let m = fly_estimation(contents);
            let sensors = &m[topics::SENSORS];
            assert_eq!(sensors.len(), 30);
            let n = |key: &str| sensors.iter().filter(|s| s.get(key).is_some()).count();
            assert_eq!(
                (n("imu"), n("barometer"), n("magnetometer"), n("fix")),
                (30, 2, 3, 6)
            );
            assert_eq!(
                sensors[0]["present"],
                json!(["imu", "barometer", "magnetometer", "fix"])
            );
            assert_eq!(sensors[1]["present"], json!(["imu"]));
            assert_eq!(sensors[7]["imu"]["saturated"], true);
            assert_eq!(sensors[5]["fix"]["measured_t"], 0.0);
            assert_eq!(sensors[5]["fix"]["available_t"], 0.005);
            assert_eq!(m[topics::ESTIMATE].len(), 29);
            let status = &m[topics::ESTIMATE_STATUS];
            assert_eq!(status.len(), 30);
            let s = &status[12];
            let three = 3.0 * 0.003;
            assert_eq!(
                s["position_3sigma"],
                json!({"x": 0.003, "y": 0.006, "z": three})
            );
            assert_eq!(
                s["position_minus_3sigma"],
                json!({"x": -0.003, "y": -0.006, "z": -three})
            );
            // Estimate minus truth.
            let e = &s["position_error"];
            assert!((e["x"].as_f64().unwrap() - 0.001).abs() < 1e-12, "{e}");
            assert!((e["y"].as_f64().unwrap() + 0.002).abs() < 1e-12, "{e}");
            assert!((s["velocity_error"]["y"].as_f64().unwrap() - 0.01).abs() < 1e-12);
            // A yaw error of 4 mrad, nearly level: about 4 mrad about the body z axis.
            let a = &s["attitude_error"];
            assert!((a["z"].as_f64().unwrap() - 0.004).abs() < 1e-4, "{a}");
            assert!(a["x"].as_f64().unwrap().abs() < 1e-4, "{a}");
            assert_eq!(status[10]["rejected_readings"], json!(["fix"]));
            assert_eq!(status[10]["rejected"], 8);
            // The lost estimate's status has no error; timing only when measured.
            assert!(status[20].get("position_error").is_none());
            assert!(status[21].get("position_error").is_some());
            assert_eq!(status[3]["compute_cpu_us"], 12.5);
            assert_eq!(status[3]["sensors_to_publish_us"], 25.0);
            assert!(status[4].get("compute_cpu_us").is_none());
            assert!(status[4].get("sensors_to_publish_us").is_none());
        }
    }

    #[test]
    fn a_log_has_the_estimation_topics_it_was_made_with_and_no_others() {
        let run = json!({"mode": "test"});
        let (_, sample, estimate, status) = estimation_tick(0, 0);
        let sensors_only = Contents {
            sensors: true,
            ..Contents::default()
        };
        let mut log =
            FlightLog::with_contents(std::io::Cursor::new(Vec::new()), &run, sensors_only, None)
                .unwrap();
        let topics_of = |log: &FlightLog<_>| -> Vec<&str> {
            log.channels().iter().map(|c| c.topic).collect::<Vec<_>>()
        };
        assert_eq!(topics_of(&log).len(), 13);
        assert_eq!(topics_of(&log)[12], topics::SENSORS);
        log.write_sensors(&sample).unwrap();
        assert!(matches!(
            log.write_estimate(&estimate),
            Err(LogError::NotInThisLog(topics::ESTIMATE))
        ));
        assert!(log.write_estimate_status(&status).is_err());
        // The channels of a log without them are those it had before they existed.
        let plain = FlightLog::new(std::io::Cursor::new(Vec::new()), &run).unwrap();
        assert_eq!(topics_of(&plain).len(), 12);
        assert!(plain
            .channels()
            .iter()
            .all(|c| !c.topic.contains("estimate")));
        let mut plain = plain;
        assert!(plain.write_sensors(&sample).is_err());
        // A non-finite reading is not written, and counted.
        let mut bad = sample;
        bad.gyro[1] = f64::NAN;
        log.write_sensors(&bad).unwrap();
        assert_eq!((log.counts().sensors, log.counts().rejected), (1, 1));
        assert_eq!(log.counts().imu_readings, 1);
        assert_eq!(log.counts().fix_readings, 1);
    }

    #[test]
    fn the_attitude_difference_is_the_body_frame_rotation_vector() {
        let e = [0.3, -0.5, 2.0];
        assert_eq!(attitude_difference(&e, &e), [0.0; 3]);
        // Level: a yaw difference is a rotation about body z.
        let d = attitude_difference(&[0.0, 0.0, 0.1], &[0.0, 0.0, 0.35]);
        assert!((d[2] - 0.25).abs() < 1e-12 && d[0].abs() < 1e-12 && d[1].abs() < 1e-12);
        // Across +-pi: the short way round.
        let d = attitude_difference(&[0.0, 0.0, 3.1], &[0.0, 0.0, -3.1]);
        assert!(
            (d[2] - (2.0 * std::f64::consts::PI - 6.2)).abs() < 1e-9,
            "{d:?}"
        );
        // From attitude a, rolling by 0.2 about the body x axis gives b: R_b = R_a R_x(0.2).
        let a = [0.0, 0.3, 0.7];
        let ra = plant::dynamics::rotation(&a);
        let rx = plant::dynamics::rotation(&[0.2, 0.0, 0.0]);
        let rb = ra * rx;
        // ZYX angles of R_b.
        let b = [
            rb[(2, 1)].atan2(rb[(2, 2)]),
            (-rb[(2, 0)]).asin(),
            rb[(1, 0)].atan2(rb[(0, 0)]),
        ];
        let d = attitude_difference(&a, &b);
        assert!(
            (d[0] - 0.2).abs() < 1e-12 && d[1].abs() < 1e-12 && d[2].abs() < 1e-12,
            "{d:?}"
        );
    }

    // -----------------------------------------------------------------------------------------
    // The protobuf one-vehicle messages against their JSON forms

    fn xyz(v: &[f64; 3]) -> msg::Xyz {
        v.into()
    }

    fn json_state(s: &VehicleState) -> serde_json::Value {
        serde_json::to_value(msg::State {
            seq: s.header.seq,
            t: secs(s.header.sim_time_ns),
            position: xyz(&s.position),
            velocity: xyz(&s.velocity),
            euler: msg::Euler {
                phi: s.euler[0],
                theta: s.euler[1],
                psi: s.euler[2],
            },
            body_rates: msg::Rates {
                p: s.body_rates[0],
                q: s.body_rates[1],
                r: s.body_rates[2],
            },
            rotor_speeds: &s.rotor_speeds,
        })
        .unwrap()
    }

    fn json_reference(r: &ReferenceSample) -> serde_json::Value {
        serde_json::to_value(msg::Reference {
            seq: r.header.seq,
            t: secs(r.header.sim_time_ns),
            position: xyz(&r.position),
            velocity: xyz(&r.velocity),
            acceleration: xyz(&r.acceleration),
            jerk: xyz(&r.jerk),
            snap: xyz(&r.snap),
            psi: r.psi[0],
            psi_dot: r.psi[1],
            psi_ddot: r.psi[2],
        })
        .unwrap()
    }

    fn json_command(c: &ActuatorCommand, applied: Option<bool>) -> serde_json::Value {
        serde_json::to_value(msg::Command {
            seq: c.state_seq,
            t: secs(c.header.sim_time_ns),
            u1: c.u[0],
            u2: c.u[1],
            u3: c.u[2],
            u4: c.u[3],
            saturation: c.saturation,
            saturation_flags: saturation_names(c.saturation),
            lyapunov: msg::XyzPsi {
                z: c.lyapunov[0],
                x: c.lyapunov[1],
                y: c.lyapunov[2],
                psi: c.lyapunov[3],
            },
            reference: msg::XyzPsi {
                x: c.reference[0],
                y: c.reference[1],
                z: c.reference[2],
                psi: c.reference[3],
            },
            applied,
        })
        .unwrap()
    }

    fn json_cycle(c: &CycleReport) -> serde_json::Value {
        serde_json::to_value(msg::Cycle {
            seq: c.header.seq,
            t: secs(c.header.sim_time_ns),
            outcome: if c.outcome == OUTCOME_ON_TIME {
                "on_time"
            } else {
                "held"
            },
            host_stalls: c.host_stalls,
            loop_misses: c.loop_misses,
            slips: c.slips,
            round_trip_us: opt_us(c.round_trip_ns),
            wake_jitter_us: opt_us(c.wake_jitter_ns),
            deadline_slack_us: opt_us(c.deadline_slack_ns),
        })
        .unwrap()
    }

    fn json_sensors(s: &SensorSample) -> serde_json::Value {
        let has = |bit: u32| s.present & bit != 0;
        serde_json::to_value(msg::Sensors {
            seq: s.header.seq,
            t: secs(s.header.sim_time_ns),
            present: msg::Readings(s.present),
            imu: has(sensor::IMU).then(|| msg::Imu {
                t: secs(s.imu_time_ns),
                gyro: xyz(&s.gyro),
                accel: xyz(&s.accel),
                saturated: has(sensor::IMU_SATURATED),
            }),
            barometer: has(sensor::BAROMETER).then_some(msg::Barometer {
                t: secs(s.barometer_time_ns),
                altitude: s.altitude,
            }),
            magnetometer: has(sensor::MAGNETOMETER).then(|| msg::Magnetometer {
                t: secs(s.magnetometer_time_ns),
                field: xyz(&s.field),
            }),
            fix: has(sensor::FIX).then(|| msg::Fix {
                measured_t: secs(s.fix_measured_ns),
                available_t: secs(s.fix_available_ns),
                position: xyz(&s.fix_position),
            }),
            rotor_speeds: &s.rotor_speeds,
        })
        .unwrap()
    }

    fn json_status(s: &proto::Status) -> serde_json::Value {
        let scaled = |v: &[f64; 3], k: f64| xyz(&[k * v[0], k * v[1], k * v[2]]);
        serde_json::to_value(msg::Status {
            seq: s.seq,
            t: secs(s.t_ns),
            position_sigma: xyz(&s.position_sigma),
            position_3sigma: scaled(&s.position_sigma, 3.0),
            position_minus_3sigma: scaled(&s.position_sigma, -3.0),
            velocity_sigma: xyz(&s.velocity_sigma),
            velocity_3sigma: scaled(&s.velocity_sigma, 3.0),
            velocity_minus_3sigma: scaled(&s.velocity_sigma, -3.0),
            attitude_sigma: xyz(&s.attitude_sigma),
            attitude_3sigma: scaled(&s.attitude_sigma, 3.0),
            attitude_minus_3sigma: scaled(&s.attitude_sigma, -3.0),
            position_error: s.position_error.as_ref().map(xyz),
            velocity_error: s.velocity_error.as_ref().map(xyz),
            attitude_error: s.attitude_error.as_ref().map(xyz),
            accel_bias: xyz(&s.accel_bias),
            gyro_bias: xyz(&s.gyro_bias),
            rejected: s.rejected,
            rejected_readings: msg::Readings(s.rejected),
            compute_cpu_us: s.compute_cpu_us,
            sensors_to_publish_us: s.sensors_to_publish_us,
        })
        .unwrap()
    }

    /// Numbers of every kind a message may hold: zeros of both signs, integers, fractions,
    /// tiny and huge magnitudes.
    /// `z` is the second zero: -0.0, or 0.0 for the canonical check (prost-reflect's encoder
    /// leaves -0.0 out, comparing with 0.0, where protobuf's own runtimes and this encoder write
    /// it: the fleet's tests say the same).
    fn value(z: f64, k: u64, slot: usize) -> f64 {
        let special: [f64; 8] = [0.0, z, 1.0, -2.5, 1e-300, -1.7e308, 0.1, 3.0e-5];
        let i = (k as usize * 7 + slot * 3) % 11;
        special
            .get(i)
            .copied()
            .unwrap_or(k as f64 * 0.37 - slot as f64 * 1.1)
    }

    fn values<const N: usize>(z: f64, k: u64, first: usize) -> [f64; N] {
        std::array::from_fn(|i| value(z, k, first + i))
    }

    /// Checks that `bytes` decodes (prost-reflect, from the descriptor written in the file) and
    /// re-encodes to the same bytes: the canonical form, every field declared.
    fn canonical(pool: &prost_reflect::DescriptorPool, name: &str, bytes: &[u8], z: f64) {
        // A -0.0 anywhere (also 3 sigma of a zero sigma): prost-reflect's re-encoding is no
        // reference for it.
        if z.is_sign_negative() || bytes.windows(8).any(|w| w == (-0.0f64).to_le_bytes()) {
            return;
        }
        let d = pool.get_message_by_name(name).unwrap();
        let m = prost_reflect::DynamicMessage::decode(d, bytes).unwrap();
        assert_eq!(
            prost::Message::encode_to_vec(&m),
            bytes,
            "{name}: not canonical"
        );
    }

    #[test]
    fn the_protobuf_messages_decode_to_their_json_form_exactly_and_are_canonical() {
        let pool = prost_reflect::DescriptorPool::decode(proto::descriptor_bytes()).unwrap();
        let tf_pool =
            prost_reflect::DescriptorPool::decode(proto::FRAME_TRANSFORM_DESCRIPTOR).unwrap();
        let mut buf = Vec::new();
        let decode = |m: &'static proto::Msg, b: &[u8]| proto::decode(m, b).unwrap();
        for (z, k) in [-0.0, 0.0]
            .into_iter()
            .flat_map(|z| (0..40u64).map(move |k| (z, k)))
        {
            let header = shared_types::Header::new(k * k * 1_000_003, k * 999_999_937);
            let s = VehicleState {
                header,
                position: values(z, k, 0),
                velocity: values(z, k, 3),
                euler: values(z, k, 6),
                body_rates: values(z, k, 9),
                rotor_speeds: values(z, k, 12),
            };
            proto::encode_state(&mut buf, &s);
            assert_eq!(decode(&proto::VEHICLE_STATE, &buf), json_state(&s), "{k}");
            canonical(&pool, "quadsim.VehicleState", &buf, z);

            proto::encode_frame_transform(&mut buf, &s);
            canonical(&tf_pool, "foxglove.FrameTransform", &buf, z);
            let tf = decode(&proto::FRAME_TRANSFORM, &buf);
            let q = quaternion(&s.euler);
            let t = header.sim_time_ns;
            assert_eq!(
                tf,
                json!({
                    "timestamp": {"seconds": t / 1_000_000_000, "nanos": t % 1_000_000_000},
                    "parent_frame_id": "world", "child_frame_id": "body",
                    "translation": {"x": s.position[0], "y": s.position[1], "z": s.position[2]},
                    "rotation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]},
                })
            );

            let r = ReferenceSample {
                header,
                position: values(z, k, 1),
                velocity: values(z, k, 2),
                acceleration: values(z, k, 4),
                jerk: values(z, k, 5),
                snap: values(z, k, 7),
                psi: values(z, k, 8),
            };
            proto::encode_reference(&mut buf, &r);
            assert_eq!(decode(&proto::REFERENCE_SAMPLE, &buf), json_reference(&r));
            canonical(&pool, "quadsim.ReferenceSample", &buf, z);

            let c = ActuatorCommand {
                header,
                state_seq: k * 3,
                u: values(z, k, 2),
                saturation: (k as u32 * 5) % 64,
                lyapunov: values(z, k, 6),
                reference: values(z, k, 10),
                ..Default::default()
            };
            for applied in [None, Some(false), Some(true)] {
                proto::encode_command(&mut buf, &c, applied);
                assert_eq!(
                    decode(&proto::ACTUATOR_COMMAND, &buf),
                    json_command(&c, applied)
                );
                canonical(&pool, "quadsim.ActuatorCommand", &buf, z);
            }

            let e = values(z, k, 3);
            proto::encode_tracking_error(&mut buf, k, header.sim_time_ns, e);
            let json_e = serde_json::to_value(msg::TrackingError {
                seq: k,
                t: secs(header.sim_time_ns),
                x: e[0],
                y: e[1],
                z: e[2],
                psi: e[3],
            })
            .unwrap();
            assert_eq!(decode(&proto::TRACKING_ERROR, &buf), json_e);
            canonical(&pool, "quadsim.TrackingError", &buf, z);

            let duration = |slot: u64| match (k + slot) % 3 {
                0 => NO_DURATION,
                1 => 0,
                _ => k * 1_234 + slot,
            };
            let cycle = CycleReport {
                header,
                outcome: if k % 4 == 1 {
                    shared_types::OUTCOME_HELD
                } else {
                    OUTCOME_ON_TIME
                },
                host_stalls: k / 3,
                loop_misses: k / 5,
                slips: k / 7,
                round_trip_ns: duration(0),
                wake_jitter_ns: duration(1),
                deadline_slack_ns: duration(2),
                ..Default::default()
            };
            proto::encode_cycle(&mut buf, &cycle);
            assert_eq!(decode(&proto::CYCLE, &buf), json_cycle(&cycle));
            canonical(&pool, "quadsim.Cycle", &buf, z);

            let (_, mut sample, _, _) = estimation_tick(k, 0);
            sample.gyro = values(z, k, 0);
            sample.present |= if k % 9 == 4 { 0 } else { sensor::IMU };
            if k % 9 == 4 {
                sample.present &= !sensor::IMU;
            }
            proto::encode_sensors(&mut buf, &sample);
            assert_eq!(decode(&proto::SENSOR_SAMPLE, &buf), json_sensors(&sample));
            canonical(&pool, "quadsim.SensorSample", &buf, z);

            let some = |slot: usize| {
                (k as usize + slot)
                    .is_multiple_of(2)
                    .then(|| values(z, k, slot))
            };
            let status = proto::Status {
                seq: k,
                t_ns: header.sim_time_ns,
                position_sigma: values(z, k, 0),
                velocity_sigma: values(z, k, 1),
                attitude_sigma: values(z, k, 2),
                position_error: some(3),
                velocity_error: some(4),
                attitude_error: some(4),
                accel_bias: values(z, k, 5),
                gyro_bias: values(z, k, 6),
                rejected: (k as u32) % 16,
                compute_cpu_us: k.is_multiple_of(3).then_some(value(z, k, 1)),
                sensors_to_publish_us: k.is_multiple_of(5).then_some(value(z, k, 2)),
            };
            proto::encode_estimate_status(&mut buf, &status);
            assert_eq!(decode(&proto::ESTIMATE_STATUS, &buf), json_status(&status));
            canonical(&pool, "quadsim.EstimateStatus", &buf, z);
        }
    }

    #[test]
    fn the_one_vehicle_descriptor_matches_the_messages_and_tf_is_foxgloves() {
        use prost_reflect::{DescriptorPool, Kind};
        let check = |pool: &DescriptorPool, m: &proto::Msg| {
            let d = pool
                .get_message_by_name(m.full_name)
                .unwrap_or_else(|| panic!("{}", m.full_name));
            assert_eq!(d.fields().count(), m.fields.len(), "{}", m.full_name);
            for f in m.fields {
                let pf = d.get_field(f.number).unwrap();
                assert_eq!(pf.name(), f.name, "{}", m.full_name);
                assert_eq!(pf.is_list(), f.label == proto::Label::Repeated);
                let kind = match f.ty {
                    proto::Ty::Double => matches!(pf.kind(), Kind::Double),
                    proto::Ty::Uint64 => matches!(pf.kind(), Kind::Uint64),
                    proto::Ty::Uint32 => matches!(pf.kind(), Kind::Uint32),
                    proto::Ty::Int64 => matches!(pf.kind(), Kind::Int64),
                    proto::Ty::Int32 => matches!(pf.kind(), Kind::Int32),
                    proto::Ty::Bool => matches!(pf.kind(), Kind::Bool),
                    proto::Ty::String => matches!(pf.kind(), Kind::String),
                    proto::Ty::Message(sub) => {
                        matches!(pf.kind(), Kind::Message(ref s) if s.full_name() == sub.full_name)
                    }
                };
                assert!(kind, "{}.{}", m.full_name, f.name);
                let scalar = !matches!(f.ty, proto::Ty::Message(_));
                if scalar && f.label != proto::Label::Repeated {
                    assert_eq!(
                        pf.supports_presence(),
                        f.label == proto::Label::Optional,
                        "{}.{}",
                        m.full_name,
                        f.name
                    );
                }
            }
        };
        let pool = DescriptorPool::decode(proto::descriptor_bytes()).unwrap();
        for m in proto::FILE_MESSAGES {
            check(&pool, m);
        }
        // `/tf`: the decoder's description is Foxglove's published descriptor.
        let foxglove = DescriptorPool::decode(proto::FRAME_TRANSFORM_DESCRIPTOR).unwrap();
        for m in [
            &proto::FRAME_TRANSFORM,
            &proto::TIMESTAMP,
            &proto::FOXGLOVE_VECTOR3,
            &proto::QUATERNION,
        ] {
            check(&foxglove, m);
        }
    }

    #[test]
    fn a_background_writer_writes_the_same_file() {
        let scenario = shared_types::config::Scenario::paper();
        let planner = Planner::from_scenario(&scenario).unwrap();
        let run = json!({"mode": "test"});
        for fleet in [None, Some(3)] {
            let mut here = FlightLog::start(std::io::Cursor::new(Vec::new()), &run, fleet).unwrap();
            let mut there = FlightLog::start(std::io::Cursor::new(Vec::new()), &run, fleet)
                .unwrap()
                .in_background(|| {})
                .unwrap();
            for _ in 0..40 {
                fly(&mut here, &planner, fleet.is_some());
                fly(&mut there, &planner, fleet.is_some());
                here.flush().unwrap();
                there.flush().unwrap();
            }
            assert_eq!(here.counts(), there.counts());
            let here = here.finish_into_inner().into_inner();
            let there = there.finish_into_inner().into_inner();
            assert!(here.len() > CHUNK_BYTES / 10, "{} bytes", here.len());
            assert!(here == there, "{fleet:?}");
        }
        // The next segment is written in the background too.
        let log = FlightLog::new(std::io::Cursor::new(Vec::new()), &run)
            .unwrap()
            .in_background(|| {})
            .unwrap();
        let (mut next, first) = log
            .split_segment(std::io::Cursor::new(Vec::new()), &run)
            .unwrap();
        assert!(matches!(next.writer.to, To::Thread(_)));
        next.write_state(&VehicleState::default()).unwrap();
        first.finish().unwrap();
        assert_eq!(next.finish().unwrap().states, 1);
    }

    /// A file that takes `left` bytes, then fails every write.
    struct FullDisk {
        left: usize,
        inner: std::io::Cursor<Vec<u8>>,
    }

    impl Write for FullDisk {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            if b.len() > self.left {
                return Err(std::io::Error::other("disk full"));
            }
            self.left -= b.len();
            self.inner.write(b)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for FullDisk {
        fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
            self.inner.seek(pos)
        }
    }

    #[test]
    fn a_background_writers_error_comes_back_from_flush_and_finish() {
        let scenario = shared_types::config::Scenario::paper();
        let planner = Planner::from_scenario(&scenario).unwrap();
        let run = json!({"mode": "test"});
        let disk = FullDisk {
            left: 1 << 20,
            inner: std::io::Cursor::new(Vec::new()),
        };
        let mut log = FlightLog::new(disk, &run)
            .unwrap()
            .in_background(|| {})
            .unwrap();
        log.write_scene(&planner, 2.0).unwrap();
        // The error comes back from the call that hands the writer a chunk or a flush.
        let mut failed = None;
        for k in 0..100_000u64 {
            let s = VehicleState {
                header: shared_types::Header::new(k, k * 1_000_000),
                position: [k as f64 * 0.01, 0.5, 1.0],
                ..Default::default()
            };
            let done = log.write_state(&s).and_then(|()| {
                if k % 1000 == 0 {
                    std::thread::sleep(std::time::Duration::from_millis(1));
                    log.flush()
                } else {
                    Ok(())
                }
            });
            if let Err(e) = done {
                failed = Some(e);
                break;
            }
        }
        let e = failed.expect("the writer's error comes back");
        assert!(e.to_string().contains("disk full"), "{e}");
        assert!(log.finish().is_err(), "finish reports it too");
        // A log written here reports it at once, from the write that fills a chunk.
        let disk = FullDisk {
            left: 1 << 20,
            inner: std::io::Cursor::new(Vec::new()),
        };
        let mut log = FlightLog::new(disk, &run).unwrap();
        let failed = (0..100_000u64).find_map(|k| {
            let s = VehicleState {
                header: shared_types::Header::new(k, k * 1_000_000),
                ..Default::default()
            };
            log.write_state(&s).err()
        });
        assert!(failed.is_some());
        assert!(log.finish().is_err());
    }

    #[test]
    fn every_chunk_compression_reads_back_the_same_messages() {
        let scenario = shared_types::config::Scenario::paper();
        let planner = Planner::from_scenario(&scenario).unwrap();
        let run = json!({"mode": "test"});
        let mut seen = Vec::new();
        for c in ["none", "lz4", "zstd", "zstd:1", "zstd:-5"] {
            let c = ChunkCompression::parse(c).unwrap();
            let mut log =
                FlightLog::start(std::io::Cursor::new(Vec::new()), &run, Some(3)).unwrap();
            log.set_compression(c).unwrap();
            for _ in 0..40 {
                fly(&mut log, &planner, true);
                log.flush().unwrap();
            }
            let bytes = log.finish_into_inner().into_inner();
            let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
            let stats = summary.stats.as_ref().unwrap();
            assert!(summary.chunk_indexes.len() > 1);
            let messages: Vec<_> = mcap::MessageStream::new(&bytes)
                .unwrap()
                .map(|m| {
                    let m = m.unwrap();
                    (m.channel.id, m.sequence, m.log_time, m.data.into_owned())
                })
                .collect();
            assert_eq!(stats.message_count, messages.len() as u64);
            let per_channel: u64 = stats.channel_message_counts.values().sum();
            assert_eq!(per_channel, messages.len() as u64);
            // Through the chunk indexes, as Foxglove reads a finished file.
            let mut indexed = 0;
            for chunk in &summary.chunk_indexes {
                let index = summary.read_message_indexes(&bytes, chunk).unwrap();
                for entries in index.values() {
                    for e in entries {
                        summary.seek_message(&bytes, chunk, e).unwrap();
                        indexed += 1;
                    }
                }
            }
            assert_eq!(indexed, messages.len());
            seen.push(messages);
        }
        assert!(seen.windows(2).all(|w| w[0] == w[1]));
        assert!(ChunkCompression::parse("zstd:99").is_none());
        assert!(ChunkCompression::parse("gzip").is_none());
    }

    #[test]
    fn sequence_gaps_are_found() {
        let mut c = SeqCheck::default();
        assert_eq!(c.check(0), None);
        assert_eq!(c.check(1), None);
        assert_eq!(c.check(5), Some(2));
        assert_eq!(c.check(6), None);
        assert_eq!(c.check(6), None, "a repeat is not a gap");
    }
}

/// The tests count their allocations (the fleet encoder allocates nothing once warm).
#[cfg(test)]
#[global_allocator]
static ALLOC: runtime::alloc::CountingAlloc = runtime::alloc::CountingAlloc;
