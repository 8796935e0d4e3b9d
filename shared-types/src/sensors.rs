//! What the vehicle's own sensors read at one tick (`[sensors]`, docs/SENSORS.md): the plant's
//! sensor models (`plant::sensors`) make them from the true state, the estimator fuses them.
//! Units as in the wire samples: SI, earth frame z up, body frame as the paper's.

/// An IMU sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuReading {
    /// Time of measurement, ns of simulated time.
    pub t_ns: u64,
    /// Body rates as measured, rad/s.
    pub gyro: [f64; 3],
    /// Specific force in the body frame as measured, m/s^2 (at rest: (0, 0, +g) level).
    pub accel: [f64; 3],
    /// An axis was at its full-scale range (the reading is clipped there).
    pub saturated: bool,
}

/// A barometer sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BarometerReading {
    pub t_ns: u64,
    /// Altitude above the start, m.
    pub altitude: f64,
}

/// A magnetometer sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MagnetometerReading {
    pub t_ns: u64,
    /// The field in the body frame, uT.
    pub field: [f64; 3],
}

/// A position fix.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FixReading {
    /// Time the position was measured, ns of simulated time.
    pub measured_ns: u64,
    /// Time the fix became available (measured + latency), ns.
    pub available_ns: u64,
    /// Position, earth frame, m.
    pub position: [f64; 3],
}

/// What the sensors give at one tick: each reading that was sampled (or, for the fix, became
/// available) at this tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Readings {
    pub imu: Option<ImuReading>,
    pub barometer: Option<BarometerReading>,
    pub magnetometer: Option<MagnetometerReading>,
    pub fix: Option<FixReading>,
}
