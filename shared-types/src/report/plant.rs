//! `plant.json`: what the plant's run did (plant-proc's `report.rs` fills it).

use super::{real, Latency, Steady};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The plant's own fields of `plant.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Plant {
    /// `completed`, `interrupted` or `failed`.
    pub outcome: String,
    /// Why the run failed (null unless `outcome` is `failed`).
    pub failure: Option<String>,
    /// `lockstep` or `real-time`.
    pub mode: String,
    /// Ticks the scenario asked for.
    pub ticks_planned: u64,
    /// Ticks flown.
    pub ticks: u64,
    /// Trajectory rows written (one per vehicle and tick).
    pub rows_written: u64,
    /// A trajectory file was written.
    pub trajectory: bool,
    /// Its name, `trajectory.csv` or `trajectory.parquet` (null: none was written).
    pub trajectory_file: Option<String>,
    /// Rows the trajectory thread dropped (real time, a full ring).
    pub records_dropped: u64,
    /// Times the loop found the trajectory thread's ring full and waited (lockstep).
    pub csv_writer_waits: u64,
    /// States not published on purpose (fault injection).
    pub fault_dropped_states: u64,
    /// Wall time of the loop, s.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub wall_time_s: f64,
    /// Ticks per wall second.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub steps_per_second: f64,
    /// Lateness of the plant's own wake-up that counts as a host stall, µs.
    pub stall_threshold_us: u64,
    /// What a host stall does to the schedule: `slip` or `catch-up`.
    pub late_policy: String,
    /// Host stalls that moved the schedule (policy `slip`).
    pub slips: u64,
    /// Time the schedule moved by over those, ms.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub slipped_ms: f64,
    /// The deadline book: every tick's outcome and each miss's cause.
    pub deadlines: Deadlines,
    /// Time the hypervisor ran something else on our vCPUs during the run (/proc/stat, in
    /// USER_HZ ticks: 10 ms resolution), ms per CPU (`cpu` is all of them): the host's share
    /// of the misses. Null where /proc/stat is not readable.
    pub steal_ms: Option<BTreeMap<String, u64>>,
    /// Deadlines missed, every cause ([`Deadlines::misses`]).
    pub misses: u64,
    /// What the loop thread did over the steady part of the run.
    #[serde(flatten)]
    pub steady: Steady,
    /// The memory lock in force: `Off`, `All` or `OnFault`.
    pub memory_lock: String,
    /// The plant's heap.
    pub heap: Heap,
    /// Fleet size N.
    pub vehicles: u32,
    /// Threads that computed the fleet's ticks (the loop's, and a helper's).
    pub threads: usize,
    /// Fastest touchdown of any vehicle, m/s.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub max_touchdown_speed: f64,
    /// The failsafes of the fleet's vehicles.
    pub failsafe: Failsafe,
    /// Real-time settings that were refused (each also printed as a warning).
    pub rt_warnings: Vec<String>,
    /// Vehicle 0's tracking metrics.
    pub metrics: Tracking,
    /// The fleet's part of the report (null for one vehicle).
    pub fleet: Option<Fleet>,
    /// The plant's latency histograms.
    pub histograms: Histograms,
}

/// The plant's deadline counters (`plant::deadline::Counts`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Deadlines {
    /// Deadlines settled (one per tick after the first).
    pub deadlines: u64,
    /// Commands applied on time.
    pub on_time: u64,
    /// Misses attributed to host stalls of the plant (the clock owner woke late).
    pub host_stalls: u64,
    /// Misses where the controller took the on-time state late.
    pub controller_late_wakes: u64,
    /// Misses where the controller woke on time but was off the CPU during its compute.
    pub controller_descheduled: u64,
    /// Misses of our own loop: the controller woke on time, ran on the CPU, and was late.
    pub loop_misses: u64,
    /// Misses where the estimator (between the plant and the controller) took the on-time
    /// sensor sample late.
    pub estimator_late_wakes: u64,
    /// Misses where the estimator woke on time but was off the CPU during its compute.
    pub estimator_descheduled: u64,
    /// Misses of the estimator's code: everyone woke on time and ran on the CPU, and the
    /// estimator's compute took longer than the controller's.
    pub estimator_loop_misses: u64,
    /// Misses never answered in time to be told apart (no evidence either way).
    pub unanswered: u64,
    /// Misses while the controller's node was dead or gone (a crash, not a lateness).
    pub controller_absent: u64,
    /// Misses whose command was published by the deadline and arrived after it (the link
    /// between the hosts, quadsim-bridge, delivered it late).
    pub link_misses: u64,
    /// Commands that arrived after their deadline (already counted as misses).
    pub late_commands: u64,
    /// Commands refused (non-finite, wrong contract version, unknown state).
    pub rejected_commands: u64,
}

impl Deadlines {
    /// Misses of every cause.
    pub fn misses(&self) -> u64 {
        self.host_stalls
            + self.controller_late_wakes
            + self.controller_descheduled
            + self.loop_misses
            + self.estimator_late_wakes
            + self.estimator_descheduled
            + self.estimator_loop_misses
            + self.unanswered
            + self.controller_absent
            + self.link_misses
    }

    /// Misses whose evidence points away from our code (host stall, late wake, descheduled,
    /// the link between hosts).
    pub fn not_our_code(&self) -> u64 {
        self.host_stalls
            + self.controller_late_wakes
            + self.controller_descheduled
            + self.estimator_late_wakes
            + self.estimator_descheduled
            + self.link_misses
    }

    /// Misses whose evidence indicts our code (the controller's or the estimator's).
    pub fn code_misses(&self) -> u64 {
        self.loop_misses + self.estimator_loop_misses
    }
}

/// The plant's heap, bytes (0s unless the binary counts its allocations).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Heap {
    /// Live heap when the steady part started (null: it never did).
    pub live_steady_start_bytes: Option<i64>,
    /// Live heap at the end.
    pub live_bytes: i64,
}

/// The failsafes of the fleet.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Failsafe {
    /// Trips into the failsafe, summed over the vehicles.
    pub trips: u64,
    /// Hand-backs to the controller, summed over the vehicles.
    pub hand_backs: u64,
    /// Cycles flown by the failsafe law, summed over the vehicles.
    pub cycles: u64,
    /// Vehicle 0 is in its failsafe at the end.
    pub in_failsafe_at_end: bool,
    /// Vehicles whose failsafe tripped at least once.
    pub vehicles_tripped: u32,
    /// Vehicles in their failsafe at the end.
    pub vehicles_in_failsafe_at_end: u32,
    /// Every trip and hand-back, in order.
    pub transitions: Vec<Transition>,
    /// The supervisor's settings.
    pub policy: FailsafePolicy,
}

/// A failsafe transition of one vehicle.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Transition {
    pub vehicle: u32,
    /// The tick of the transition.
    pub tick: u64,
    /// The tick of the vehicle's last timely command.
    pub last_timely_tick: u64,
    /// Entered the failsafe (true) or handed control back (false).
    pub entered: bool,
}

/// The failsafe supervisor's settings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct FailsafePolicy {
    /// Consecutive cycles without a timely command that trip the failsafe.
    pub trip_after: u32,
    /// Consecutive timely commands that hand control back.
    pub hand_back_after: u32,
}

/// The plant's latency histograms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Histograms {
    /// Lateness of the plant's wake-up at each deadline.
    pub plant_wake_jitter: Latency,
    /// State published to its command received.
    pub round_trip: Latency,
    /// Time left to the deadline when the command came.
    pub deadline_slack: Latency,
    /// The plant's compute per tick (settle to the states published).
    pub plant_compute: Latency,
}

/// Tracking metrics of one vehicle (`plant::metrics::Metrics`): settle times, RMS errors,
/// peaks of the command.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Tracking {
    /// Half-width of the settle band, m (rad for psi).
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub band: f64,
    /// Start of the steady window of `rms_steady` and `max_steady`, s.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub steady_from: f64,
    /// Rows (ticks) the metrics saw.
    pub rows: u64,
    /// Per axis: x, y, z (m) and psi (rad).
    pub x: Axis,
    pub y: Axis,
    pub z: Axis,
    pub psi: Axis,
    /// Largest collective thrust u1, N, and the time it was asked, s.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub peak_u1: f64,
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub peak_u1_time: f64,
    /// Largest |phi| and |theta|, rad.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub peak_tilt: f64,
    /// m g, N (to express u1 in weights).
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub weight: f64,
    /// Lowest and highest rotor force asked by the commands (inverse of eq. (3)), N.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub min_rotor_force: f64,
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub max_rotor_force: f64,
    /// Time during which some rotor was asked a negative force, s.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub negative_rotor_time: f64,
    /// The actuators' force box [F_lo, F_hi], N (null where unlimited).
    pub rotor_force_limits: [Option<f64>; 2],
    /// Time during which some commanded rotor force was at or beyond the box, s.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub rotor_saturation_time: f64,
    /// Start of the 3-D position error window, s.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub track_from: f64,
    /// RMS and largest |p - p_ref| over t >= `track_from`, m (null when the run ends before).
    pub position_rms_tracking: Option<f64>,
    pub position_max_tracking: Option<f64>,
    /// Largest |p - p_ref| over the whole run, m.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub position_max: f64,
    /// Smallest distance from (x, y) to a tree footprint over the run, m (null without trees).
    pub min_tree_distance: Option<f64>,
    /// Index of that tree and the time, s.
    pub closest_tree: Option<(u64, f64)>,
    /// Trees beyond the metrics' capacity that were not checked.
    pub trees_ignored: u64,
}

/// Metrics of one tracked signal.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Axis {
    /// First time after which |error| stays inside the band until the end, s (null: never).
    pub settle_time: Option<f64>,
    /// RMS error over the whole run.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub rms: f64,
    /// RMS error over t >= `steady_from` (null when the run ends before).
    pub rms_steady: Option<f64>,
    /// Largest |error| over t >= `steady_from` (null when the run ends before).
    pub max_steady: Option<f64>,
}

/// The fleet's part of `plant.json` (plant-proc's `outcomes::fleet_report`); the table of
/// every vehicle is `outcomes.csv`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Fleet {
    /// Fleet size N.
    pub vehicles: u32,
    /// `fleet.min_separation` of the scenario, m.
    pub min_separation_m: f64,
    /// The closest two vehicles came (null: never measured).
    pub closest_approach: Option<Approach>,
    /// Ticks at which two vehicles were closer than `min_separation_m`.
    pub ticks_below_min_separation: u64,
    /// Ticks the separation was checked at.
    pub separation_ticks_checked: u64,
    /// The vehicle of the smallest 3-D position RMS tracking error, and of the largest.
    pub best: Option<FleetVehicle>,
    pub worst: Option<FleetVehicle>,
    /// The per-vehicle table's file, `outcomes.csv`.
    pub outcomes: String,
}

/// Two vehicles at their closest.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Approach {
    /// Distance between the two vehicles' centres, m.
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub distance: f64,
    /// The two vehicles.
    pub vehicles: (u32, u32),
    /// Simulation time, s.
    pub t: f64,
}

/// One vehicle's row of the outcome table, in short.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FleetVehicle {
    pub vehicle: u32,
    /// `key=value` of every sweep of the fleet for this vehicle, `;`-separated (empty without
    /// a sweep).
    pub variant: String,
    /// Its 3-D position RMS tracking error, m (null when the run ends before `track_from`).
    pub position_rms_m: Option<f64>,
    /// Its failsafe's trips.
    pub failsafe_trips: u64,
}
