//! What the vehicle's own sensors read at one tick (`[sensors]`, docs/SENSORS.md): the plant's
//! sensor models (`plant::sensors`) make them from the true state, the estimator fuses them.
//! Units as in the wire samples: SI, earth frame z up, body frame as the paper's. On the wire
//! they travel as one [`SensorSample`] per vehicle and tick ([`Readings::to_sample`],
//! [`Readings::of_sample`]: the in-process loop goes through the same two, so both runs feed
//! the filter the same numbers).

use crate::wire::{sensor, Header, SensorSample};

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

impl Readings {
    /// The wire sample of these readings, with `header` (tick k of a vehicle) and the motors'
    /// telemetry `rotor_speeds`.
    pub fn to_sample(&self, header: Header, rotor_speeds: [f64; 4]) -> SensorSample {
        let mut s = SensorSample {
            header,
            rotor_speeds,
            ..SensorSample::default()
        };
        if let Some(imu) = self.imu {
            s.present |= sensor::IMU;
            if imu.saturated {
                s.present |= sensor::IMU_SATURATED;
            }
            s.imu_time_ns = imu.t_ns;
            s.gyro = imu.gyro;
            s.accel = imu.accel;
        }
        if let Some(b) = self.barometer {
            s.present |= sensor::BAROMETER;
            s.barometer_time_ns = b.t_ns;
            s.altitude = b.altitude;
        }
        if let Some(m) = self.magnetometer {
            s.present |= sensor::MAGNETOMETER;
            s.magnetometer_time_ns = m.t_ns;
            s.field = m.field;
        }
        if let Some(f) = self.fix {
            s.present |= sensor::FIX;
            s.fix_measured_ns = f.measured_ns;
            s.fix_available_ns = f.available_ns;
            s.fix_position = f.position;
        }
        s
    }

    /// The readings a wire sample holds.
    pub fn of_sample(s: &SensorSample) -> Self {
        let has = |bit: u32| s.present & bit != 0;
        Self {
            imu: has(sensor::IMU).then_some(ImuReading {
                t_ns: s.imu_time_ns,
                gyro: s.gyro,
                accel: s.accel,
                saturated: has(sensor::IMU_SATURATED),
            }),
            barometer: has(sensor::BAROMETER).then_some(BarometerReading {
                t_ns: s.barometer_time_ns,
                altitude: s.altitude,
            }),
            magnetometer: has(sensor::MAGNETOMETER).then_some(MagnetometerReading {
                t_ns: s.magnetometer_time_ns,
                field: s.field,
            }),
            fix: has(sensor::FIX).then_some(FixReading {
                measured_ns: s.fix_measured_ns,
                available_ns: s.fix_available_ns,
                position: s.fix_position,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn readings_survive_the_wire() {
        let full = Readings {
            imu: Some(ImuReading {
                t_ns: 7,
                gyro: [0.1, -0.2, 0.3],
                accel: [0.0, 1.0, 9.81],
                saturated: true,
            }),
            barometer: Some(BarometerReading {
                t_ns: 6,
                altitude: 1.5,
            }),
            magnetometer: Some(MagnetometerReading {
                t_ns: 5,
                field: [20.0, 1.0, -40.0],
            }),
            fix: Some(FixReading {
                measured_ns: 3,
                available_ns: 4,
                position: [1.0, 2.0, 3.0],
            }),
        };
        for r in [full, Readings::default()] {
            let s = r.to_sample(Header::new(9, 9_000_000), [400.0; 4]);
            assert_eq!(s.header.seq, 9);
            assert_eq!(s.rotor_speeds, [400.0; 4]);
            assert_eq!(Readings::of_sample(&s), r);
        }
    }
}
