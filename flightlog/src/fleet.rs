//! The fleet's messages: one protobuf message per topic per tick carrying every vehicle.
//!
//! A fleet of many vehicles at 1 kHz cannot be logged as one JSON message per vehicle and
//! sample. On the fleet topics each tick is one protobuf message (`quadsim.FleetState`,
//! `quadsim.FleetCommand`, `quadsim.FleetCycle`) whose repeated `entries` hold one entry per
//! vehicle. The schema travels in the file: MCAP schema encoding `protobuf`, schema data a
//! serialized `google.protobuf.FileDescriptorSet` built here in code ([`descriptor_set`]), so
//! Foxglove and any protobuf reader decode the messages with no `.proto` file at hand.
//!
//! The encoder is written by hand: it writes the protobuf wire format straight from the wire
//! samples into a buffer that the caller reuses, so a warm log allocates nothing per message.
//! It writes the canonical proto3 form, as protoc's encoders do: fields in field-number order;
//! a scalar field whose value is zero (all bits zero: `-0.0` is written) is left out; a message
//! field is always written, even when all its fields are zero, so that a reader always finds
//! `position`, `euler`, ... The durations of a cycle are `optional double` (proto3 optional,
//! with presence): a duration the plant did not measure ([`NO_DURATION`]) is not written, a
//! measured one is written even when zero. A command's `applied` is `optional bool` the same
//! way: absent when the recorder did not learn the outcome.
//!
//! Field names and units are those of the JSON schemas in `flightlog/schemas/quadsim/`.

use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{
    DescriptorProto, FieldDescriptorProto, FieldOptions, FileDescriptorProto, FileDescriptorSet,
    OneofDescriptorProto,
};
use shared_types::{ActuatorCommand, CycleReport, Finite, Header, VehicleState, NO_DURATION};
use std::sync::OnceLock;

/// Full names of the three fleet messages (the MCAP schema names).
pub mod names {
    pub const FLEET_STATE: &str = "quadsim.FleetState";
    pub const FLEET_COMMAND: &str = "quadsim.FleetCommand";
    pub const FLEET_CYCLE: &str = "quadsim.FleetCycle";
}

/// The protobuf package of the fleet messages.
pub const PACKAGE: &str = "quadsim";
/// Name of the file in the descriptor set.
pub const FILE_NAME: &str = "quadsim/fleet.proto";

/// Field numbers, one module per message. The descriptor, the encoder and the reader all take
/// their numbers from here.
pub mod field {
    /// `Vector3 { double x = 1; double y = 2; double z = 3; }`.
    pub mod vector3 {
        pub const X: u32 = 1;
        pub const Y: u32 = 2;
        pub const Z: u32 = 3;
    }
    /// `Euler { double phi = 1; double theta = 2; double psi = 3; }`.
    pub mod euler {
        pub const PHI: u32 = 1;
        pub const THETA: u32 = 2;
        pub const PSI: u32 = 3;
    }
    /// `Rates { double p = 1; double q = 2; double r = 3; }`.
    pub mod rates {
        pub const P: u32 = 1;
        pub const Q: u32 = 2;
        pub const R: u32 = 3;
    }
    /// `XyzPsi { double z = 1; double x = 2; double y = 3; double psi = 4; }`.
    pub mod xyz_psi {
        pub const Z: u32 = 1;
        pub const X: u32 = 2;
        pub const Y: u32 = 3;
        pub const PSI: u32 = 4;
    }
    /// `VehicleState`, one vehicle's entry of a `FleetState`.
    pub mod vehicle_state {
        pub const VEHICLE: u32 = 1;
        pub const POSITION: u32 = 2;
        pub const VELOCITY: u32 = 3;
        pub const EULER: u32 = 4;
        pub const BODY_RATES: u32 = 5;
        pub const ROTOR_SPEEDS: u32 = 6;
    }
    /// `Command`, one vehicle's entry of a `FleetCommand`.
    pub mod command {
        pub const VEHICLE: u32 = 1;
        pub const STATE_SEQ: u32 = 2;
        pub const U1: u32 = 3;
        pub const U2: u32 = 4;
        pub const U3: u32 = 5;
        pub const U4: u32 = 6;
        pub const SATURATION: u32 = 7;
        pub const LYAPUNOV: u32 = 8;
        pub const REFERENCE: u32 = 9;
        pub const APPLIED: u32 = 10;
    }
    /// `CycleEntry`, one vehicle's entry of a `FleetCycle`.
    pub mod cycle_entry {
        pub const VEHICLE: u32 = 1;
        pub const OUTCOME: u32 = 2;
        pub const U1: u32 = 3;
        pub const U2: u32 = 4;
        pub const U3: u32 = 5;
        pub const U4: u32 = 6;
    }
    /// The head of the three fleet messages: `seq = 1; t = 2; vehicles = 3;`.
    pub mod fleet {
        pub const SEQ: u32 = 1;
        pub const T: u32 = 2;
        pub const VEHICLES: u32 = 3;
    }
    /// `FleetState { ...; repeated VehicleState entries = 4; }`.
    pub mod fleet_state {
        pub const ENTRIES: u32 = 4;
    }
    /// `FleetCommand { ...; repeated Command entries = 4; }`.
    pub mod fleet_command {
        pub const ENTRIES: u32 = 4;
    }
    /// `FleetCycle`, after the head.
    pub mod fleet_cycle {
        pub const ROUND_TRIP_US: u32 = 4;
        pub const WAKE_JITTER_US: u32 = 5;
        pub const DEADLINE_SLACK_US: u32 = 6;
        pub const HOST_STALLS: u32 = 7;
        pub const LOOP_MISSES: u32 = 8;
        pub const SLIPS: u32 = 9;
        pub const ENTRIES: u32 = 10;
    }
}

/// Outcome strings of a `CycleEntry`, as in the JSON cycle schema.
pub const ON_TIME: &str = "on_time";
pub const HELD: &str = "held";

// ---------------------------------------------------------------------------------------------
// The descriptor

/// One field of a message declaration.
struct Decl {
    name: &'static str,
    number: u32,
    kind: Kind,
}

#[derive(Clone, Copy)]
enum Kind {
    Double,
    Uint32,
    Uint64,
    String,
    /// A message field of the named type (short name in the package).
    Message(&'static str),
    /// `optional double` / `optional bool` (proto3 optional: explicit presence).
    OptionalDouble,
    OptionalBool,
    /// `repeated double` (packed).
    RepeatedDouble,
    /// `repeated` of the named message type.
    Repeated(&'static str),
}

/// lowerCamelCase of a snake_case field name, as protoc writes `json_name`.
pub(crate) fn json_name(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    let mut upper = false;
    for c in name.chars() {
        if c == '_' {
            upper = true;
        } else if upper {
            out.extend(c.to_uppercase());
            upper = false;
        } else {
            out.push(c);
        }
    }
    out
}

fn message(name: &str, decls: &[Decl]) -> DescriptorProto {
    let mut oneofs = Vec::new();
    let fields = decls
        .iter()
        .map(|d| {
            let (label, ty, type_name) = match d.kind {
                Kind::Double | Kind::OptionalDouble => (Label::Optional, Type::Double, None),
                Kind::Uint32 => (Label::Optional, Type::Uint32, None),
                Kind::Uint64 => (Label::Optional, Type::Uint64, None),
                Kind::String => (Label::Optional, Type::String, None),
                Kind::OptionalBool => (Label::Optional, Type::Bool, None),
                Kind::Message(m) => (Label::Optional, Type::Message, Some(m)),
                Kind::RepeatedDouble => (Label::Repeated, Type::Double, None),
                Kind::Repeated(m) => (Label::Repeated, Type::Message, Some(m)),
            };
            let optional = matches!(d.kind, Kind::OptionalDouble | Kind::OptionalBool);
            // Each proto3 optional field sits alone in a synthetic oneof named `_<field>`,
            // declared after any real oneof (there are none here).
            let oneof_index = optional.then(|| {
                oneofs.push(OneofDescriptorProto {
                    name: Some(format!("_{}", d.name)),
                    options: None,
                });
                oneofs.len() as i32 - 1
            });
            FieldDescriptorProto {
                name: Some(d.name.to_string()),
                number: Some(d.number as i32),
                label: Some(label as i32),
                r#type: Some(ty as i32),
                type_name: type_name.map(|m| format!(".{PACKAGE}.{m}")),
                json_name: Some(json_name(d.name)),
                oneof_index,
                proto3_optional: optional.then_some(true),
                options: matches!(d.kind, Kind::RepeatedDouble).then(|| FieldOptions {
                    packed: Some(true),
                    ..Default::default()
                }),
                ..Default::default()
            }
        })
        .collect();
    DescriptorProto {
        name: Some(name.to_string()),
        field: fields,
        oneof_decl: oneofs,
        ..Default::default()
    }
}

/// The head shared by the three fleet messages.
fn head() -> [Decl; 3] {
    use field::fleet::*;
    [
        Decl {
            name: "seq",
            number: SEQ,
            kind: Kind::Uint64,
        },
        Decl {
            name: "t",
            number: T,
            kind: Kind::Double,
        },
        Decl {
            name: "vehicles",
            number: VEHICLES,
            kind: Kind::Uint32,
        },
    ]
}

fn doubles(names: &[(&'static str, u32)]) -> Vec<Decl> {
    names
        .iter()
        .map(|&(name, number)| Decl {
            name,
            number,
            kind: Kind::Double,
        })
        .collect()
}

fn decl(name: &'static str, number: u32, kind: Kind) -> Decl {
    Decl { name, number, kind }
}

/// The `quadsim/fleet.proto` file (proto3, package `quadsim`), as a descriptor.
pub fn file_descriptor() -> FileDescriptorProto {
    use field::*;
    let vector3 = doubles(&[("x", vector3::X), ("y", vector3::Y), ("z", vector3::Z)]);
    let euler = doubles(&[
        ("phi", euler::PHI),
        ("theta", euler::THETA),
        ("psi", euler::PSI),
    ]);
    let rates = doubles(&[("p", rates::P), ("q", rates::Q), ("r", rates::R)]);
    let xyz_psi = doubles(&[
        ("z", xyz_psi::Z),
        ("x", xyz_psi::X),
        ("y", xyz_psi::Y),
        ("psi", xyz_psi::PSI),
    ]);
    let vehicle_state = {
        use vehicle_state::*;
        vec![
            decl("vehicle", VEHICLE, Kind::Uint32),
            decl("position", POSITION, Kind::Message("Vector3")),
            decl("velocity", VELOCITY, Kind::Message("Vector3")),
            decl("euler", EULER, Kind::Message("Euler")),
            decl("body_rates", BODY_RATES, Kind::Message("Rates")),
            decl("rotor_speeds", ROTOR_SPEEDS, Kind::RepeatedDouble),
        ]
    };
    let command = {
        use command::*;
        vec![
            decl("vehicle", VEHICLE, Kind::Uint32),
            decl("state_seq", STATE_SEQ, Kind::Uint64),
            decl("u1", U1, Kind::Double),
            decl("u2", U2, Kind::Double),
            decl("u3", U3, Kind::Double),
            decl("u4", U4, Kind::Double),
            decl("saturation", SATURATION, Kind::Uint32),
            decl("lyapunov", LYAPUNOV, Kind::Message("XyzPsi")),
            decl("reference", REFERENCE, Kind::Message("XyzPsi")),
            decl("applied", APPLIED, Kind::OptionalBool),
        ]
    };
    let cycle_entry = {
        use cycle_entry::*;
        vec![
            decl("vehicle", VEHICLE, Kind::Uint32),
            decl("outcome", OUTCOME, Kind::String),
            decl("u1", U1, Kind::Double),
            decl("u2", U2, Kind::Double),
            decl("u3", U3, Kind::Double),
            decl("u4", U4, Kind::Double),
        ]
    };
    let mut fleet_state: Vec<Decl> = head().into();
    fleet_state.push(decl(
        "entries",
        fleet_state::ENTRIES,
        Kind::Repeated("VehicleState"),
    ));
    let mut fleet_command: Vec<Decl> = head().into();
    fleet_command.push(decl(
        "entries",
        fleet_command::ENTRIES,
        Kind::Repeated("Command"),
    ));
    let mut fleet_cycle: Vec<Decl> = head().into();
    {
        use fleet_cycle::*;
        fleet_cycle.extend([
            decl("round_trip_us", ROUND_TRIP_US, Kind::OptionalDouble),
            decl("wake_jitter_us", WAKE_JITTER_US, Kind::OptionalDouble),
            decl("deadline_slack_us", DEADLINE_SLACK_US, Kind::OptionalDouble),
            decl("host_stalls", HOST_STALLS, Kind::Uint64),
            decl("loop_misses", LOOP_MISSES, Kind::Uint64),
            decl("slips", SLIPS, Kind::Uint64),
            decl("entries", ENTRIES, Kind::Repeated("CycleEntry")),
        ]);
    }
    FileDescriptorProto {
        name: Some(FILE_NAME.to_string()),
        package: Some(PACKAGE.to_string()),
        syntax: Some("proto3".to_string()),
        message_type: vec![
            message("Vector3", &vector3),
            message("Euler", &euler),
            message("Rates", &rates),
            message("XyzPsi", &xyz_psi),
            message("VehicleState", &vehicle_state),
            message("FleetState", &fleet_state),
            message("Command", &command),
            message("FleetCommand", &fleet_command),
            message("CycleEntry", &cycle_entry),
            message("FleetCycle", &fleet_cycle),
        ],
        ..Default::default()
    }
}

/// The descriptor set of the fleet messages (one file, no dependencies).
pub fn descriptor_set() -> FileDescriptorSet {
    FileDescriptorSet {
        file: vec![file_descriptor()],
    }
}

/// [`descriptor_set`], serialized: the schema data of the three fleet schemas. Built once per
/// process.
pub fn descriptor_bytes() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| prost::Message::encode_to_vec(&descriptor_set()))
}

// ---------------------------------------------------------------------------------------------
// The encoder

/// Protobuf wire types.
pub mod wire_type {
    pub const VARINT: u8 = 0;
    pub const FIXED64: u8 = 1;
    pub const LEN: u8 = 2;
    pub const FIXED32: u8 = 5;
}

/// The key of a field (every field number here is below 16: one byte).
const fn key(number: u32, wire_type: u8) -> u8 {
    assert!(number < 16);
    ((number << 3) as u8) | wire_type
}

fn varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push(v as u8 | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

use prost::encoding::encoded_len_varint as varint_len;

/// Bytes of a double field: left out when all its bits are zero.
#[inline]
fn double_len(v: f64) -> usize {
    if v.to_bits() == 0 {
        0
    } else {
        9
    }
}

#[inline]
fn double(buf: &mut Vec<u8>, number: u32, v: f64) {
    if v.to_bits() != 0 {
        buf.push(key(number, wire_type::FIXED64));
        buf.extend_from_slice(&v.to_le_bytes());
    }
}

/// Bytes of an unsigned varint field: left out when zero.
#[inline]
fn uint_len(v: u64) -> usize {
    if v == 0 {
        0
    } else {
        1 + varint_len(v)
    }
}

#[inline]
fn uint(buf: &mut Vec<u8>, number: u32, v: u64) {
    if v != 0 {
        buf.push(key(number, wire_type::VARINT));
        varint(buf, v);
    }
}

/// A message field of three or four doubles (`Vector3`, `Euler`, `Rates`, `XyzPsi`): always
/// written; its body is at most 36 bytes, so its length is one byte.
#[inline]
fn small_message_len(values: &[f64]) -> usize {
    values.iter().map(|&v| double_len(v)).sum()
}

#[inline]
fn small_message(buf: &mut Vec<u8>, number: u32, values: &[f64], body: usize) {
    buf.push(key(number, wire_type::LEN));
    buf.push(body as u8);
    for (i, &v) in values.iter().enumerate() {
        double(buf, i as u32 + 1, v);
    }
}

/// The head of a fleet message: the first entry's sequence number and time, the fleet size.
fn write_head(buf: &mut Vec<u8>, header: &Header, vehicles: u32) {
    use field::fleet::*;
    uint(buf, SEQ, header.seq);
    double(buf, T, super::secs(header.sim_time_ns));
    uint(buf, VEHICLES, u64::from(vehicles));
}

/// What one encoded fleet message holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Encoded {
    /// Entries written (one per vehicle whose sample was finite).
    pub entries: u64,
    /// Entries left out because they held a non-finite number.
    pub rejected: u64,
}

/// The first entry's header (the message's sequence number and time), or a zero header.
fn first_header<T: shared_types::Stamped>(samples: &[T]) -> Header {
    samples.first().map(|s| *s.header()).unwrap_or_default()
}

/// Encodes one `quadsim.FleetState` into `buf` (cleared first): `seq` and `t` of the first
/// state (one tick's states share them), `vehicles` the fleet size, one entry per finite state.
pub fn encode_fleet_state(buf: &mut Vec<u8>, vehicles: u32, states: &[VehicleState]) -> Encoded {
    use field::vehicle_state::*;
    buf.clear();
    write_head(buf, &first_header(states), vehicles);
    let mut done = Encoded::default();
    for s in states {
        if !s.is_finite() {
            done.rejected += 1;
            continue;
        }
        let position = small_message_len(&s.position);
        let velocity = small_message_len(&s.velocity);
        let euler = small_message_len(&s.euler);
        let rates = small_message_len(&s.body_rates);
        // Four message fields of key + length + body, and the packed rotor speeds.
        let body = uint_len(u64::from(s.header.vehicle))
            + 8
            + position
            + velocity
            + euler
            + rates
            + 2
            + 32;
        buf.reserve(body + 3);
        buf.push(key(field::fleet_state::ENTRIES, wire_type::LEN));
        varint(buf, body as u64);
        uint(buf, VEHICLE, u64::from(s.header.vehicle));
        small_message(buf, POSITION, &s.position, position);
        small_message(buf, VELOCITY, &s.velocity, velocity);
        small_message(buf, EULER, &s.euler, euler);
        small_message(buf, BODY_RATES, &s.body_rates, rates);
        buf.push(key(ROTOR_SPEEDS, wire_type::LEN));
        buf.push(32);
        for w in s.rotor_speeds {
            buf.extend_from_slice(&w.to_le_bytes());
        }
        done.entries += 1;
    }
    done
}

/// Encodes one `quadsim.FleetCommand` into `buf` (cleared first): `seq` the first command's own
/// number (as the MCAP sequence of a JSON command), `t` its time, one entry per finite command,
/// each naming the state it answers; `applied` (the plant's outcome, None when not known) is
/// written in every entry.
pub fn encode_fleet_command(
    buf: &mut Vec<u8>,
    vehicles: u32,
    commands: &[ActuatorCommand],
    applied: Option<bool>,
) -> Encoded {
    use field::command::*;
    buf.clear();
    write_head(buf, &first_header(commands), vehicles);
    let mut done = Encoded::default();
    for c in commands {
        if !c.is_finite() {
            done.rejected += 1;
            continue;
        }
        // XyzPsi is keyed z, x, y, psi; the lyapunov array is (V_z, V_x, V_y, V_psi) already,
        // the reference array is (x, y, z, psi).
        let reference = [
            c.reference[2],
            c.reference[0],
            c.reference[1],
            c.reference[3],
        ];
        let lyapunov = small_message_len(&c.lyapunov);
        let reference_len = small_message_len(&reference);
        let body = uint_len(u64::from(c.header.vehicle))
            + uint_len(c.state_seq)
            + c.u.iter().map(|&u| double_len(u)).sum::<usize>()
            + uint_len(u64::from(c.saturation))
            + 4
            + lyapunov
            + reference_len
            + if applied.is_some() { 2 } else { 0 };
        buf.reserve(body + 3);
        buf.push(key(field::fleet_command::ENTRIES, wire_type::LEN));
        varint(buf, body as u64);
        uint(buf, VEHICLE, u64::from(c.header.vehicle));
        uint(buf, STATE_SEQ, c.state_seq);
        double(buf, U1, c.u[0]);
        double(buf, U2, c.u[1]);
        double(buf, U3, c.u[2]);
        double(buf, U4, c.u[3]);
        uint(buf, SATURATION, u64::from(c.saturation));
        small_message(buf, LYAPUNOV, &c.lyapunov, lyapunov);
        small_message(buf, REFERENCE, &reference, reference_len);
        if let Some(a) = applied {
            buf.push(key(APPLIED, wire_type::VARINT));
            buf.push(u8::from(a));
        }
        done.entries += 1;
    }
    done
}

/// Microseconds of a duration in ns, None for [`NO_DURATION`].
fn duration_us(ns: u64) -> Option<f64> {
    (ns != NO_DURATION).then_some(ns as f64 * 1e-3)
}

/// Encodes one `quadsim.FleetCycle` into `buf` (cleared first). The plant settles the whole
/// fleet's deadline at once, so the durations and the cumulative counts are the fleet's: they
/// are taken from the first report. Each finite report gives an entry with its vehicle's
/// outcome and applied command.
pub fn encode_fleet_cycle(buf: &mut Vec<u8>, vehicles: u32, cycles: &[CycleReport]) -> Encoded {
    use field::cycle_entry::*;
    use field::fleet_cycle::*;
    buf.clear();
    let first = cycles.first().copied().unwrap_or(CycleReport {
        round_trip_ns: NO_DURATION,
        wake_jitter_ns: NO_DURATION,
        deadline_slack_ns: NO_DURATION,
        ..Default::default()
    });
    write_head(buf, &first.header, vehicles);
    for (number, ns) in [
        (ROUND_TRIP_US, first.round_trip_ns),
        (WAKE_JITTER_US, first.wake_jitter_ns),
        (DEADLINE_SLACK_US, first.deadline_slack_ns),
    ] {
        if let Some(us) = duration_us(ns) {
            buf.push(key(number, wire_type::FIXED64));
            buf.extend_from_slice(&us.to_le_bytes());
        }
    }
    uint(buf, HOST_STALLS, first.host_stalls);
    uint(buf, LOOP_MISSES, first.loop_misses);
    uint(buf, SLIPS, first.slips);
    let mut done = Encoded::default();
    for c in cycles {
        if !c.is_finite() {
            done.rejected += 1;
            continue;
        }
        let outcome = if c.outcome == shared_types::OUTCOME_ON_TIME {
            ON_TIME
        } else {
            HELD
        };
        let body = uint_len(u64::from(c.header.vehicle))
            + 2
            + outcome.len()
            + c.applied_u.iter().map(|&u| double_len(u)).sum::<usize>();
        buf.reserve(body + 2);
        buf.push(key(field::fleet_cycle::ENTRIES, wire_type::LEN));
        varint(buf, body as u64);
        uint(buf, VEHICLE, u64::from(c.header.vehicle));
        buf.push(key(OUTCOME, wire_type::LEN));
        buf.push(outcome.len() as u8);
        buf.extend_from_slice(outcome.as_bytes());
        double(buf, U1, c.applied_u[0]);
        double(buf, U2, c.applied_u[1]);
        double(buf, U3, c.applied_u[2]);
        double(buf, U4, c.applied_u[3]);
        done.entries += 1;
    }
    done
}

#[cfg(test)]
mod tests {
    use super::super::read::{self, FleetMessage};
    use super::super::{topics, FlightLog, LogError};
    use super::*;
    use prost::Message as _;
    use prost_reflect::{DescriptorPool, DynamicMessage, MessageDescriptor, ReflectMessage, Value};
    use serde_json::json;
    use shared_types::{saturation, OUTCOME_HELD, OUTCOME_ON_TIME};
    use std::path::PathBuf;

    const FLEET: u32 = 16;
    const TICKS: u64 = 3;
    /// The vehicle whose state, command and report hold a NaN at tick 1.
    const SICK: u32 = 5;
    /// The vehicle whose numbers are all zero (so its fields are left out) and -0.0.
    const STILL: u32 = 3;

    /// One tick of a fleet, with distinct numbers in every field of every vehicle.
    struct Tick {
        states: Vec<VehicleState>,
        commands: Vec<ActuatorCommand>,
        applied: Option<bool>,
        cycles: Vec<CycleReport>,
    }

    fn header(k: u64, vehicle: u32) -> Header {
        Header {
            vehicle,
            vehicles: FLEET,
            ..Header::new(k, k * 1_000_000 + 7)
        }
    }

    /// A number unique to (tick, vehicle, slot).
    fn number(k: u64, vehicle: u32, slot: usize) -> f64 {
        (k as f64 + 1.0) * 0.1 + f64::from(vehicle) * 1.37 + slot as f64 * 0.0113 - 3.0
    }

    fn values<const N: usize>(k: u64, vehicle: u32, first_slot: usize) -> [f64; N] {
        std::array::from_fn(|i| number(k, vehicle, first_slot + i))
    }

    fn fixture() -> Vec<Tick> {
        fixture_with(-0.0)
    }

    /// The fixture, with `zero` (0.0 or -0.0) in some fields of vehicle [`STILL`].
    fn fixture_with(zero: f64) -> Vec<Tick> {
        (0..TICKS)
            .map(|k| {
                // Vehicles listed out of index order: the index travels in each entry.
                let order = (0..FLEET).rev();
                let states = order
                    .clone()
                    .map(|v| {
                        let mut s = VehicleState {
                            header: header(k, v),
                            position: values(k, v, 0),
                            velocity: values(k, v, 3),
                            euler: values(k, v, 6),
                            body_rates: values(k, v, 9),
                            rotor_speeds: values(k, v, 12),
                        };
                        if v == STILL {
                            s.position = [0.0, zero, 0.0];
                            s.velocity = [0.0; 3];
                            s.body_rates = [zero, 0.0, 1.0];
                        }
                        if v == SICK && k == 1 {
                            s.euler[1] = f64::NAN;
                        }
                        s
                    })
                    .collect();
                let commands = order
                    .clone()
                    .map(|v| {
                        let mut c = ActuatorCommand {
                            header: Header {
                                seq: 100 + k,
                                ..header(k, v)
                            },
                            state_seq: k,
                            u: values(k, v, 20),
                            saturation: ((v % 4) * saturation::TILT_THETA) | saturation::FAILSAFE,
                            lyapunov: values(k, v, 24),
                            reference: values(k, v, 28),
                            ..Default::default()
                        };
                        if v == STILL {
                            c.saturation = 0;
                            c.u = [0.0; 4];
                        }
                        if v == SICK && k == 1 {
                            c.u[0] = f64::INFINITY;
                        }
                        c
                    })
                    .collect();
                let cycles = order
                    .map(|v| {
                        let mut c = CycleReport {
                            header: header(k, v),
                            // Tick 0: not measured; tick 1: measured as zero; tick 2: measured.
                            round_trip_ns: [NO_DURATION, 0, 123_456][k as usize],
                            wake_jitter_ns: [NO_DURATION, 17, 0][k as usize],
                            deadline_slack_ns: [811_000, NO_DURATION, 5][k as usize],
                            outcome: if v % 3 == 0 {
                                OUTCOME_HELD
                            } else {
                                OUTCOME_ON_TIME
                            },
                            host_stalls: k,
                            loop_misses: 2 * k + 1,
                            slips: 300 + k,
                            applied_u: values(k, v, 32),
                            ..Default::default()
                        };
                        if v == SICK && k == 1 {
                            c.applied_u[3] = f64::NAN;
                        }
                        c
                    })
                    .collect();
                Tick {
                    states,
                    commands,
                    applied: [None, Some(false), Some(true)][k as usize],
                    cycles,
                }
            })
            .collect()
    }

    fn temp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("quadsim-fleet-{name}-{}.mcap", std::process::id()))
    }

    /// Writes the fixture as a fleet log; returns the path and the log's counts.
    fn write_fixture(name: &str, ticks: &[Tick]) -> (PathBuf, super::super::Counts) {
        let path = temp(name);
        let mut log = FlightLog::create_fleet(&path, &json!({"fleet": FLEET}), FLEET).unwrap();
        for t in ticks {
            log.write_fleet_states(&t.states).unwrap();
            log.write_fleet_commands(&t.commands, t.applied).unwrap();
            log.write_fleet_cycles(&t.cycles).unwrap();
        }
        log.write_fleet_scene(&ticks[0].states).unwrap();
        (path.clone(), log.finish().unwrap())
    }

    /// Decodes `data` as `desc` with an independent protobuf implementation, and refuses a
    /// field the descriptor does not declare, at any depth (a declared field sent with another
    /// wire type already fails the decode).
    fn decode_strict(desc: MessageDescriptor, data: &[u8]) -> Result<DynamicMessage, String> {
        fn check(m: &DynamicMessage) -> Result<(), String> {
            if let Some(u) = m.unknown_fields().next() {
                return Err(format!(
                    "{}: undeclared field {}",
                    m.descriptor().full_name(),
                    u.number()
                ));
            }
            for (_, value) in m.fields() {
                match value {
                    Value::Message(sub) => check(sub)?,
                    Value::List(items) => {
                        for item in items {
                            if let Value::Message(sub) = item {
                                check(sub)?;
                            }
                        }
                    }
                    _ => {}
                }
            }
            Ok(())
        }
        let m = DynamicMessage::decode(desc, data).map_err(|e| e.to_string())?;
        check(&m)?;
        Ok(m)
    }

    fn get(m: &DynamicMessage, name: &str) -> Value {
        m.get_field_by_name(name)
            .unwrap_or_else(|| panic!("{} has no field {name}", m.descriptor().full_name()))
            .into_owned()
    }

    fn f64_of(m: &DynamicMessage, name: &str) -> u64 {
        get(m, name).as_f64().unwrap().to_bits()
    }

    fn u64_of(m: &DynamicMessage, name: &str) -> u64 {
        match get(m, name) {
            Value::U64(v) => v,
            Value::U32(v) => u64::from(v),
            other => panic!("{name}: {other:?}"),
        }
    }

    fn sub(m: &DynamicMessage, name: &str) -> DynamicMessage {
        assert!(m.has_field_by_name(name), "message field {name} is written");
        get(m, name).as_message().unwrap().clone()
    }

    /// The bits of the doubles of a small message, by field name.
    fn bits(m: &DynamicMessage, name: &str, fields: &[&str]) -> Vec<u64> {
        let s = sub(m, name);
        fields.iter().map(|f| f64_of(&s, f)).collect()
    }

    fn to_bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn entries(m: &DynamicMessage) -> Vec<DynamicMessage> {
        get(m, "entries")
            .as_list()
            .unwrap()
            .iter()
            .map(|v| v.as_message().unwrap().clone())
            .collect()
    }

    /// The finite samples of a tick, as the log keeps them.
    fn finite<T: Finite + Copy>(samples: &[T]) -> Vec<T> {
        samples.iter().copied().filter(|s| s.is_finite()).collect()
    }

    fn head_matches(m: &DynamicMessage, h: &Header) {
        assert_eq!(u64_of(m, "seq"), h.seq);
        assert_eq!(f64_of(m, "t"), super::super::secs(h.sim_time_ns).to_bits());
        assert_eq!(u64_of(m, "vehicles"), u64::from(FLEET));
    }

    fn check_state(m: &DynamicMessage, tick: &Tick) {
        head_matches(m, &tick.states[0].header);
        let want = finite(&tick.states);
        let got = entries(m);
        assert_eq!(got.len(), want.len());
        for (e, s) in got.iter().zip(&want) {
            assert_eq!(u64_of(e, "vehicle"), u64::from(s.header.vehicle));
            assert_eq!(bits(e, "position", &["x", "y", "z"]), to_bits(&s.position));
            assert_eq!(bits(e, "velocity", &["x", "y", "z"]), to_bits(&s.velocity));
            assert_eq!(
                bits(e, "euler", &["phi", "theta", "psi"]),
                to_bits(&s.euler)
            );
            assert_eq!(
                bits(e, "body_rates", &["p", "q", "r"]),
                to_bits(&s.body_rates)
            );
            let rotors: Vec<u64> = get(e, "rotor_speeds")
                .as_list()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap().to_bits())
                .collect();
            assert_eq!(rotors, to_bits(&s.rotor_speeds));
        }
    }

    fn check_command(m: &DynamicMessage, tick: &Tick) {
        head_matches(m, &tick.commands[0].header);
        let want = finite(&tick.commands);
        let got = entries(m);
        assert_eq!(got.len(), want.len());
        for (e, c) in got.iter().zip(&want) {
            assert_eq!(u64_of(e, "vehicle"), u64::from(c.header.vehicle));
            assert_eq!(u64_of(e, "state_seq"), c.state_seq);
            let u: Vec<u64> = ["u1", "u2", "u3", "u4"]
                .iter()
                .map(|n| f64_of(e, n))
                .collect();
            assert_eq!(u, to_bits(&c.u));
            assert_eq!(u64_of(e, "saturation"), u64::from(c.saturation));
            let keys = ["z", "x", "y", "psi"];
            assert_eq!(bits(e, "lyapunov", &keys), to_bits(&c.lyapunov));
            let r = &c.reference;
            assert_eq!(
                bits(e, "reference", &["x", "y", "z", "psi"]),
                to_bits(&[r[0], r[1], r[2], r[3]])
            );
            assert_eq!(e.has_field_by_name("applied"), tick.applied.is_some());
            assert_eq!(
                get(e, "applied").as_bool().unwrap(),
                tick.applied == Some(true)
            );
        }
    }

    fn check_cycle(m: &DynamicMessage, tick: &Tick) {
        let first = &tick.cycles[0];
        head_matches(m, &first.header);
        for (name, ns) in [
            ("round_trip_us", first.round_trip_ns),
            ("wake_jitter_us", first.wake_jitter_ns),
            ("deadline_slack_us", first.deadline_slack_ns),
        ] {
            assert_eq!(m.has_field_by_name(name), ns != NO_DURATION, "{name}");
            if ns != NO_DURATION {
                assert_eq!(f64_of(m, name), (ns as f64 * 1e-3).to_bits(), "{name}");
            }
        }
        assert_eq!(u64_of(m, "host_stalls"), first.host_stalls);
        assert_eq!(u64_of(m, "loop_misses"), first.loop_misses);
        assert_eq!(u64_of(m, "slips"), first.slips);
        let want = finite(&tick.cycles);
        let got = entries(m);
        assert_eq!(got.len(), want.len());
        for (e, c) in got.iter().zip(&want) {
            assert_eq!(u64_of(e, "vehicle"), u64::from(c.header.vehicle));
            let outcome = if c.outcome == OUTCOME_ON_TIME {
                "on_time"
            } else {
                "held"
            };
            assert_eq!(get(e, "outcome").as_str().unwrap(), outcome);
            let u: Vec<u64> = ["u1", "u2", "u3", "u4"]
                .iter()
                .map(|n| f64_of(e, n))
                .collect();
            assert_eq!(u, to_bits(&c.applied_u));
        }
    }

    #[test]
    fn an_independent_decoder_reads_every_field_with_the_schema_from_the_file() {
        let ticks = fixture();
        let (path, counts) = write_fixture("reflect", &ticks);
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let mut seen = [0u64; 3];
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let kind = match m.channel.topic.as_str() {
                topics::FLEET_STATE => 0,
                topics::FLEET_COMMAND => 1,
                topics::FLEET_CYCLE => 2,
                _ => continue,
            };
            // The schema as the file carries it, not as this crate builds it.
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "protobuf");
            let pool = DescriptorPool::decode(schema.data.as_ref()).unwrap();
            let desc = pool.get_message_by_name(&schema.name).unwrap();
            let dm = decode_strict(desc, &m.data).unwrap();
            let tick = &ticks[seen[kind] as usize];
            match kind {
                0 => check_state(&dm, tick),
                1 => check_command(&dm, tick),
                _ => check_cycle(&dm, tick),
            }
            seen[kind] += 1;
        }
        assert_eq!(seen, [TICKS; 3]);
        assert_eq!(
            (counts.states, counts.commands, counts.cycles),
            (TICKS, TICKS, TICKS)
        );
        let entries = u64::from(FLEET) * TICKS - 1;
        assert_eq!(counts.state_entries, entries);
        assert_eq!(counts.command_entries, entries);
        assert_eq!(counts.cycle_entries, entries);
        assert_eq!(
            counts.rejected, 3,
            "one state, one command, one report of vehicle {SICK}"
        );
    }

    #[test]
    fn the_encoding_is_canonical() {
        // prost-reflect's encoder leaves -0.0 out (it compares with 0.0), where protobuf's own
        // encoders write it (they compare the bits), as this one does: +0.0 only here.
        let ticks = fixture_with(0.0);
        let pool = DescriptorPool::decode(descriptor_bytes()).unwrap();
        let mut buf = Vec::new();
        for tick in &ticks {
            let state = pool.get_message_by_name(names::FLEET_STATE).unwrap();
            encode_fleet_state(&mut buf, FLEET, &tick.states);
            let dm = decode_strict(state, &buf).unwrap();
            assert_eq!(
                dm.encode_to_vec(),
                buf,
                "the independent encoder writes the same bytes"
            );
            let command = pool.get_message_by_name(names::FLEET_COMMAND).unwrap();
            encode_fleet_command(&mut buf, FLEET, &tick.commands, tick.applied);
            assert_eq!(decode_strict(command, &buf).unwrap().encode_to_vec(), buf);
            let cycle = pool.get_message_by_name(names::FLEET_CYCLE).unwrap();
            encode_fleet_cycle(&mut buf, FLEET, &tick.cycles);
            assert_eq!(decode_strict(cycle, &buf).unwrap().encode_to_vec(), buf);
        }
    }

    #[test]
    fn the_strict_decode_refuses_an_undeclared_field_or_wire_type() {
        let ticks = fixture();
        let pool = DescriptorPool::decode(descriptor_bytes()).unwrap();
        let desc = pool.get_message_by_name(names::FLEET_STATE).unwrap();
        let mut buf = Vec::new();
        encode_fleet_state(&mut buf, FLEET, &ticks[0].states);
        assert!(decode_strict(desc.clone(), &buf).is_ok());
        // Field 15 is not declared in FleetState.
        let mut undeclared = buf.clone();
        undeclared.extend_from_slice(&[key(15, wire_type::VARINT), 1]);
        assert!(decode_strict(desc.clone(), &undeclared).is_err());
        // Nor in an entry: an entry with only field 7.
        let mut nested = buf.clone();
        nested.extend_from_slice(&[key(4, wire_type::LEN), 2, key(7, wire_type::VARINT), 1]);
        assert!(decode_strict(desc.clone(), &nested).is_err());
        // `t` (a double) sent as a varint.
        let mut wrong_type = buf.clone();
        wrong_type.extend_from_slice(&[key(field::fleet::T, wire_type::VARINT), 1]);
        assert!(decode_strict(desc, &wrong_type).is_err());
    }

    #[test]
    fn the_descriptor_declares_presence_and_packing() {
        let pool = DescriptorPool::decode(descriptor_bytes()).unwrap();
        let cycle = pool.get_message_by_name(names::FLEET_CYCLE).unwrap();
        for name in ["round_trip_us", "wake_jitter_us", "deadline_slack_us"] {
            assert!(cycle.get_field_by_name(name).unwrap().supports_presence());
        }
        assert!(!cycle
            .get_field_by_name("slips")
            .unwrap()
            .supports_presence());
        let command = pool.get_message_by_name("quadsim.Command").unwrap();
        assert!(command
            .get_field_by_name("applied")
            .unwrap()
            .supports_presence());
        let state = pool.get_message_by_name("quadsim.VehicleState").unwrap();
        assert!(state.get_field_by_name("rotor_speeds").unwrap().is_packed());
        assert!(pool.get_message_by_name(names::FLEET_COMMAND).is_some());
    }

    #[test]
    fn the_reader_gives_back_what_was_written() {
        let ticks = fixture();
        let (path, _) = write_fixture("roundtrip", &ticks);
        let mut messages = Vec::new();
        let read = read::visit_fleet(&path, |m| messages.push(m)).unwrap();
        assert!(!read.truncated);
        assert_eq!(read.messages, 3 * TICKS);
        let tracks = read::fleet_tracks(&path, |v| v != 0).unwrap();
        // The JSON reader is not thrown by the protobuf topics.
        let flight = read::read_flight(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert_eq!(flight.counts[topics::FLEET_STATE], TICKS);
        assert_eq!(flight.counts[topics::SCENE_FLEET], 1);

        let mut it = messages.into_iter();
        for tick in &ticks {
            let h = tick.states[0].header;
            let t = super::super::secs(h.sim_time_ns);
            let Some(FleetMessage::State(s)) = it.next() else {
                panic!("a state message")
            };
            let want: Vec<read::StateEntry> = finite(&tick.states)
                .iter()
                .map(|s| read::StateEntry {
                    vehicle: s.header.vehicle,
                    position: s.position,
                    velocity: s.velocity,
                    euler: s.euler,
                    body_rates: s.body_rates,
                    rotor_speeds: s.rotor_speeds,
                })
                .collect();
            assert_eq!(
                (s.seq, s.t.to_bits(), s.vehicles),
                (h.seq, t.to_bits(), FLEET)
            );
            // Bit for bit (PartialEq on f64 would let -0.0 pass for 0.0).
            assert_eq!(format!("{:?}", s.entries), format!("{want:?}"));
            let Some(FleetMessage::Command(c)) = it.next() else {
                panic!("a command message")
            };
            let want: Vec<read::CommandEntry> = finite(&tick.commands)
                .iter()
                .map(|c| read::CommandEntry {
                    vehicle: c.header.vehicle,
                    state_seq: c.state_seq,
                    u: c.u,
                    saturation: c.saturation,
                    lyapunov: c.lyapunov,
                    reference: c.reference,
                    applied: tick.applied,
                })
                .collect();
            assert_eq!(c.seq, tick.commands[0].header.seq);
            assert_eq!(format!("{:?}", c.entries), format!("{want:?}"));
            let Some(FleetMessage::Cycle(r)) = it.next() else {
                panic!("a cycle message")
            };
            let first = &tick.cycles[0];
            let us = |ns: u64| (ns != NO_DURATION).then_some(ns as f64 * 1e-3);
            assert_eq!(
                (r.round_trip_us, r.wake_jitter_us, r.deadline_slack_us),
                (
                    us(first.round_trip_ns),
                    us(first.wake_jitter_ns),
                    us(first.deadline_slack_ns)
                )
            );
            assert_eq!(
                (r.host_stalls, r.loop_misses, r.slips),
                (first.host_stalls, first.loop_misses, first.slips)
            );
            let want: Vec<read::CycleEntry> = finite(&tick.cycles)
                .iter()
                .map(|c| read::CycleEntry {
                    vehicle: c.header.vehicle,
                    on_time: c.outcome == OUTCOME_ON_TIME,
                    applied_u: c.applied_u,
                })
                .collect();
            assert_eq!(format!("{:?}", r.entries), format!("{want:?}"));
        }
        assert!(it.next().is_none());

        assert_eq!(tracks.vehicles, FLEET);
        assert_eq!(
            tracks.tracks.len(),
            FLEET as usize - 1,
            "vehicle 0 not wanted"
        );
        for (&v, track) in &tracks.tracks {
            let ticks_of_v: Vec<u64> = track.iter().map(|p| p.seq).collect();
            let want: Vec<u64> = if v == SICK { vec![0, 2] } else { vec![0, 1, 2] };
            assert_eq!(ticks_of_v, want, "vehicle {v}");
            for p in track {
                let s = ticks[p.seq as usize]
                    .states
                    .iter()
                    .find(|s| s.header.vehicle == v)
                    .unwrap();
                assert_eq!(
                    p.state.position.map(f64::to_bits),
                    s.position.map(f64::to_bits)
                );
                assert_eq!(p.t, super::super::secs(s.header.sim_time_ns));
            }
        }
    }

    #[test]
    fn fleet_channels_are_protobuf_and_only_in_a_fleet_log() {
        let ticks = fixture();
        let (path, _) = write_fixture("channels", &ticks);
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let by_topic = |topic: &str| {
            summary
                .channels
                .values()
                .find(|c| c.topic == topic)
                .unwrap_or_else(|| panic!("{topic}"))
                .clone()
        };
        for (topic, name) in [
            (topics::FLEET_STATE, names::FLEET_STATE),
            (topics::FLEET_COMMAND, names::FLEET_COMMAND),
            (topics::FLEET_CYCLE, names::FLEET_CYCLE),
        ] {
            let c = by_topic(topic);
            assert_eq!(c.message_encoding, "protobuf");
            let schema = c.schema.as_ref().unwrap();
            assert_eq!(
                (schema.name.as_str(), schema.encoding.as_str()),
                (name, "protobuf")
            );
            assert_eq!(schema.data.as_ref(), descriptor_bytes());
        }
        assert_eq!(by_topic(topics::SCENE_FLEET).message_encoding, "json");
        // The one-vehicle topics are protobuf too (vehicle 0's, `crate::proto`); the run
        // description is JSON.
        assert_eq!(by_topic(topics::STATE).message_encoding, "protobuf");
        assert_eq!(by_topic(topics::RUN).message_encoding, "json");

        // A one-vehicle log has none of them, and refuses fleet samples.
        let path = temp("single");
        let mut log = FlightLog::create(&path, &json!({})).unwrap();
        assert!(matches!(
            log.write_fleet_states(&ticks[0].states),
            Err(LogError::NotAFleetLog(topics::FLEET_STATE))
        ));
        assert!(log.write_fleet_scene(&ticks[0].states).is_err());
        let counts = log.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(summary
            .channels
            .values()
            .all(|c| !c.topic.contains("fleet")));
        // The counts of a one-vehicle run report as before.
        let reported = serde_json::to_value(counts).unwrap();
        assert!(reported.get("state_entries").is_none());
    }

    #[test]
    fn a_segment_of_a_fleet_log_keeps_the_fleet_channels() {
        let ticks = fixture();
        let first = temp("segment0");
        let second = temp("segment1");
        let mut log = FlightLog::create_fleet(&first, &json!({}), FLEET).unwrap();
        log.write_fleet_states(&ticks[0].states).unwrap();
        let file = std::fs::File::create(&second).unwrap();
        let mut log = log
            .next_segment(std::io::BufWriter::new(file), &json!({"segment": 1}))
            .unwrap();
        log.write_fleet_states(&ticks[1].states).unwrap();
        let counts = log.finish().unwrap();
        let mut seqs = Vec::new();
        read::visit_fleet(&second, |m| {
            if let FleetMessage::State(s) = m {
                seqs.push(s.seq);
            }
        })
        .unwrap();
        let _ = std::fs::remove_file(&first);
        let _ = std::fs::remove_file(&second);
        assert_eq!(seqs, [1]);
        assert_eq!(counts.states, 2);
    }

    #[test]
    fn the_fleet_scene_has_one_entity_per_vehicle_in_the_world_frame() {
        let ticks = fixture();
        let (path, _) = write_fixture("scene", &ticks);
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let schema: serde_json::Value =
            serde_json::from_str(super::super::schemas::SCENE_UPDATE).unwrap();
        let required = |v: &serde_json::Value| -> Vec<String> {
            v["required"]
                .as_array()
                .unwrap()
                .iter()
                .map(|k| k.as_str().unwrap().to_string())
                .collect()
        };
        let entity_schema = &schema["properties"]["entities"]["items"];
        let mut updates = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            if m.channel.topic != topics::SCENE_FLEET {
                continue;
            }
            updates += 1;
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            for key in required(&schema) {
                assert!(v.get(&key).is_some(), "{key}");
            }
            let entities = v["entities"].as_array().unwrap();
            assert_eq!(entities.len(), FLEET as usize);
            for (e, s) in entities.iter().zip(&ticks[0].states) {
                for key in required(entity_schema) {
                    assert!(e.get(&key).is_some(), "{key}");
                }
                for key in ["cubes", "arrows"] {
                    let p = &entity_schema["properties"][key]["items"];
                    for k in required(p) {
                        assert!(e[key][0].get(&k).is_some(), "{key}.{k}");
                    }
                }
                assert_eq!(e["id"], format!("vehicle/{}", s.header.vehicle));
                assert_eq!(e["frame_id"], "world");
                let p = &e["cubes"][0]["pose"]["position"];
                assert_eq!(p["x"].as_f64().unwrap(), s.position[0]);
                let q = super::super::quaternion(&s.euler);
                assert_eq!(
                    e["arrows"][0]["pose"]["orientation"]["w"].as_f64(),
                    Some(q[3])
                );
            }
        }
        assert_eq!(updates, 1);
    }

    /// A fleet of `n` vehicles at tick `k` as a run would have it: vehicles spread on a grid,
    /// each flying a slow circle of its own phase, with sensor-like noise in every number.
    fn flying_fleet(n: u32, k: u64) -> Tick {
        let t = k as f64 * 1e-3;
        // A small hash of (vehicle, tick, slot) into [-1, 1).
        let noise = |v: u32, slot: u64| {
            let mut x = (u64::from(v) << 40) ^ (k << 8) ^ slot ^ 0x9e37_79b9_7f4a_7c15;
            x ^= x >> 33;
            x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
            x ^= x >> 33;
            (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        };
        let states = (0..n)
            .map(|v| {
                let phase = f64::from(v) * 0.37 + 0.5 * t;
                let (s, c) = phase.sin_cos();
                let grid = [f64::from(v % 32) * 2.0, f64::from(v / 32) * 2.0, 1.5];
                VehicleState {
                    header: Header {
                        vehicle: v,
                        vehicles: n,
                        ..Header::new(k, k * 1_000_000)
                    },
                    position: std::array::from_fn(|i| {
                        grid[i] + [c, s, 0.1 * s][i] + 1e-3 * noise(v, i as u64)
                    }),
                    velocity: std::array::from_fn(|i| {
                        0.5 * [-s, c, 0.1 * c][i] + 1e-2 * noise(v, 3 + i as u64)
                    }),
                    euler: std::array::from_fn(|i| {
                        [0.05 * c, 0.05 * s, phase % std::f64::consts::TAU][i]
                            + 1e-4 * noise(v, 6 + i as u64)
                    }),
                    body_rates: std::array::from_fn(|i| 1e-2 * noise(v, 9 + i as u64)),
                    rotor_speeds: std::array::from_fn(|i| 400.0 + 5.0 * noise(v, 12 + i as u64)),
                }
            })
            .collect();
        let commands = (0..n)
            .map(|v| ActuatorCommand {
                header: Header {
                    vehicle: v,
                    vehicles: n,
                    ..Header::new(k, k * 1_000_000)
                },
                state_seq: k,
                u: std::array::from_fn(|i| {
                    [9.81, 0.0, 0.0, 0.0][i] + 0.05 * noise(v, 20 + i as u64)
                }),
                saturation: u32::from(v % 50 == 0) * saturation::TILT_PHI,
                lyapunov: std::array::from_fn(|i| 1e-3 * (1.0 + noise(v, 24 + i as u64))),
                reference: std::array::from_fn(|i| f64::from(v) * 0.1 + [t, 0.5 * t, 1.5, 0.0][i]),
                ..Default::default()
            })
            .collect();
        let cycles = (0..n)
            .map(|v| CycleReport {
                header: Header {
                    vehicle: v,
                    vehicles: n,
                    ..Header::new(k, k * 1_000_000)
                },
                round_trip_ns: 180_000 + k % 997,
                wake_jitter_ns: 20_000 + k % 113,
                deadline_slack_ns: 700_000 - k % 991,
                outcome: OUTCOME_ON_TIME,
                host_stalls: 2,
                loop_misses: 1,
                slips: 0,
                applied_u: std::array::from_fn(|i| {
                    [9.81, 0.0, 0.0, 0.0][i] + 0.05 * noise(v, 20 + i as u64)
                }),
                ..Default::default()
            })
            .collect();
        Tick {
            states,
            commands,
            applied: Some(true),
            cycles,
        }
    }

    #[test]
    fn the_encoder_allocates_nothing_once_warm() {
        let ticks: Vec<Tick> = (0..4).map(|k| flying_fleet(256, k)).collect();
        let mut buf = Vec::new();
        let encode_all = |buf: &mut Vec<u8>| {
            for t in &ticks {
                encode_fleet_state(buf, 256, &t.states);
                encode_fleet_command(buf, 256, &t.commands, t.applied);
                encode_fleet_cycle(buf, 256, &t.cycles);
            }
        };
        encode_all(&mut buf);
        let before = runtime::alloc::thread_allocations();
        for _ in 0..10 {
            encode_all(&mut buf);
        }
        assert_eq!(runtime::alloc::thread_allocations() - before, 0);
    }

    /// Encode time and size of the fleet messages, and of the whole write into a log, for a
    /// fleet of 1000; the JSON messages of one vehicle for comparison. Prints its figures:
    /// `cargo test --release -p flightlog --lib fleet_figures -- --ignored --nocapture`.
    #[test]
    #[ignore = "prints timings; run on a quiet machine"]
    fn fleet_figures() {
        use std::hint::black_box;
        use std::time::Instant;
        const N: u32 = 1000;
        const DISTINCT: u64 = 50;
        let ticks: Vec<Tick> = (0..DISTINCT).map(|k| flying_fleet(N, k)).collect();
        let n = f64::from(N);
        let mut buf = Vec::new();

        // The encoder alone, warm, best of five rounds.
        let rounds = 2000u64;
        let mut time = |f: &mut dyn FnMut(&Tick, &mut Vec<u8>)| {
            let mut best = f64::INFINITY;
            for _ in 0..5 {
                let start = Instant::now();
                for i in 0..rounds / 5 {
                    f(&ticks[(i % DISTINCT) as usize], &mut buf);
                    black_box(&buf);
                }
                let per = start.elapsed().as_nanos() as f64 / (rounds / 5) as f64 / n;
                best = best.min(per);
            }
            (best, buf.len() as f64 / n)
        };
        let state = time(&mut |t, b| {
            encode_fleet_state(b, N, &t.states);
        });
        let command = time(&mut |t, b| {
            encode_fleet_command(b, N, &t.commands, t.applied);
        });
        let cycle = time(&mut |t, b| {
            encode_fleet_cycle(b, N, &t.cycles);
        });
        println!("encode, N = {N}: ns per vehicle, bytes per vehicle");
        for (name, (ns, bytes)) in [
            ("FleetState", state),
            ("FleetCommand", command),
            ("FleetCycle", cycle),
        ] {
            println!("  {name:<13} {ns:6.1} ns  {bytes:6.1} B");
        }

        // The whole write into a log (zstd chunks as configured), one topic per log.
        let empty = {
            let (sink, size) = Sink::new();
            FlightLog::new_fleet(sink, &json!({}), N)
                .unwrap()
                .finish()
                .unwrap();
            size.get()
        };
        let whole = |name: &str, log_ticks: u64, f: &dyn Fn(&mut FlightLog<Sink>, &Tick)| {
            let (sink, size) = Sink::new();
            let mut log = FlightLog::new_fleet(sink, &json!({}), N).unwrap();
            let mut allocations = 0;
            let start = Instant::now();
            for k in 0..log_ticks {
                let tick = &ticks[(k % DISTINCT) as usize];
                let before = runtime::alloc::thread_allocations();
                f(&mut log, tick);
                allocations += runtime::alloc::thread_allocations() - before;
            }
            log.finish().unwrap();
            let elapsed = start.elapsed().as_nanos() as f64;
            let per = |x: f64| x / (log_ticks as f64 * n);
            println!(
                "  {name:<13} {:6.1} ns  {:6.1} B compressed  {:.2} allocations per message",
                per(elapsed),
                per((size.get() - empty) as f64),
                allocations as f64 / log_ticks as f64
            );
        };
        println!("write into the log (encode, MCAP, zstd), N = {N}:");
        whole("FleetState", 1000, &|log, t| {
            log.write_fleet_states(&t.states).unwrap()
        });
        whole("FleetCommand", 1000, &|log, t| {
            log.write_fleet_commands(&t.commands, t.applied).unwrap()
        });
        whole("FleetCycle", 1000, &|log, t| {
            log.write_fleet_cycles(&t.cycles).unwrap()
        });
        whole("SceneUpdate", 100, &|log, t| {
            log.write_fleet_scene(&t.states).unwrap()
        });

        // The JSON messages of one vehicle, for N vehicles (states also write /tf).
        println!("JSON, one message per vehicle (for comparison):");
        let json_ticks = 50u64;
        for (name, which) in [("state+tf", 0), ("command+err", 1), ("cycle", 2)] {
            let (sink, size) = Sink::new();
            let mut log = FlightLog::new(sink, &json!({})).unwrap();
            let start = Instant::now();
            for k in 0..json_ticks {
                let tick = &ticks[(k % DISTINCT) as usize];
                for v in 0..N as usize {
                    match which {
                        0 => log.write_state(&tick.states[v]).unwrap(),
                        1 => log.write_command(&tick.commands[v], tick.applied).unwrap(),
                        _ => log.write_cycle(&tick.cycles[v]).unwrap(),
                    }
                }
            }
            log.finish().unwrap();
            let elapsed = start.elapsed().as_nanos() as f64;
            let per = |x: f64| x / (json_ticks as f64 * n);
            println!(
                "  {name:<13} {:6.1} ns  {:6.1} B compressed",
                per(elapsed),
                per(size.get() as f64)
            );
        }
        let mut scene = Vec::new();
        let update = super::super::scene::Update {
            deletions: [],
            entities: super::super::scene::Entities(&ticks[0].states),
        };
        serde_json::to_writer(&mut scene, &update).unwrap();
        println!(
            "  SceneUpdate raw JSON {:.0} B per vehicle",
            scene.len() as f64 / n
        );
    }

    /// A file that keeps only its size: the log's own cost, without the disk's.
    struct Sink {
        pos: u64,
        size: std::rc::Rc<std::cell::Cell<u64>>,
    }

    impl Sink {
        fn new() -> (Self, std::rc::Rc<std::cell::Cell<u64>>) {
            let size = std::rc::Rc::new(std::cell::Cell::new(0));
            (
                Self {
                    pos: 0,
                    size: size.clone(),
                },
                size,
            )
        }
    }

    impl std::io::Write for Sink {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.pos += buf.len() as u64;
            self.size.set(self.size.get().max(self.pos));
            Ok(buf.len())
        }

        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl std::io::Seek for Sink {
        fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
            self.pos = match to {
                std::io::SeekFrom::Start(p) => p,
                std::io::SeekFrom::End(d) => self.size.get().saturating_add_signed(d),
                std::io::SeekFrom::Current(d) => self.pos.saturating_add_signed(d),
            };
            Ok(self.pos)
        }
    }
}
