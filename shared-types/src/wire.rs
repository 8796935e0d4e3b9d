//! Fixed-layout samples. Every field is a plain number or a fixed array of numbers, so a sample is
//! valid shared memory for any process built from the same [`CONTRACT_VERSION`].
//!
//! A fleet of N vehicles travels in batches: every service carries slices of these samples (one
//! iceoryx2 loan per hop per tick), one entry per vehicle, each entry with its own [`Header`]
//! naming its vehicle and the fleet size of its publisher. Samples that are not per vehicle
//! (references, requests) travel as slices of one entry.

use iceoryx2::prelude::ZeroCopySend;

/// Version of the wire layout. Bump on any change to a sample below; peers refuse a mismatch.
pub const CONTRACT_VERSION: u32 = 5;

/// [`Header::flags`]: this is the last sample of the run; the receiver should finish and exit.
pub const FLAG_END_OF_RUN: u32 = 1 << 0;
/// [`Header::flags`]: the sample was produced in lockstep mode.
pub const FLAG_LOCKSTEP: u32 = 1 << 1;

/// The layout of a wire type, for its mirrors in other languages (`quadsim contract` writes the
/// C header and the Python module from these): every field's name, Rust type, offset and size,
/// and the doc comments (units) of the definitions below, which are the one source.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    /// The Rust type's name.
    pub name: &'static str,
    /// The iceoryx2 type name that peers of every language must use.
    pub type_name: &'static str,
    pub doc: &'static [&'static str],
    pub size: usize,
    pub align: usize,
    pub fields: &'static [FieldLayout],
}

/// One field of a [`Layout`].
#[derive(Debug, Clone, Copy)]
pub struct FieldLayout {
    pub name: &'static str,
    /// The Rust type as written (`u64`, `[f64; 3]`, `Header`).
    pub ty: &'static str,
    pub offset: usize,
    pub size: usize,
    pub doc: &'static [&'static str],
}

/// A wire type that knows its [`Layout`].
pub trait Described {
    const LAYOUT: Layout;
}

/// Defines the wire types (`#[repr(C)]`, plain data, an iceoryx2 type name each) and, from the
/// same tokens, their [`Layout`]s: a field added, removed or moved changes both at once.
macro_rules! wire_types {
    ($(
        $(#[doc = $doc:literal])*
        #[type_name($type_name:literal)]
        pub struct $name:ident {
            $( $(#[doc = $field_doc:literal])* pub $field:ident : $ty:ty ),* $(,)?
        }
    )*) => {
        $(
            $(#[doc = $doc])*
            #[repr(C)]
            #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
            #[type_name($type_name)]
            pub struct $name {
                $( $(#[doc = $field_doc])* pub $field: $ty, )*
            }

            impl Described for $name {
                const LAYOUT: Layout = Layout {
                    name: stringify!($name),
                    type_name: $type_name,
                    doc: &[$($doc),*],
                    size: core::mem::size_of::<$name>(),
                    align: core::mem::align_of::<$name>(),
                    fields: &[$(FieldLayout {
                        name: stringify!($field),
                        ty: stringify!($ty),
                        offset: core::mem::offset_of!($name, $field),
                        size: core::mem::size_of::<$ty>(),
                        doc: &[$($field_doc),*],
                    }),*],
                };
            }
        )*

        /// Every wire type's layout, in the order of their definitions.
        pub const LAYOUTS: &[Layout] = &[$(<$name as Described>::LAYOUT),*];
    };
}

wire_types! {
    /// Common header of every sample.
    #[type_name("quadsim::Header")]
    pub struct Header {
        /// Sequence number; for state and reference samples it equals the tick index k.
        pub seq: u64,
        /// Simulation time of the sample, ns (t_k = k * dt).
        pub sim_time_ns: u64,
        /// CLOCK_MONOTONIC at publication, ns (same clock in every process of the machine).
        pub publish_time_ns: u64,
        /// [`CONTRACT_VERSION`] of the publisher.
        pub version: u32,
        /// Bit set of `FLAG_*`.
        pub flags: u32,
        /// Index of the vehicle this entry is for, 0..vehicles (0 for samples of the whole fleet).
        pub vehicle: u32,
        /// Fleet size N of the publisher (peers sized for another N refuse each other).
        pub vehicles: u32,
    }

    /// Vehicle state, published by the plant every tick.
    #[type_name("quadsim::VehicleState")]
    pub struct VehicleState {
        pub header: Header,
        /// p = (x, y, z), earth frame RC, m (z up).
        pub position: [f64; 3],
        /// v = (v_x, v_y, v_z), earth frame, m/s.
        pub velocity: [f64; 3],
        /// alpha = (phi, theta, psi), ZYX (3-2-1) Euler angles, rad.
        pub euler: [f64; 3],
        /// omega = (omega_1, omega_2, omega_3) = (p, q, r), body frame RGamma, rad/s.
        pub body_rates: [f64; 3],
        /// Rotor speeds omega_{p,i} >= 0 of rotors 1..4, rad/s (signed only for reversed ideal rotors).
        pub rotor_speeds: [f64; 4],
    }

    /// Actuator command, published by the controller in answer to one state sample.
    #[type_name("quadsim::ActuatorCommand")]
    pub struct ActuatorCommand {
        pub header: Header,
        /// Sequence number of the [`VehicleState`] this command answers.
        pub state_seq: u64,
        /// CLOCK_MONOTONIC when the controller took that state, ns (lets the plant tell a late
        /// wake-up of the controller from a slow computation).
        pub state_received_ns: u64,
        /// CPU time the controller's thread spent from taking that state to publishing this command,
        /// ns (CLOCK_THREAD_CPUTIME_ID); 0 when not measured. With `header.publish_time_ns -
        /// state_received_ns` it tells a controller that was descheduled (or whose vCPU stalled)
        /// during its compute from code that ran long on the CPU.
        pub compute_cpu_ns: u64,
        /// (u1, u2, u3, u4) of eq. (3): u1 = sum F_i [N], u2 = F3 - F1 [N], u3 = F2 - F4 [N],
        /// u4 = c (F1 - F2 + F3 - F4) [N m].
        pub u: [f64; 4],
        /// Bit set of [`saturation`] flags.
        pub saturation: u32,
        /// Bit set of [`health`] flags: the Lyapunov health monitor's verdict per subsystem.
        pub health: u32,
        /// Lyapunov values V_z, V_x (x and theta), V_y (y and phi), V_psi of the four subsystems.
        pub lyapunov: [f64; 4],
        /// The reference the command was computed for: (x_ref, y_ref, z_ref, psi_ref), echoed for logs.
        pub reference: [f64; 4],
        /// Health monitor ratios (z, x, y, psi): each V over the bound the design predicts from
        /// its value one window earlier (0: V under the monitor's floor, or no monitor).
        pub lyapunov_ratio: [f64; 4],
    }

    /// One reference sample for tick k, published ahead of time by the planner.
    #[type_name("quadsim::ReferenceSample")]
    pub struct ReferenceSample {
        pub header: Header,
        /// p_ref, m.
        pub position: [f64; 3],
        /// dp_ref/dt, m/s.
        pub velocity: [f64; 3],
        /// d2p_ref/dt2, m/s^2.
        pub acceleration: [f64; 3],
        /// d3p_ref/dt3, m/s^3.
        pub jerk: [f64; 3],
        /// d4p_ref/dt4, m/s^4.
        pub snap: [f64; 3],
        /// (psi_ref, psi_ref_dot, psi_ref_ddot), rad, rad/s, rad/s^2.
        pub psi: [f64; 3],
    }

    /// A request to the planner, controller -> planner: publish every tick in [from, horizon).
    #[type_name("quadsim::ReferenceRequest")]
    pub struct ReferenceRequest {
        pub header: Header,
        /// First tick wanted (a controller that joins in flight asks from the current tick; ticks
        /// already published before it subscribed are published again).
        pub from: u64,
        /// First tick index the planner need not publish yet.
        pub horizon: u64,
    }

    /// What happened in one cycle, plant -> recorders, published when the deadline of state k is
    /// settled (off the critical path).
    #[type_name("quadsim::CycleReport")]
    pub struct CycleReport {
        /// seq = k, the state whose deadline was settled; sim time of that state.
        pub header: Header,
        /// State publish -> command received at the plant, ns ([`NO_DURATION`]: none received).
        pub round_trip_ns: u64,
        /// Lateness of the plant's wake-up at the deadline, ns ([`NO_DURATION`] in lockstep).
        pub wake_jitter_ns: u64,
        /// Deadline minus the command's publish time, ns ([`NO_DURATION`]: none on time, lockstep).
        pub deadline_slack_ns: u64,
        /// [`OUTCOME_ON_TIME`] or [`OUTCOME_HELD`].
        pub outcome: u32,
        pub _reserved: u32,
        /// Cumulative counts so far.
        pub host_stalls: u64,
        pub loop_misses: u64,
        pub slips: u64,
        /// The command applied over [t_k, t_k+1) (u1..u4).
        pub applied_u: [f64; 4],
    }

    /// What a vehicle's own sensors read at tick k, plant -> estimator (and recorders), published
    /// every tick before the state when `[sensors]` is enabled (docs/SENSORS.md). A reading that
    /// was not sampled at this tick (or, for the fix, did not become available) has its bit of
    /// `present` clear and zeros.
    #[type_name("quadsim::SensorSample")]
    pub struct SensorSample {
        /// seq = k; sim_time_ns = t_k.
        pub header: Header,
        /// Bit set of [`sensor`] flags: the readings this sample holds.
        pub present: u32,
        pub _reserved: u32,
        /// IMU: time of measurement, ns of simulated time.
        pub imu_time_ns: u64,
        /// Body rates as the gyroscope measures them, rad/s.
        pub gyro: [f64; 3],
        /// Specific force in the body frame as the accelerometer measures it, m/s^2 (at rest,
        /// level: (0, 0, +g)).
        pub accel: [f64; 3],
        /// Barometer: time of measurement, ns.
        pub barometer_time_ns: u64,
        /// Altitude above the start, m.
        pub altitude: f64,
        /// Magnetometer: time of measurement, ns.
        pub magnetometer_time_ns: u64,
        /// The magnetic field in the body frame, uT.
        pub field: [f64; 3],
        /// Position fix: time the position was measured, ns of simulated time.
        pub fix_measured_ns: u64,
        /// Time the fix became available (measured + latency), ns.
        pub fix_available_ns: u64,
        /// Position, earth frame, m.
        pub fix_position: [f64; 3],
        /// The motors' own telemetry (their controllers' speed readings), rad/s, as in
        /// [`VehicleState::rotor_speeds`].
        pub rotor_speeds: [f64; 4],
    }

    /// The estimator's account of tick k, estimator -> plant (its deadline evidence) and
    /// recorders, published right after the estimate (a [`VehicleState`] on the estimate
    /// service): the standard deviations of the estimate, the biases it found and its timing.
    #[type_name("quadsim::EstimateStatus")]
    pub struct EstimateStatus {
        /// seq = k; publish_time_ns: when the estimate of tick k left.
        pub header: Header,
        /// CLOCK_MONOTONIC when the estimator took the sensor sample of tick k, ns.
        pub sensors_received_ns: u64,
        /// CPU time of the estimator's thread from taking that sample to publishing the
        /// estimate, ns (CLOCK_THREAD_CPUTIME_ID; 0 when not measured).
        pub compute_cpu_ns: u64,
        /// Standard deviation of the position error, earth frame, m.
        pub position_sigma: [f64; 3],
        /// Standard deviation of the velocity error, earth frame, m/s.
        pub velocity_sigma: [f64; 3],
        /// Standard deviation of the attitude error (a rotation vector in the body frame), rad.
        pub attitude_sigma: [f64; 3],
        /// Estimated accelerometer bias, body frame, m/s^2.
        pub accel_bias: [f64; 3],
        /// Estimated gyroscope bias, body frame, rad/s.
        pub gyro_bias: [f64; 3],
        /// Bit set of [`sensor`] flags: the readings of this tick the filter rejected (gated on
        /// their innovation, or refused).
        pub rejected: u32,
        pub _reserved: u32,
    }
}

impl Header {
    /// The header of vehicle 0 of a one-vehicle fleet.
    pub fn new(seq: u64, sim_time_ns: u64) -> Self {
        Self {
            seq,
            sim_time_ns,
            publish_time_ns: 0,
            version: CONTRACT_VERSION,
            flags: 0,
            vehicle: 0,
            vehicles: 1,
        }
    }
}

/// Bits of [`ActuatorCommand::saturation`].
pub mod saturation {
    /// u1 was raised to the minimum collective thrust (the law needs u1 > 0).
    pub const THRUST_MIN: u32 = 1 << 0;
    /// s_theta_ref was clipped to the maximum tilt.
    pub const TILT_THETA: u32 = 1 << 1;
    /// s_phi_ref was clipped to the maximum tilt.
    pub const TILT_PHI: u32 = 1 << 2;
    /// A cosine in a denominator was clamped away from zero.
    pub const COSINE_GUARD: u32 = 1 << 3;
    /// At least one rotor force was clipped to the actuator limits (set by the plant or the allocator).
    pub const ROTOR_LIMIT: u32 = 1 << 4;
    /// The command was produced by the plant's failsafe, not by the controller.
    pub const FAILSAFE: u32 = 1 << 5;
}

/// Bits of [`ActuatorCommand::health`]: a subsystem whose Lyapunov function V grew beyond the
/// decay the design predicts (eq. (18): V(t) <= V(t - W) e^(-alpha W)) by more than the monitor's
/// tolerance, while the whole error's V did not decay either (`[controller.monitor]`).
pub mod health {
    /// V_z, altitude, eqs. (14)-(15).
    pub const LYAPUNOV_Z: u32 = 1 << 0;
    /// V_x (x and theta), eqs. (25)-(31).
    pub const LYAPUNOV_X: u32 = 1 << 1;
    /// V_y (y and phi), eqs. (35)-(37).
    pub const LYAPUNOV_Y: u32 = 1 << 2;
    /// V_psi, yaw, eq. (42).
    pub const LYAPUNOV_PSI: u32 = 1 << 3;
    /// The bits in subsystem order (z, x, y, psi), as in [`super::ActuatorCommand::lyapunov`].
    pub const SUBSYSTEMS: [u32; 4] = [LYAPUNOV_Z, LYAPUNOV_X, LYAPUNOV_Y, LYAPUNOV_PSI];
    /// The subsystems' names, in the same order.
    pub const NAMES: [&str; 4] = ["z", "x", "y", "psi"];

    /// The names of the subsystems flagged in `bits`.
    pub fn names(bits: u32) -> impl Iterator<Item = &'static str> {
        SUBSYSTEMS
            .iter()
            .zip(NAMES)
            .filter(move |(b, _)| bits & **b != 0)
            .map(|(_, n)| n)
    }
}

/// Bits of [`SensorSample::present`] and [`EstimateStatus::rejected`].
pub mod sensor {
    /// An IMU sample (gyroscope and accelerometer).
    pub const IMU: u32 = 1 << 0;
    /// A barometer sample.
    pub const BAROMETER: u32 = 1 << 1;
    /// A magnetometer sample.
    pub const MAGNETOMETER: u32 = 1 << 2;
    /// A position fix.
    pub const FIX: u32 = 1 << 3;
    /// [`super::SensorSample::present`] only: an IMU axis was at its full-scale range.
    pub const IMU_SATURATED: u32 = 1 << 4;
}

/// [`CycleReport::outcome`]: the command answering the state was applied on time.
pub const OUTCOME_ON_TIME: u32 = 0;
/// [`CycleReport::outcome`]: no timely command; the plant held the previous one.
pub const OUTCOME_HELD: u32 = 1;
/// Marks an absent duration in a [`CycleReport`].
pub const NO_DURATION: u64 = u64::MAX;

/// True when every number in the slice is finite.
fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

/// Samples that can be checked for non-finite numbers before use.
pub trait Finite {
    /// True when every floating-point field is finite.
    fn is_finite(&self) -> bool;
}

impl Finite for VehicleState {
    fn is_finite(&self) -> bool {
        all_finite(&self.position)
            && all_finite(&self.velocity)
            && all_finite(&self.euler)
            && all_finite(&self.body_rates)
            && all_finite(&self.rotor_speeds)
    }
}

impl Finite for ActuatorCommand {
    fn is_finite(&self) -> bool {
        all_finite(&self.u)
    }
}

impl Finite for CycleReport {
    fn is_finite(&self) -> bool {
        all_finite(&self.applied_u)
    }
}

impl Finite for SensorSample {
    fn is_finite(&self) -> bool {
        all_finite(&self.gyro)
            && all_finite(&self.accel)
            && self.altitude.is_finite()
            && all_finite(&self.field)
            && all_finite(&self.fix_position)
            && all_finite(&self.rotor_speeds)
    }
}

impl Finite for EstimateStatus {
    fn is_finite(&self) -> bool {
        all_finite(&self.position_sigma)
            && all_finite(&self.velocity_sigma)
            && all_finite(&self.attitude_sigma)
            && all_finite(&self.accel_bias)
            && all_finite(&self.gyro_bias)
    }
}

impl Finite for ReferenceSample {
    fn is_finite(&self) -> bool {
        all_finite(&self.position)
            && all_finite(&self.velocity)
            && all_finite(&self.acceleration)
            && all_finite(&self.jerk)
            && all_finite(&self.snap)
            && all_finite(&self.psi)
    }
}

/// Samples that carry a [`Header`] (all of them).
pub trait Stamped {
    fn header(&self) -> &Header;
}

macro_rules! stamped {
    ($($t:ty),*) => {$(
        impl Stamped for $t {
            fn header(&self) -> &Header {
                &self.header
            }
        }
    )*};
}
stamped!(
    VehicleState,
    ActuatorCommand,
    ReferenceSample,
    ReferenceRequest,
    CycleReport,
    SensorSample,
    EstimateStatus
);

// Layout assertions: a change here is a contract change and must bump CONTRACT_VERSION.
const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<Header>() == 40);
    assert!(align_of::<Header>() == 8);
    assert!(size_of::<VehicleState>() == 40 + 16 * 8);
    assert!(size_of::<ActuatorCommand>() == 40 + 24 + 32 + 8 + 32 + 32 + 32);
    assert!(size_of::<ReferenceRequest>() == 56);
    assert!(size_of::<CycleReport>() == 40 + 24 + 8 + 24 + 32);
    assert!(size_of::<ReferenceSample>() == 40 + 18 * 8);
    assert!(size_of::<SensorSample>() == 40 + 8 + 8 + 48 + 16 + 32 + 16 + 24 + 32);
    assert!(size_of::<EstimateStatus>() == 40 + 16 + 15 * 8 + 8);
    assert!(align_of::<VehicleState>() == 8);
    assert!(align_of::<ActuatorCommand>() == 8);
    assert!(align_of::<ReferenceSample>() == 8);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_carries_contract_version() {
        assert_eq!(Header::new(3, 3_000_000).version, CONTRACT_VERSION);
    }

    #[test]
    fn finite_checks_catch_nan_and_inf() {
        let mut s = VehicleState::default();
        assert!(s.is_finite());
        s.euler[1] = f64::NAN;
        assert!(!s.is_finite());
        let mut c = ActuatorCommand::default();
        c.u[3] = f64::INFINITY;
        assert!(!c.is_finite());
        let mut r = ReferenceSample::default();
        r.snap[0] = f64::NEG_INFINITY;
        assert!(!r.is_finite());
    }
}
