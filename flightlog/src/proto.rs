//! The one-vehicle topics in protobuf: one message per sample, as the JSON messages were.
//!
//! The per-tick topics of a one-vehicle log ([`topics::STATE`], [`topics::REFERENCE`],
//! [`topics::COMMAND`], [`topics::TRACKING_ERROR`], [`topics::CYCLE`], [`topics::TF`] and the
//! estimation topics) are protobuf: MCAP message encoding `protobuf`, schema encoding
//! `protobuf`, the schema data a serialized `google.protobuf.FileDescriptorSet`, so Foxglove
//! decodes them with no `.proto` file at hand, as it does the fleet topics ([`super::fleet`]).
//! The low-rate topics a user reads as text (the run description, the scene, gaps, health
//! events, the 3D scene updates) stay JSON.
//!
//! The messages keep the field names, nesting and values of the JSON messages they replace
//! (the schemas in `flightlog/schemas/quadsim/`), so a Foxglove layout's message paths
//! (`/quadsim/state.position.x`) are unchanged: [`VEHICLE_STATE`], ... describe them, and the
//! descriptor ([`descriptor_bytes`]) and the decoder ([`decode`]) are both made from these
//! descriptions. `/tf` is Foxglove's well-known `foxglove.FrameTransform` with Foxglove's own
//! published descriptor (vendored: `flightlog/schemas/foxglove/FrameTransform.bin`), so its 3D
//! panel follows the vehicle.
//!
//! The encoder is written by hand, straight from the wire samples into a buffer the caller
//! reuses (nothing is allocated per message once warm), in the canonical proto3 form that
//! protoc's encoders write (as [`super::fleet`]'s): fields in field-number order, a scalar whose
//! value is zero (all bits zero: `-0.0` is written) left out, a message field always written,
//! an `optional` field written when present. [`decode`] gives back the JSON form: every field
//! of the message, a scalar left out as its zero, an absent optional field or optional message
//! left out (as the JSON writer left out its `null`s).

use super::{reading_names, saturation_names, secs, topics, LogError};
use prost_types::field_descriptor_proto::{Label as PbLabel, Type as PbType};
use prost_types::{
    DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet,
    OneofDescriptorProto,
};
use serde_json::{Map, Value};
use shared_types::{
    sensor, ActuatorCommand, CycleReport, ReferenceSample, SensorSample, VehicleState, NO_DURATION,
    OUTCOME_ON_TIME,
};
use std::sync::OnceLock;

/// The protobuf package of the one-vehicle messages (that of the fleet's).
pub const PACKAGE: &str = "quadsim";
/// Name of the file in the descriptor set.
pub const FILE_NAME: &str = "quadsim/vehicle.proto";

/// Foxglove's published descriptor set of `foxglove.FrameTransform` (with its dependencies
/// `foxglove.Vector3`, `foxglove.Quaternion` and `google.protobuf.Timestamp`), byte for byte
/// from the `foxglove` crate 0.30.3 (`src/messages/data/FrameTransform.bin`, MIT).
pub const FRAME_TRANSFORM_DESCRIPTOR: &[u8] =
    include_bytes!("../schemas/foxglove/FrameTransform.bin");

// ---------------------------------------------------------------------------------------------
// The messages

/// A field's type.
#[derive(Debug, Clone, Copy)]
pub enum Ty {
    Double,
    Uint64,
    Uint32,
    Int64,
    Int32,
    Bool,
    String,
    Message(&'static Msg),
}

/// A field's label.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Label {
    /// A proto3 scalar (left out when zero), or a message field always written.
    Plain,
    /// `optional` (proto3 explicit presence); for a message field: written only when present
    /// (in JSON, the key is absent otherwise).
    Optional,
    /// `repeated` (doubles packed).
    Repeated,
}

/// One field of a message.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    pub name: &'static str,
    pub number: u32,
    pub ty: Ty,
    pub label: Label,
}

/// A message: its full name and its fields in field-number order.
#[derive(Debug)]
pub struct Msg {
    pub full_name: &'static str,
    pub fields: &'static [Field],
}

impl Msg {
    /// The name in its package (`quadsim.VehicleState` -> `VehicleState`).
    pub fn short_name(&self) -> &'static str {
        self.full_name.rsplit('.').next().unwrap_or(self.full_name)
    }
}

const fn f(name: &'static str, number: u32, ty: Ty) -> Field {
    Field {
        name,
        number,
        ty,
        label: Label::Plain,
    }
}

const fn opt(name: &'static str, number: u32, ty: Ty) -> Field {
    Field {
        name,
        number,
        ty,
        label: Label::Optional,
    }
}

const fn rep(name: &'static str, number: u32, ty: Ty) -> Field {
    Field {
        name,
        number,
        ty,
        label: Label::Repeated,
    }
}

const D: Ty = Ty::Double;
const U64: Ty = Ty::Uint64;
const U32: Ty = Ty::Uint32;
const S: Ty = Ty::String;

pub static VECTOR3: Msg = Msg {
    full_name: "quadsim.Vector3",
    fields: &[f("x", 1, D), f("y", 2, D), f("z", 3, D)],
};
pub static EULER: Msg = Msg {
    full_name: "quadsim.Euler",
    fields: &[f("phi", 1, D), f("theta", 2, D), f("psi", 3, D)],
};
pub static RATES: Msg = Msg {
    full_name: "quadsim.Rates",
    fields: &[f("p", 1, D), f("q", 2, D), f("r", 3, D)],
};
/// Four values keyed z, x, y, psi (as the JSON's).
pub static XYZ_PSI: Msg = Msg {
    full_name: "quadsim.XyzPsi",
    fields: &[f("z", 1, D), f("x", 2, D), f("y", 3, D), f("psi", 4, D)],
};
const V3: Ty = Ty::Message(&VECTOR3);

/// `/quadsim/state` and `/quadsim/estimate`.
pub static VEHICLE_STATE: Msg = Msg {
    full_name: "quadsim.VehicleState",
    fields: &[
        f("seq", 1, U64),
        f("t", 2, D),
        f("position", 3, V3),
        f("velocity", 4, V3),
        f("euler", 5, Ty::Message(&EULER)),
        f("body_rates", 6, Ty::Message(&RATES)),
        rep("rotor_speeds", 7, D),
    ],
};

/// `/quadsim/reference`.
pub static REFERENCE_SAMPLE: Msg = Msg {
    full_name: "quadsim.ReferenceSample",
    fields: &[
        f("seq", 1, U64),
        f("t", 2, D),
        f("position", 3, V3),
        f("velocity", 4, V3),
        f("acceleration", 5, V3),
        f("jerk", 6, V3),
        f("snap", 7, V3),
        f("psi", 8, D),
        f("psi_dot", 9, D),
        f("psi_ddot", 10, D),
    ],
};

/// `/quadsim/command`.
pub static ACTUATOR_COMMAND: Msg = Msg {
    full_name: "quadsim.ActuatorCommand",
    fields: &[
        f("seq", 1, U64),
        f("t", 2, D),
        f("u1", 3, D),
        f("u2", 4, D),
        f("u3", 5, D),
        f("u4", 6, D),
        f("saturation", 7, U32),
        rep("saturation_flags", 8, S),
        f("lyapunov", 9, Ty::Message(&XYZ_PSI)),
        f("reference", 10, Ty::Message(&XYZ_PSI)),
        opt("applied", 11, Ty::Bool),
    ],
};

/// `/quadsim/tracking_error`.
pub static TRACKING_ERROR: Msg = Msg {
    full_name: "quadsim.TrackingError",
    fields: &[
        f("seq", 1, U64),
        f("t", 2, D),
        f("x", 3, D),
        f("y", 4, D),
        f("z", 5, D),
        f("psi", 6, D),
    ],
};

/// `/quadsim/cycle`.
pub static CYCLE: Msg = Msg {
    full_name: "quadsim.Cycle",
    fields: &[
        f("seq", 1, U64),
        f("t", 2, D),
        f("outcome", 3, S),
        f("host_stalls", 4, U64),
        f("loop_misses", 5, U64),
        f("slips", 6, U64),
        opt("round_trip_us", 7, D),
        opt("wake_jitter_us", 8, D),
        opt("deadline_slack_us", 9, D),
    ],
};

pub static IMU: Msg = Msg {
    full_name: "quadsim.Imu",
    fields: &[
        f("t", 1, D),
        f("gyro", 2, V3),
        f("accel", 3, V3),
        f("saturated", 4, Ty::Bool),
    ],
};
pub static BAROMETER: Msg = Msg {
    full_name: "quadsim.Barometer",
    fields: &[f("t", 1, D), f("altitude", 2, D)],
};
pub static MAGNETOMETER: Msg = Msg {
    full_name: "quadsim.Magnetometer",
    fields: &[f("t", 1, D), f("field", 2, V3)],
};
pub static FIX: Msg = Msg {
    full_name: "quadsim.Fix",
    fields: &[
        f("measured_t", 1, D),
        f("available_t", 2, D),
        f("position", 3, V3),
    ],
};

/// `/quadsim/sensors`.
pub static SENSOR_SAMPLE: Msg = Msg {
    full_name: "quadsim.SensorSample",
    fields: &[
        f("seq", 1, U64),
        f("t", 2, D),
        rep("present", 3, S),
        opt("imu", 4, Ty::Message(&IMU)),
        opt("barometer", 5, Ty::Message(&BAROMETER)),
        opt("magnetometer", 6, Ty::Message(&MAGNETOMETER)),
        opt("fix", 7, Ty::Message(&FIX)),
        rep("rotor_speeds", 8, D),
    ],
};

/// `/quadsim/estimate/status`.
pub static ESTIMATE_STATUS: Msg = Msg {
    full_name: "quadsim.EstimateStatus",
    fields: &[
        f("seq", 1, U64),
        f("t", 2, D),
        f("position_sigma", 3, V3),
        f("position_3sigma", 4, V3),
        f("position_minus_3sigma", 5, V3),
        f("velocity_sigma", 6, V3),
        f("velocity_3sigma", 7, V3),
        f("velocity_minus_3sigma", 8, V3),
        f("attitude_sigma", 9, V3),
        f("attitude_3sigma", 10, V3),
        f("attitude_minus_3sigma", 11, V3),
        opt("position_error", 12, V3),
        opt("velocity_error", 13, V3),
        opt("attitude_error", 14, V3),
        f("accel_bias", 15, V3),
        f("gyro_bias", 16, V3),
        f("rejected", 17, U32),
        rep("rejected_readings", 18, S),
        opt("compute_cpu_us", 19, D),
        opt("sensors_to_publish_us", 20, D),
    ],
};

/// The messages of `quadsim/vehicle.proto`, dependencies first.
pub static FILE_MESSAGES: [&Msg; 15] = [
    &VECTOR3,
    &EULER,
    &RATES,
    &XYZ_PSI,
    &VEHICLE_STATE,
    &REFERENCE_SAMPLE,
    &ACTUATOR_COMMAND,
    &TRACKING_ERROR,
    &CYCLE,
    &IMU,
    &BAROMETER,
    &MAGNETOMETER,
    &FIX,
    &SENSOR_SAMPLE,
    &ESTIMATE_STATUS,
];

/// `foxglove.FrameTransform` as Foxglove publishes it (the decoder's description; the
/// descriptor written is Foxglove's own, [`FRAME_TRANSFORM_DESCRIPTOR`]).
pub static FRAME_TRANSFORM: Msg = Msg {
    full_name: "foxglove.FrameTransform",
    fields: &[
        f("timestamp", 1, Ty::Message(&TIMESTAMP)),
        f("parent_frame_id", 2, S),
        f("child_frame_id", 3, S),
        f("translation", 4, Ty::Message(&FOXGLOVE_VECTOR3)),
        f("rotation", 5, Ty::Message(&QUATERNION)),
    ],
};
pub static TIMESTAMP: Msg = Msg {
    full_name: "google.protobuf.Timestamp",
    fields: &[f("seconds", 1, Ty::Int64), f("nanos", 2, Ty::Int32)],
};
pub static FOXGLOVE_VECTOR3: Msg = Msg {
    full_name: "foxglove.Vector3",
    fields: &[f("x", 1, D), f("y", 2, D), f("z", 3, D)],
};
pub static QUATERNION: Msg = Msg {
    full_name: "foxglove.Quaternion",
    fields: &[f("x", 1, D), f("y", 2, D), f("z", 3, D), f("w", 4, D)],
};

/// The message of a protobuf one-vehicle topic (None for a JSON topic or a fleet topic).
pub fn message_of(topic: &str) -> Option<&'static Msg> {
    Some(match topic {
        topics::STATE | topics::ESTIMATE => &VEHICLE_STATE,
        topics::REFERENCE => &REFERENCE_SAMPLE,
        topics::COMMAND => &ACTUATOR_COMMAND,
        topics::TRACKING_ERROR => &TRACKING_ERROR,
        topics::CYCLE => &CYCLE,
        topics::SENSORS => &SENSOR_SAMPLE,
        topics::ESTIMATE_STATUS => &ESTIMATE_STATUS,
        topics::TF => &FRAME_TRANSFORM,
        _ => return None,
    })
}

// ---------------------------------------------------------------------------------------------
// The descriptor

fn field_descriptor(field: &Field, oneofs: &mut Vec<OneofDescriptorProto>) -> FieldDescriptorProto {
    let (ty, type_name) = match field.ty {
        Ty::Double => (PbType::Double, None),
        Ty::Uint64 => (PbType::Uint64, None),
        Ty::Uint32 => (PbType::Uint32, None),
        Ty::Int64 => (PbType::Int64, None),
        Ty::Int32 => (PbType::Int32, None),
        Ty::Bool => (PbType::Bool, None),
        Ty::String => (PbType::String, None),
        Ty::Message(m) => (PbType::Message, Some(format!(".{}", m.full_name))),
    };
    let label = if field.label == Label::Repeated {
        PbLabel::Repeated
    } else {
        PbLabel::Optional
    };
    // A proto3 optional scalar sits alone in a synthetic oneof `_<field>` (a message field has
    // presence of its own).
    let optional = field.label == Label::Optional && !matches!(field.ty, Ty::Message(_));
    let oneof_index = optional.then(|| {
        oneofs.push(OneofDescriptorProto {
            name: Some(format!("_{}", field.name)),
            options: None,
        });
        oneofs.len() as i32 - 1
    });
    FieldDescriptorProto {
        name: Some(field.name.to_string()),
        number: Some(field.number as i32),
        label: Some(label as i32),
        r#type: Some(ty as i32),
        type_name,
        json_name: Some(super::fleet::json_name(field.name)),
        oneof_index,
        proto3_optional: optional.then_some(true),
        ..Default::default()
    }
}

fn message_descriptor(m: &Msg) -> DescriptorProto {
    let mut oneofs = Vec::new();
    let field = m
        .fields
        .iter()
        .map(|x| field_descriptor(x, &mut oneofs))
        .collect();
    DescriptorProto {
        name: Some(m.short_name().to_string()),
        field,
        oneof_decl: oneofs,
        ..Default::default()
    }
}

/// The `quadsim/vehicle.proto` file (proto3, package `quadsim`), as a descriptor.
pub fn file_descriptor() -> FileDescriptorProto {
    FileDescriptorProto {
        name: Some(FILE_NAME.to_string()),
        package: Some(PACKAGE.to_string()),
        syntax: Some("proto3".to_string()),
        message_type: FILE_MESSAGES
            .iter()
            .map(|m| message_descriptor(m))
            .collect(),
        ..Default::default()
    }
}

/// The descriptor set of the one-vehicle messages (one file, no dependencies).
pub fn descriptor_set() -> FileDescriptorSet {
    FileDescriptorSet {
        file: vec![file_descriptor()],
    }
}

/// [`descriptor_set`], serialized: the schema data of every protobuf one-vehicle topic but
/// `/tf`. Built once per process.
pub fn descriptor_bytes() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| prost::Message::encode_to_vec(&descriptor_set()))
}

// ---------------------------------------------------------------------------------------------
// The encoder

const VARINT: u64 = 0;
const FIXED64: u64 = 1;
const LEN: u64 = 2;

#[inline]
fn varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push(v as u8 | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

#[inline]
fn key(buf: &mut Vec<u8>, number: u32, wire_type: u64) {
    varint(buf, (u64::from(number) << 3) | wire_type);
}

#[inline]
fn double(buf: &mut Vec<u8>, number: u32, v: f64) {
    if v.to_bits() != 0 {
        key(buf, number, FIXED64);
        buf.extend_from_slice(&v.to_le_bytes());
    }
}

#[inline]
fn opt_double(buf: &mut Vec<u8>, number: u32, v: Option<f64>) {
    if let Some(v) = v {
        key(buf, number, FIXED64);
        buf.extend_from_slice(&v.to_le_bytes());
    }
}

#[inline]
fn uint(buf: &mut Vec<u8>, number: u32, v: u64) {
    if v != 0 {
        key(buf, number, VARINT);
        varint(buf, v);
    }
}

#[inline]
fn boolean(buf: &mut Vec<u8>, number: u32, v: bool) {
    if v {
        key(buf, number, VARINT);
        buf.push(1);
    }
}

#[inline]
fn string(buf: &mut Vec<u8>, number: u32, s: &str) {
    if !s.is_empty() {
        repeated_string(buf, number, s);
    }
}

/// One element of a repeated string (written even when empty).
#[inline]
fn repeated_string(buf: &mut Vec<u8>, number: u32, s: &str) {
    key(buf, number, LEN);
    varint(buf, s.len() as u64);
    buf.extend_from_slice(s.as_bytes());
}

#[inline]
fn packed_doubles(buf: &mut Vec<u8>, number: u32, values: &[f64]) {
    if !values.is_empty() {
        key(buf, number, LEN);
        varint(buf, 8 * values.len() as u64);
        for v in values {
            buf.extend_from_slice(&v.to_le_bytes());
        }
    }
}

/// A message field, always written: `body` writes its fields. Every body here is shorter than
/// 128 bytes (one length byte); a longer one is moved to make room for its length.
#[inline]
fn message(buf: &mut Vec<u8>, number: u32, body: impl FnOnce(&mut Vec<u8>)) {
    key(buf, number, LEN);
    let at = buf.len();
    buf.push(0);
    body(buf);
    let len = buf.len() - at - 1;
    if len < 0x80 {
        buf[at] = len as u8;
    } else {
        let mut head = Vec::with_capacity(10);
        varint(&mut head, len as u64);
        buf.splice(at..at + 1, head);
    }
}

/// A message of three doubles numbered 1, 2, 3 (`Vector3`, `Euler`, `Rates`).
#[inline]
fn three(buf: &mut Vec<u8>, number: u32, v: &[f64; 3]) {
    message(buf, number, |b| {
        double(b, 1, v[0]);
        double(b, 2, v[1]);
        double(b, 3, v[2]);
    });
}

/// A message of four doubles numbered 1..=4 (`XyzPsi` z, x, y, psi; `Quaternion` x, y, z, w).
#[inline]
fn four(buf: &mut Vec<u8>, number: u32, v: [f64; 4]) {
    message(buf, number, |b| {
        double(b, 1, v[0]);
        double(b, 2, v[1]);
        double(b, 3, v[2]);
        double(b, 4, v[3]);
    });
}

/// `quadsim.VehicleState` of a state (or an estimate) into `buf` (cleared first).
pub fn encode_state(buf: &mut Vec<u8>, s: &VehicleState) {
    buf.clear();
    uint(buf, 1, s.header.seq);
    double(buf, 2, secs(s.header.sim_time_ns));
    three(buf, 3, &s.position);
    three(buf, 4, &s.velocity);
    three(buf, 5, &s.euler);
    three(buf, 6, &s.body_rates);
    packed_doubles(buf, 7, &s.rotor_speeds);
}

/// `foxglove.FrameTransform` world -> body of a state into `buf` (cleared first).
pub fn encode_frame_transform(buf: &mut Vec<u8>, s: &VehicleState) {
    buf.clear();
    let t = s.header.sim_time_ns;
    message(buf, 1, |b| {
        uint(b, 1, t / 1_000_000_000);
        uint(b, 2, t % 1_000_000_000);
    });
    string(buf, 2, "world");
    string(buf, 3, "body");
    three(buf, 4, &s.position);
    four(buf, 5, super::quaternion(&s.euler));
}

/// `quadsim.ReferenceSample` into `buf` (cleared first).
pub fn encode_reference(buf: &mut Vec<u8>, r: &ReferenceSample) {
    buf.clear();
    uint(buf, 1, r.header.seq);
    double(buf, 2, secs(r.header.sim_time_ns));
    three(buf, 3, &r.position);
    three(buf, 4, &r.velocity);
    three(buf, 5, &r.acceleration);
    three(buf, 6, &r.jerk);
    three(buf, 7, &r.snap);
    double(buf, 8, r.psi[0]);
    double(buf, 9, r.psi[1]);
    double(buf, 10, r.psi[2]);
}

/// `quadsim.ActuatorCommand` into `buf` (cleared first): `seq` the state it answers.
pub fn encode_command(buf: &mut Vec<u8>, c: &ActuatorCommand, applied: Option<bool>) {
    buf.clear();
    uint(buf, 1, c.state_seq);
    double(buf, 2, secs(c.header.sim_time_ns));
    double(buf, 3, c.u[0]);
    double(buf, 4, c.u[1]);
    double(buf, 5, c.u[2]);
    double(buf, 6, c.u[3]);
    uint(buf, 7, u64::from(c.saturation));
    if c.saturation != 0 {
        for name in saturation_names(c.saturation) {
            repeated_string(buf, 8, name);
        }
    }
    four(buf, 9, c.lyapunov);
    let r = c.reference;
    four(buf, 10, [r[2], r[0], r[1], r[3]]);
    if let Some(a) = applied {
        key(buf, 11, VARINT);
        buf.push(u8::from(a));
    }
}

/// `quadsim.TrackingError` into `buf` (cleared first): `e` is (x, y, z, psi).
pub fn encode_tracking_error(buf: &mut Vec<u8>, seq: u64, t_ns: u64, e: [f64; 4]) {
    buf.clear();
    uint(buf, 1, seq);
    double(buf, 2, secs(t_ns));
    double(buf, 3, e[0]);
    double(buf, 4, e[1]);
    double(buf, 5, e[2]);
    double(buf, 6, e[3]);
}

/// Microseconds of a duration in ns, None for [`NO_DURATION`].
fn duration_us(ns: u64) -> Option<f64> {
    (ns != NO_DURATION).then_some(ns as f64 * 1e-3)
}

/// `quadsim.Cycle` into `buf` (cleared first).
pub fn encode_cycle(buf: &mut Vec<u8>, c: &CycleReport) {
    buf.clear();
    uint(buf, 1, c.header.seq);
    double(buf, 2, secs(c.header.sim_time_ns));
    string(
        buf,
        3,
        if c.outcome == OUTCOME_ON_TIME {
            "on_time"
        } else {
            "held"
        },
    );
    uint(buf, 4, c.host_stalls);
    uint(buf, 5, c.loop_misses);
    uint(buf, 6, c.slips);
    opt_double(buf, 7, duration_us(c.round_trip_ns));
    opt_double(buf, 8, duration_us(c.wake_jitter_ns));
    opt_double(buf, 9, duration_us(c.deadline_slack_ns));
}

/// `quadsim.SensorSample` into `buf` (cleared first): each reading the sample holds.
pub fn encode_sensors(buf: &mut Vec<u8>, s: &SensorSample) {
    buf.clear();
    let has = |bit: u32| s.present & bit != 0;
    uint(buf, 1, s.header.seq);
    double(buf, 2, secs(s.header.sim_time_ns));
    for name in reading_names(s.present) {
        repeated_string(buf, 3, name);
    }
    if has(sensor::IMU) {
        message(buf, 4, |b| {
            double(b, 1, secs(s.imu_time_ns));
            three(b, 2, &s.gyro);
            three(b, 3, &s.accel);
            boolean(b, 4, has(sensor::IMU_SATURATED));
        });
    }
    if has(sensor::BAROMETER) {
        message(buf, 5, |b| {
            double(b, 1, secs(s.barometer_time_ns));
            double(b, 2, s.altitude);
        });
    }
    if has(sensor::MAGNETOMETER) {
        message(buf, 6, |b| {
            double(b, 1, secs(s.magnetometer_time_ns));
            three(b, 2, &s.field);
        });
    }
    if has(sensor::FIX) {
        message(buf, 7, |b| {
            double(b, 1, secs(s.fix_measured_ns));
            double(b, 2, secs(s.fix_available_ns));
            three(b, 3, &s.fix_position);
        });
    }
    packed_doubles(buf, 8, &s.rotor_speeds);
}

/// What a `quadsim.EstimateStatus` holds, computed by the log's writer.
#[derive(Debug, Clone, Copy)]
pub struct Status {
    pub seq: u64,
    pub t_ns: u64,
    pub position_sigma: [f64; 3],
    pub velocity_sigma: [f64; 3],
    pub attitude_sigma: [f64; 3],
    pub position_error: Option<[f64; 3]>,
    pub velocity_error: Option<[f64; 3]>,
    pub attitude_error: Option<[f64; 3]>,
    pub accel_bias: [f64; 3],
    pub gyro_bias: [f64; 3],
    pub rejected: u32,
    pub compute_cpu_us: Option<f64>,
    pub sensors_to_publish_us: Option<f64>,
}

/// `quadsim.EstimateStatus` into `buf` (cleared first): each sigma with its 3-sigma bounds.
pub fn encode_estimate_status(buf: &mut Vec<u8>, s: &Status) {
    buf.clear();
    let scaled = |v: &[f64; 3], k: f64| [k * v[0], k * v[1], k * v[2]];
    uint(buf, 1, s.seq);
    double(buf, 2, secs(s.t_ns));
    for (first, sigma) in [
        (3, &s.position_sigma),
        (6, &s.velocity_sigma),
        (9, &s.attitude_sigma),
    ] {
        three(buf, first, sigma);
        three(buf, first + 1, &scaled(sigma, 3.0));
        three(buf, first + 2, &scaled(sigma, -3.0));
    }
    for (number, e) in [
        (12, &s.position_error),
        (13, &s.velocity_error),
        (14, &s.attitude_error),
    ] {
        if let Some(e) = e {
            three(buf, number, e);
        }
    }
    three(buf, 15, &s.accel_bias);
    three(buf, 16, &s.gyro_bias);
    uint(buf, 17, u64::from(s.rejected));
    for name in reading_names(s.rejected) {
        repeated_string(buf, 18, name);
    }
    opt_double(buf, 19, s.compute_cpu_us);
    opt_double(buf, 20, s.sensors_to_publish_us);
}

// ---------------------------------------------------------------------------------------------
// The decoder

fn decode_error(m: &Msg, reason: impl Into<String>) -> LogError {
    LogError::Decode {
        message: m.full_name,
        reason: reason.into(),
    }
}

/// A cursor over a message's bytes.
struct Cursor<'a> {
    buf: &'a [u8],
    msg: &'static Msg,
}

impl<'a> Cursor<'a> {
    fn varint(&mut self) -> Result<u64, LogError> {
        let mut v = 0u64;
        for i in 0..10 {
            let Some((&b, rest)) = self.buf.split_first() else {
                return Err(decode_error(self.msg, "a varint runs past the end"));
            };
            self.buf = rest;
            v |= u64::from(b & 0x7f) << (7 * i);
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err(decode_error(self.msg, "a varint is longer than 10 bytes"))
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], LogError> {
        if n > self.buf.len() {
            return Err(decode_error(self.msg, "a field runs past the end"));
        }
        let (head, rest) = self.buf.split_at(n);
        self.buf = rest;
        Ok(head)
    }
}

/// The JSON value of a field's zero (a proto3 scalar left out).
fn zero(ty: Ty) -> Option<Value> {
    Some(match ty {
        Ty::Double => Value::from(0.0),
        Ty::Uint64 | Ty::Uint32 => Value::from(0u64),
        Ty::Int64 | Ty::Int32 => Value::from(0i64),
        Ty::Bool => Value::Bool(false),
        Ty::String => Value::String(String::new()),
        Ty::Message(_) => return None,
    })
}

fn scalar(
    msg: &'static Msg,
    field: &Field,
    wire: u64,
    c: &mut Cursor<'_>,
) -> Result<Value, LogError> {
    let wrong = || {
        decode_error(
            msg,
            format!("field {} has the wrong wire type {wire}", field.name),
        )
    };
    Ok(match field.ty {
        Ty::Double => {
            if wire != FIXED64 {
                return Err(wrong());
            }
            Value::from(f64::from_le_bytes(c.take(8)?.try_into().unwrap()))
        }
        Ty::Uint64 | Ty::Uint32 | Ty::Int64 | Ty::Int32 | Ty::Bool => {
            if wire != VARINT {
                return Err(wrong());
            }
            let v = c.varint()?;
            match field.ty {
                Ty::Uint64 => Value::from(v),
                Ty::Uint32 => Value::from(v as u32),
                Ty::Int64 => Value::from(v as i64),
                Ty::Int32 => Value::from(v as i32),
                _ => Value::Bool(v != 0),
            }
        }
        Ty::String => {
            if wire != LEN {
                return Err(wrong());
            }
            let n = c.varint()? as usize;
            let bytes = c.take(n)?;
            Value::String(
                std::str::from_utf8(bytes)
                    .map_err(|_| decode_error(msg, format!("{} is not UTF-8", field.name)))?
                    .to_string(),
            )
        }
        Ty::Message(m) => {
            if wire != LEN {
                return Err(wrong());
            }
            let n = c.varint()? as usize;
            decode(m, c.take(n)?)?
        }
    })
}

/// Decodes a message of `msg` into its JSON form: every field by name, a scalar left out as its
/// zero, an absent optional field or message left out; a field the description does not know
/// is skipped (a newer writer may add fields).
pub fn decode(msg: &'static Msg, buf: &[u8]) -> Result<Value, LogError> {
    let mut out = Map::new();
    for field in msg.fields {
        match field.label {
            Label::Repeated => {
                out.insert(field.name.to_string(), Value::Array(Vec::new()));
            }
            Label::Plain => {
                if let Some(z) = zero(field.ty) {
                    out.insert(field.name.to_string(), z);
                }
            }
            Label::Optional => {}
        }
    }
    let mut c = Cursor { buf, msg };
    while !c.buf.is_empty() {
        let k = c.varint()?;
        let (number, wire) = ((k >> 3) as u32, k & 7);
        let Some(field) = msg.fields.iter().find(|x| x.number == number) else {
            match wire {
                VARINT => {
                    c.varint()?;
                }
                FIXED64 => {
                    c.take(8)?;
                }
                LEN => {
                    let n = c.varint()? as usize;
                    c.take(n)?;
                }
                5 => {
                    c.take(4)?;
                }
                other => return Err(decode_error(msg, format!("wire type {other}"))),
            }
            continue;
        };
        if field.label == Label::Repeated {
            let list = match out.get_mut(field.name) {
                Some(Value::Array(list)) => list,
                _ => unreachable!("every repeated field starts as an array"),
            };
            if matches!(field.ty, Ty::Double) && wire == LEN {
                let n = c.varint()? as usize;
                let bytes = c.take(n)?;
                if bytes.len() % 8 != 0 {
                    return Err(decode_error(msg, format!("{}: packed length", field.name)));
                }
                list.extend(
                    bytes
                        .chunks_exact(8)
                        .map(|b| Value::from(f64::from_le_bytes(b.try_into().unwrap()))),
                );
            } else {
                list.push(scalar(msg, field, wire, &mut c)?);
            }
        } else {
            let v = scalar(msg, field, wire, &mut c)?;
            out.insert(field.name.to_string(), v);
        }
    }
    // A message field always written that was not: its zero message (as a reader of proto3
    // takes it), so that the JSON form has every field.
    for field in msg.fields {
        if let (Label::Plain, Ty::Message(m)) = (field.label, field.ty) {
            if !out.contains_key(field.name) {
                out.insert(field.name.to_string(), decode(m, &[])?);
            }
        }
    }
    Ok(Value::Object(out))
}

/// Decodes a message of the one-vehicle protobuf topic `topic` into its JSON form (None: not
/// such a topic).
pub fn decode_topic(topic: &str, buf: &[u8]) -> Option<Result<Value, LogError>> {
    message_of(topic).map(|m| decode(m, buf))
}
