//! The estimator's part of a report: what became of the sensors' readings, and how far the
//! estimate was from the truth (`estimator::metrics`, docs/SENSORS.md).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// What became of one kind of measurement.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Outcomes {
    /// Fused into the estimate.
    pub fused: u64,
    /// Refused by the innovation gate (chi-square, 99.99 %).
    pub gated: u64,
    /// Refused otherwise (a fix older than the history kept).
    pub refused: u64,
}

/// What became of the readings, over the fleet.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Fusions {
    /// IMU samples predicted with.
    pub imu_samples: u64,
    /// Of which an axis was at its full-scale range.
    pub imu_saturated: u64,
    pub position: Outcomes,
    pub altitude: Outcomes,
    pub magnetometer: Outcomes,
}

/// The health of one sensor as the estimator judges it (docs/SENSORS.md, "Faults").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SourceState {
    /// Its readings are fused.
    #[default]
    Ok,
    /// It reads, but a reading was gated (or, the IMU, clipped at its range) within the last
    /// second.
    Degraded,
    /// No reading of it fused for the lost time (0.5 s), or (the IMU) its readings repeat
    /// bit for bit: stuck, not trusted.
    Lost,
    /// The vehicle has no such sensor (`sensors.fix.source = "none"`).
    Absent,
}

/// One sensor's health: its state now and how often it changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct SourceHealth {
    pub state: SourceState,
    /// Changes to `degraded`, to `lost`, and back to `ok`.
    pub to_degraded: u64,
    pub to_lost: u64,
    pub to_ok: u64,
    /// Simulation time of the last change, ns (0: none yet).
    pub changed_ns: u64,
}

/// The health of one vehicle's sensors as its estimator judges them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct SensorHealth {
    pub imu: SourceHealth,
    pub barometer: SourceHealth,
    pub magnetometer: SourceHealth,
    pub fix: SourceHealth,
    /// IMU samples found stuck (each a repeat, bit for bit, of the one before it, once the
    /// run of repeats reached the detection count) and predicted over without them.
    pub imu_stuck_samples: u64,
}

/// The estimate against the truth, one vehicle, from `from_s` on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Estimation {
    /// Start of the window, s.
    pub from_s: f64,
    /// Ticks in the window.
    pub rows: u64,
    /// RMS and largest |p_est - p|, m.
    pub position_rms_m: Option<f64>,
    pub position_max_m: Option<f64>,
    /// RMS |v_est - v|, m/s.
    pub velocity_rms_mps: Option<f64>,
    /// RMS and largest attitude error (the angle of the rotation from the estimate to the
    /// truth), degrees.
    pub attitude_rms_deg: Option<f64>,
    pub attitude_max_deg: Option<f64>,
    /// Mean normalised estimation error squared of position, velocity and attitude (3 for a
    /// consistent filter).
    pub nees: Option<[f64; 3]>,
    /// Fraction of the window's ticks where each error was within 3 sigma on every axis.
    pub within_3_sigma: Option<[f64; 3]>,
}

/// `estimator.json`: what the estimator process (estimator-proc) did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Estimator {
    /// The process's counters.
    #[serde(flatten)]
    pub counts: Counts,
    /// What became of the sensors' readings.
    pub fusions: Fusions,
    /// Vehicle 0's sensors as its estimator judged them at the end.
    pub health: SensorHealth,
    /// Vehicles with a source lost at the end (any of IMU, barometer, magnetometer, fix).
    pub vehicles_with_a_source_lost: u64,
    /// `end of run`, `interrupted`, `the plant is gone` or `failed`.
    pub outcome: String,
    /// Why the run failed (null unless `outcome` is `failed`).
    pub failure: Option<String>,
    /// What the loop thread did over the steady part of the run.
    #[serde(flatten)]
    pub steady: super::Steady,
    /// The memory lock in force: `Off`, `All` or `OnFault`.
    pub memory_lock: String,
    /// The estimator's latency histograms.
    pub histograms: Histograms,
}

/// The estimator process's counters. A sensor or estimate sample carries the whole fleet.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Counts {
    /// Sensor samples taken.
    pub sensor_samples: u64,
    /// Sensor samples missing from the sequence (lost: the filter predicted over the gap).
    pub sensor_gaps: u64,
    /// Vehicle entries with a non-finite reading (their readings of that tick dropped).
    pub non_finite_readings: u64,
    /// Estimate samples published (one per sensor sample).
    pub estimates_published: u64,
}

/// The estimator's latency histograms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Histograms {
    /// Sensor sample published (by the plant) to the estimator's taking it.
    pub estimator_wake: super::Latency,
    /// The estimator's compute of a tick, from taking the sensor sample to publishing the
    /// estimate and its status.
    pub estimator_compute: super::Latency,
}
