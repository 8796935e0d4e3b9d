//! `[sensors]`: what the vehicle's own sensors measure, as their datasheets give it: an IMU
//! (gyroscope and accelerometer), a barometer, a magnetometer and a position fix (GNSS, motion
//! capture or none). Off by default: the paper's scenario has no sensors and every controller
//! is given the true state.
//!
//! Each sensor's table names the part it models (`part`, a preset); the other keys of the
//! table default to that part's values and override them one by one. The models, their
//! equations and the sources of the presets' figures are in docs/SENSORS.md; the plant's
//! `sensors` module implements them.

use super::validate::{finite_array, invalid, non_negative, positive, InvalidValue};
use serde::{Deserialize, Serialize};

/// The whole `[sensors]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    /// Simulate the sensors (off: none of them exists, whatever the tables below say).
    pub enabled: bool,
    /// Seed of every sensor's noise: a counter-based stream per (seed, vehicle, sensor, axis,
    /// tick), so the same scenario gives the same readings in process and across processes.
    pub seed: u64,
    pub imu: ImuConfig,
    pub barometer: BarometerConfig,
    pub magnetometer: MagnetometerConfig,
    pub fix: FixConfig,
}

impl SensorsConfig {
    /// Checks every sensor against the plant's tick `dt` (each rate must be a whole number of
    /// ticks).
    pub fn validate(&self, dt: f64) -> Result<(), InvalidValue> {
        self.imu.validate(dt)?;
        self.barometer.validate(dt)?;
        self.magnetometer.validate(dt)?;
        self.fix.validate(dt)
    }
}

/// A sensor's sample period in ticks of `dt`, when `rate_hz` gives a whole number of them.
pub fn period_ticks(rate_hz: f64, dt: f64) -> Option<u64> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && dt > 0.0) {
        return None;
    }
    let ticks = 1.0 / (rate_hz * dt);
    let whole = ticks.round();
    ((ticks - whole).abs() < 1e-9 * whole.max(1.0) && whole >= 1.0).then_some(whole as u64)
}

fn check_rate(field: &str, rate_hz: f64, dt: f64) -> Result<(), InvalidValue> {
    positive(field, rate_hz)?;
    if period_ticks(rate_hz, dt).is_none() {
        return Err(invalid(
            field,
            rate_hz,
            &format!(
                "must divide the plant's rate {} Hz (a whole number of ticks of plant.dt)",
                1.0 / dt
            ),
        ));
    }
    Ok(())
}

/// The IMU parts with presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ImuPart {
    /// A consumer MEMS IMU of the TDK InvenSense ICM-42688-P class (the flight controllers'
    /// common part): its datasheet's noise densities, turn-on offsets and full-scale ranges.
    #[default]
    #[serde(rename = "icm-42688")]
    Icm42688,
    /// No noise, no bias, no range: the true body rates and specific force (for tests).
    Ideal,
}

/// `[sensors.imu]`: a 3-axis gyroscope and a 3-axis accelerometer, sampled together (Kalibr's
/// continuous-time model, discretised at the sample rate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "ImuTable")]
pub struct ImuConfig {
    pub part: ImuPart,
    /// Sample rate, Hz (a whole number of plant ticks per sample).
    pub rate_hz: f64,
    /// Gyroscope white noise density sigma_g, rad/s/sqrt(Hz).
    pub gyro_noise_density: f64,
    /// Gyroscope bias random walk sigma_bg, rad/s^2/sqrt(Hz).
    pub gyro_bias_random_walk: f64,
    /// Standard deviation of the gyroscope's bias at power-on, rad/s (drawn per vehicle).
    pub gyro_turn_on_bias: f64,
    /// Gyroscope full-scale range, rad/s: readings beyond it saturate at it.
    pub gyro_range: f64,
    /// Accelerometer white noise density sigma_a, m/s^2/sqrt(Hz).
    pub accel_noise_density: f64,
    /// Accelerometer bias random walk sigma_ba, m/s^3/sqrt(Hz).
    pub accel_bias_random_walk: f64,
    /// Standard deviation of the accelerometer's bias at power-on, m/s^2 (drawn per vehicle).
    pub accel_turn_on_bias: f64,
    /// Accelerometer full-scale range, m/s^2: readings beyond it saturate at it.
    pub accel_range: f64,
    /// A fault: from `stuck[0]` for `stuck[1]` seconds the IMU repeats its last reading
    /// (gyroscope and accelerometer frozen, as a hung driver does; 0: none).
    pub stuck: [f64; 2],
}

impl ImuConfig {
    /// The preset of `part`.
    pub fn of(part: ImuPart) -> Self {
        match part {
            // ICM-42688-P datasheet (DS-000347 rev 1.6): gyroscope rate noise density
            // 2.8 mdps/sqrt(Hz), zero-rate offset +-0.5 dps, full scale +-2000 dps;
            // accelerometer noise 70 ug/sqrt(Hz), zero-g offset +-20 mg, full scale +-16 g.
            // The bias random walks are not datasheet figures: PX4 SITL's simulated IMU's.
            ImuPart::Icm42688 => Self {
                part,
                rate_hz: 1000.0,
                gyro_noise_density: 4.886921905584123e-5, // 2.8 mdps/sqrt(Hz)
                gyro_bias_random_walk: 3.8785e-5,
                gyro_turn_on_bias: 0.008726646259971648, // 0.5 dps
                gyro_range: 34.906585039886586,          // 2000 dps
                accel_noise_density: 6.864655e-4,        // 70 ug/sqrt(Hz)
                accel_bias_random_walk: 6.0e-3,
                accel_turn_on_bias: 0.196133, // 20 mg
                accel_range: 156.9064,        // 16 g
                stuck: [0.0, 0.0],
            },
            ImuPart::Ideal => Self {
                part,
                rate_hz: 1000.0,
                gyro_noise_density: 0.0,
                gyro_bias_random_walk: 0.0,
                gyro_turn_on_bias: 0.0,
                gyro_range: f64::INFINITY,
                accel_noise_density: 0.0,
                accel_bias_random_walk: 0.0,
                accel_turn_on_bias: 0.0,
                accel_range: f64::INFINITY,
                stuck: [0.0, 0.0],
            },
        }
    }

    pub fn validate(&self, dt: f64) -> Result<(), InvalidValue> {
        check_rate("sensors.imu.rate_hz", self.rate_hz, dt)?;
        for (field, v) in [
            ("gyro_noise_density", self.gyro_noise_density),
            ("gyro_bias_random_walk", self.gyro_bias_random_walk),
            ("gyro_turn_on_bias", self.gyro_turn_on_bias),
            ("accel_noise_density", self.accel_noise_density),
            ("accel_bias_random_walk", self.accel_bias_random_walk),
            ("accel_turn_on_bias", self.accel_turn_on_bias),
        ] {
            non_negative(&format!("sensors.imu.{field}"), v)?;
        }
        for (field, v) in [
            ("gyro_range", self.gyro_range),
            ("accel_range", self.accel_range),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(invalid(
                    &format!("sensors.imu.{field}"),
                    v,
                    "must be > 0 (inf: no saturation)",
                ));
            }
        }
        fault_window("sensors.imu.stuck", self.stuck)
    }
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self::of(ImuPart::default())
    }
}

/// Standard gravity g_n, m/s^2 (the unit "g" of the datasheets).
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// The barometer parts with presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum BarometerPart {
    /// A MEMS barometer of the TE MS5611 class, as altitude: its datasheet's resolution at
    /// the highest oversampling, and a slow drift.
    #[default]
    Ms5611,
    /// The true altitude.
    Ideal,
}

/// `[sensors.barometer]`: altitude above the start with white noise and a drifting offset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "BarometerTable")]
pub struct BarometerConfig {
    pub part: BarometerPart,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// White noise of one reading (standard deviation), m.
    pub noise: f64,
    /// Random walk of the offset, m/sqrt(s).
    pub drift: f64,
}

impl BarometerConfig {
    pub fn of(part: BarometerPart) -> Self {
        match part {
            // MS5611-01BA03 datasheet: resolution RMS 0.012 mbar at OSR 4096 (about 0.1 m of
            // altitude near sea level); the drift is an assumption of this model (a few cm
            // per minute), not a datasheet figure.
            BarometerPart::Ms5611 => Self {
                part,
                rate_hz: 50.0,
                noise: 0.1,
                drift: 0.005,
            },
            BarometerPart::Ideal => Self {
                part,
                rate_hz: 50.0,
                noise: 0.0,
                drift: 0.0,
            },
        }
    }

    pub fn validate(&self, dt: f64) -> Result<(), InvalidValue> {
        check_rate("sensors.barometer.rate_hz", self.rate_hz, dt)?;
        non_negative("sensors.barometer.noise", self.noise)?;
        non_negative("sensors.barometer.drift", self.drift)
    }
}

impl Default for BarometerConfig {
    fn default() -> Self {
        Self::of(BarometerPart::default())
    }
}

/// The magnetometer parts with presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum MagnetometerPart {
    /// A 3-axis magnetometer of the iSentek IST8310 class (GNSS masts' common part).
    #[default]
    Ist8310,
    /// The true field in the body frame.
    Ideal,
}

/// `[sensors.magnetometer]`: the earth's field in the body frame, plus a hard-iron offset
/// (what calibration left) and white noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "MagnetometerTable")]
pub struct MagnetometerConfig {
    pub part: MagnetometerPart,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// The earth's field in the earth frame (x, y, z up), uT.
    pub field: [f64; 3],
    /// White noise of one reading per axis (standard deviation), uT.
    pub noise: f64,
    /// Hard-iron offset in the body frame, uT.
    pub hard_iron: [f64; 3],
    /// A fault: an extra field in the earth frame over a window (a power line, a steel
    /// structure).
    pub disturbance: MagneticDisturbance,
}

/// `sensors.magnetometer.disturbance = { start, duration, field }`: from `start` for
/// `duration` seconds the magnetometer reads R^T (m_e + `field`) + b_hi + noise (`field` in
/// the earth frame, uT; duration 0: none).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MagneticDisturbance {
    /// Start, s.
    pub start: f64,
    /// Duration, s (0: no disturbance).
    pub duration: f64,
    /// The extra field, earth frame (x, y, z up), uT.
    pub field: [f64; 3],
}

impl MagneticDisturbance {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        fault_window(
            "sensors.magnetometer.disturbance",
            [self.start, self.duration],
        )?;
        finite_array("sensors.magnetometer.disturbance.field", &self.field)
    }
}

/// A fault's window `[start, duration]` (s): both finite and >= 0; the error names the key
/// (`name.start` / `name.duration`, or `name[0]` / `name[1]` for an array).
fn fault_window(name: &str, window: [f64; 2]) -> Result<(), InvalidValue> {
    let table = name.ends_with("disturbance");
    for (i, (what, v)) in [("start", window[0]), ("duration", window[1])]
        .into_iter()
        .enumerate()
    {
        if !(v.is_finite() && v >= 0.0) {
            let field = if table {
                format!("{name}.{what}")
            } else {
                format!("{name}[{i}]")
            };
            return Err(invalid(
                &field,
                v,
                &format!("the fault's {what} must be a finite number of seconds >= 0"),
            ));
        }
    }
    Ok(())
}

impl MagnetometerConfig {
    pub fn of(part: MagnetometerPart) -> Self {
        // A mid-latitude field: 21 uT horizontal along earth x, 43 uT down (inclination about
        // 64 degrees).
        let field = [21.0, 0.0, -43.0];
        match part {
            // IST8310 datasheet: output noise 0.3 uT (about 3 mG) RMS at 200 Hz; the
            // hard-iron offset is a calibration residual of this model's choosing.
            MagnetometerPart::Ist8310 => Self {
                part,
                rate_hz: 100.0,
                field,
                noise: 0.3,
                hard_iron: [0.5, -0.3, 0.2],
                disturbance: MagneticDisturbance::default(),
            },
            MagnetometerPart::Ideal => Self {
                part,
                rate_hz: 100.0,
                field,
                noise: 0.0,
                hard_iron: [0.0; 3],
                disturbance: MagneticDisturbance::default(),
            },
        }
    }

    pub fn validate(&self, dt: f64) -> Result<(), InvalidValue> {
        check_rate("sensors.magnetometer.rate_hz", self.rate_hz, dt)?;
        finite_array("sensors.magnetometer.field", &self.field)?;
        finite_array("sensors.magnetometer.hard_iron", &self.hard_iron)?;
        if self.field[0].hypot(self.field[1]) <= 0.0 {
            return Err(invalid(
                "sensors.magnetometer.field",
                format!("{:?}", self.field),
                "needs a horizontal component (it gives the heading)",
            ));
        }
        non_negative("sensors.magnetometer.noise", self.noise)?;
        self.disturbance.validate()
    }
}

impl Default for MagnetometerConfig {
    fn default() -> Self {
        Self::of(MagnetometerPart::default())
    }
}

/// Where the position fix comes from; each is also the preset of its table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FixSource {
    /// A multi-band GNSS receiver of the u-blox M9/F9 class without RTK: 10 Hz, metres of
    /// error that wanders slowly, about 0.1 s late.
    #[default]
    Gnss,
    /// An optical motion-capture system (Vicon or OptiTrack class): 200 Hz, sub-millimetre,
    /// a few ms late.
    Mocap,
    /// No position fix: the estimator dead-reckons on the IMU.
    None,
}

/// `[sensors.fix]`: a position fix, earth frame, late by `latency` (its reading carries the
/// time it was measured and the time it became available).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "FixTable")]
pub struct FixConfig {
    pub source: FixSource,
    /// Fix rate, Hz.
    pub rate_hz: f64,
    /// From measurement to availability, s (rounded to whole ticks).
    pub latency: f64,
    /// Standard deviation of the error, horizontal (each of x, y) and vertical, m.
    pub noise: [f64; 2],
    /// Correlation time of the error, s: 0 for white noise; otherwise the error is a
    /// first-order Gauss-Markov process of that time constant and of standard deviation
    /// `noise` (the slow wander of a GNSS solution).
    pub correlation_time: f64,
    /// A fault: no fix is measured from `outage[0]` for `outage[1]` seconds (0: none).
    pub outage: [f64; 2],
}

impl FixConfig {
    pub fn of(source: FixSource) -> Self {
        match source {
            // u-blox NEO-M9N data sheet: horizontal position accuracy 1.5 m CEP (about 1.3 m
            // per axis), navigation rate up to 25 Hz; the vertical error taken as 1.5 times
            // the horizontal and the correlation time as a minute (this model's choice).
            FixSource::Gnss => Self {
                source,
                rate_hz: 10.0,
                latency: 0.1,
                noise: [1.3, 2.0],
                correlation_time: 60.0,
                outage: [0.0, 0.0],
            },
            // Vicon/OptiTrack marker accuracy is sub-millimetre; 5 ms from exposure to the
            // stream is typical of the vendors' figures.
            FixSource::Mocap => Self {
                source,
                rate_hz: 200.0,
                latency: 0.005,
                noise: [0.0005, 0.0005],
                correlation_time: 0.0,
                outage: [0.0, 0.0],
            },
            FixSource::None => Self {
                source,
                rate_hz: 10.0,
                latency: 0.0,
                noise: [0.0, 0.0],
                correlation_time: 0.0,
                outage: [0.0, 0.0],
            },
        }
    }

    pub fn validate(&self, dt: f64) -> Result<(), InvalidValue> {
        check_rate("sensors.fix.rate_hz", self.rate_hz, dt)?;
        non_negative("sensors.fix.latency", self.latency)?;
        if self.latency > 2.0 {
            return Err(invalid(
                "sensors.fix.latency",
                self.latency,
                "must be at most 2 s",
            ));
        }
        non_negative("sensors.fix.noise[0]", self.noise[0])?;
        non_negative("sensors.fix.noise[1]", self.noise[1])?;
        non_negative("sensors.fix.correlation_time", self.correlation_time)?;
        fault_window("sensors.fix.outage", self.outage)
    }

    /// The latency in whole ticks of `dt`.
    pub fn latency_ticks(&self, dt: f64) -> u64 {
        (self.latency / dt).round() as u64
    }
}

impl Default for FixConfig {
    fn default() -> Self {
        Self::of(FixSource::default())
    }
}

/// Defines `$table`, a sensor's table as written (the part `$key` and every other field
/// optional, unknown keys refused), and `From<$table>` for `$config`: the preset of the part,
/// each field given overriding its value.
macro_rules! preset_table {
    ($config:ident, $table:ident, $key:ident: $part:ty, { $($field:ident: $ty:ty),* $(,)? }) => {
        #[derive(Debug, Clone, Default, Deserialize)]
        #[serde(deny_unknown_fields)]
        struct $table {
            #[serde(default)]
            $key: $part,
            $($field: Option<$ty>,)*
        }

        impl From<$table> for $config {
            fn from(t: $table) -> Self {
                let p = Self::of(t.$key);
                Self {
                    $key: t.$key,
                    $($field: t.$field.unwrap_or(p.$field),)*
                }
            }
        }
    };
}

preset_table!(ImuConfig, ImuTable, part: ImuPart, {
    rate_hz: f64,
    gyro_noise_density: f64,
    gyro_bias_random_walk: f64,
    gyro_turn_on_bias: f64,
    gyro_range: f64,
    accel_noise_density: f64,
    accel_bias_random_walk: f64,
    accel_turn_on_bias: f64,
    accel_range: f64,
    stuck: [f64; 2],
});
preset_table!(BarometerConfig, BarometerTable, part: BarometerPart, {
    rate_hz: f64,
    noise: f64,
    drift: f64,
});
preset_table!(MagnetometerConfig, MagnetometerTable, part: MagnetometerPart, {
    rate_hz: f64,
    field: [f64; 3],
    noise: f64,
    hard_iron: [f64; 3],
    disturbance: MagneticDisturbance,
});
preset_table!(FixConfig, FixTable, source: FixSource, {
    rate_hz: f64,
    latency: f64,
    noise: [f64; 2],
    correlation_time: f64,
    outage: [f64; 2],
});

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<SensorsConfig, toml::de::Error> {
        toml::from_str(text)
    }

    #[test]
    fn a_part_gives_the_defaults_and_a_key_overrides_one() {
        let s = parse("enabled = true\n[imu]\npart = \"icm-42688\"\ngyro_range = 10.0\n").unwrap();
        let preset = ImuConfig::of(ImuPart::Icm42688);
        assert_eq!(s.imu.gyro_range, 10.0);
        assert_eq!(s.imu.gyro_noise_density, preset.gyro_noise_density);
        assert_eq!(s.fix, FixConfig::of(FixSource::Gnss));
        let s = parse("[fix]\nsource = \"mocap\"\n").unwrap();
        assert_eq!(s.fix.rate_hz, 200.0);
    }

    #[test]
    fn the_datasheet_units_are_converted_once() {
        let imu = ImuConfig::of(ImuPart::Icm42688);
        assert!((imu.gyro_noise_density - 4.887e-5).abs() < 1e-8);
        assert!((imu.accel_noise_density - 6.865e-4).abs() < 1e-7);
        assert!((imu.accel_range - 156.9).abs() < 0.1);
    }

    #[test]
    fn unknown_keys_and_parts_are_refused_by_name() {
        let e = parse("[imu]\ngyro_nois = 1.0\n").unwrap_err().to_string();
        assert!(e.contains("gyro_nois"), "{e}");
        let e = parse("[fix]\nsource = \"rtk\"\n").unwrap_err().to_string();
        assert!(e.contains("rtk") && e.contains("mocap"), "{e}");
    }

    #[test]
    fn a_serialised_table_reads_back_the_same() {
        let s = SensorsConfig {
            enabled: true,
            seed: 7,
            fix: FixConfig::of(FixSource::Mocap),
            ..Default::default()
        };
        let text = toml::to_string(&s).unwrap();
        assert_eq!(parse(&text).unwrap(), s);
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(serde_json::from_str::<SensorsConfig>(&json).unwrap(), s);
    }

    #[test]
    fn the_fault_keys_parse_and_a_bad_one_is_named() {
        let s = parse(
            "[imu]\nstuck = [15.0, 2.0]\n[magnetometer]\n\
             disturbance = { start = 10.0, duration = 5.0, field = [20.0, 0.0, 0.0] }\n",
        )
        .unwrap();
        assert_eq!(s.imu.stuck, [15.0, 2.0]);
        assert_eq!(s.imu.gyro_range, ImuConfig::default().gyro_range);
        let d = s.magnetometer.disturbance;
        assert_eq!(
            (d.start, d.duration, d.field),
            (10.0, 5.0, [20.0, 0.0, 0.0])
        );
        assert!(s.validate(0.001).is_ok());
        // The table form refuses an unknown key by name and lists the valid ones.
        let e = parse("[magnetometer]\ndisturbance = { start = 1.0, strength = 3.0 }\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("strength") && e.contains("field"), "{e}");
        let e = parse("[magnetometer.disturbance]\nfield = [1.0, 2.0]\n").unwrap_err();
        assert!(e.to_string().contains("3"), "{e}");
        let mut s = SensorsConfig::default();
        s.imu.stuck = [-1.0, 2.0];
        let e = s.validate(0.001).unwrap_err();
        assert_eq!(e.field, "sensors.imu.stuck[0]");
        assert!(e.allowed.contains("start"), "{e}");
        s.imu.stuck = [0.0, 0.0];
        s.magnetometer.disturbance.duration = f64::NAN;
        let e = s.validate(0.001).unwrap_err();
        assert_eq!(e.field, "sensors.magnetometer.disturbance.duration");
        s.magnetometer.disturbance.duration = 1.0;
        s.magnetometer.disturbance.field[2] = f64::INFINITY;
        let e = s.validate(0.001).unwrap_err();
        assert_eq!(e.field, "sensors.magnetometer.disturbance.field[2]");
        s.magnetometer.disturbance.field[2] = 0.0;
        s.fix.outage = [0.0, -5.0];
        assert_eq!(
            s.validate(0.001).unwrap_err().field,
            "sensors.fix.outage[1]"
        );
    }

    #[test]
    fn rates_must_be_whole_ticks() {
        let mut s = SensorsConfig::default();
        assert!(s.validate(0.001).is_ok());
        s.barometer.rate_hz = 300.0;
        let e = s.validate(0.001).unwrap_err();
        assert_eq!(e.field, "sensors.barometer.rate_hz");
        assert_eq!(period_ticks(200.0, 0.001), Some(5));
        assert_eq!(period_ticks(1000.0, 0.001), Some(1));
        assert_eq!(period_ticks(2000.0, 0.001), None);
    }
}
