//! The estimator node of a run: one [`Eskf`] per vehicle, fed each tick with what the
//! vehicle's sensors read, giving the estimated states a controller flies on. Time is the
//! readings' own (simulated); nothing here reads a clock, and nothing allocates after
//! [`EstimatorNode::new`].

use crate::eskf::{Eskf, Fusion, InitialSigma, Noise, Nominal};
use shared_types::config::Scenario;
use shared_types::config::{FixSource, VehicleParams};
use shared_types::mixer::forces_to_inputs;
use shared_types::report::estimator::{Fusions, SensorHealth, SourceHealth, SourceState};
use shared_types::sensors::Readings;
use shared_types::{sensor, EstimateStatus, Header, SensorSample, VehicleState};

/// Errors of building the node.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    #[error("the estimator needs sensors.enabled = true")]
    NoSensors,
    #[error("the estimator was given {given} initial states for a fleet of {vehicles}")]
    Fleet { given: usize, vehicles: usize },
}

/// IMU samples in a row that repeat the one before them bit for bit after which the IMU is
/// taken as stuck (5 ms at 1 kHz). Real MEMS noise never repeats all six axes exactly; an IMU
/// without noise (the `ideal` part) is not watched.
pub const STUCK_REPEATS: u32 = 5;

/// A source whose last reading was gated (or, the IMU, clipped) less than this ago is
/// degraded, ns.
pub const DEGRADED_HOLD_NS: u64 = 1_000_000_000;

/// A source with no reading fused (the IMU: no sample predicted with) for longer than this is
/// lost, ns.
pub const LOST_AFTER_NS: u64 = 500_000_000;

/// Sources of the health watch.
const IMU: usize = 0;
const BAROMETER: usize = 1;
const MAGNETOMETER: usize = 2;
const FIX: usize = 3;

/// What one vehicle's node watches of its sensors.
#[derive(Debug, Clone, Copy)]
struct Watch {
    /// The last IMU sample's six values, bit for bit, and how many samples in a row repeated
    /// the one before.
    imu_bits: Option<[u64; 6]>,
    repeats: u32,
    /// Stuck detection is on (the IMU has noise).
    detect_stuck: bool,
    /// Per source: the last time a reading was taken (fused, or the IMU predicted with), and
    /// the last time one was gated or refused (the IMU: clipped), ns.
    taken_ns: [u64; 4],
    troubled_ns: [Option<u64>; 4],
    fitted: [bool; 4],
    health: SensorHealth,
}

impl Watch {
    fn source(&mut self, i: usize) -> &mut SourceHealth {
        match i {
            IMU => &mut self.health.imu,
            BAROMETER => &mut self.health.barometer,
            MAGNETOMETER => &mut self.health.magnetometer,
            _ => &mut self.health.fix,
        }
    }

    /// The sources' states at `now_ns`, changes counted.
    fn judge(&mut self, now_ns: u64, imu_stuck: bool) {
        for i in [IMU, BAROMETER, MAGNETOMETER, FIX] {
            let state = if !self.fitted[i] {
                SourceState::Absent
            } else if (i == IMU && imu_stuck)
                || now_ns.saturating_sub(self.taken_ns[i]) > LOST_AFTER_NS
            {
                SourceState::Lost
            } else if self.troubled_ns[i]
                .is_some_and(|t| now_ns.saturating_sub(t) < DEGRADED_HOLD_NS)
            {
                SourceState::Degraded
            } else {
                SourceState::Ok
            };
            let h = self.source(i);
            if h.state != state {
                h.state = state;
                h.changed_ns = now_ns;
                match state {
                    SourceState::Ok => h.to_ok += 1,
                    SourceState::Degraded => h.to_degraded += 1,
                    SourceState::Lost => h.to_lost += 1,
                    SourceState::Absent => {}
                }
            }
        }
    }

    /// A reading of source `i` at `now_ns` became `f`.
    fn took(&mut self, i: usize, now_ns: u64, f: Fusion) {
        match f {
            Fusion::Fused { .. } => self.taken_ns[i] = now_ns,
            Fusion::Gated { .. } | Fusion::Refused => self.troubled_ns[i] = Some(now_ns),
        }
    }
}

/// The estimators of a fleet.
#[derive(Debug, Clone)]
pub struct EstimatorNode {
    filters: Vec<Eskf>,
    /// Each vehicle's last gyroscope reading, bias-corrected (its estimated body rates).
    rates: Vec<[f64; 3]>,
    estimates: Vec<VehicleState>,
    earth_field: [f64; 3],
    fusions: Fusions,
    /// Each vehicle's readings of the last tick that were not fused ([`sensor`] bits).
    rejected: Vec<u32>,
    /// Each vehicle's watch of its sensors' health.
    watch: Vec<Watch>,
    /// The vehicle's model a filter coasts on while its IMU is stuck.
    model: RigidBody,
}

/// The vehicle's rigid-body model of eq. (1), driven by the motors' speed telemetry: what a
/// filter predicts with while its IMU is not trusted.
#[derive(Debug, Clone, Copy)]
struct RigidBody {
    mass: f64,
    arm: f64,
    inertia: [f64; 3],
    thrust_coefficient: f64,
    yaw_moment_ratio: f64,
}

impl RigidBody {
    fn of(v: &VehicleParams) -> Self {
        Self {
            mass: v.mass,
            arm: v.arm_length,
            inertia: [v.jx, v.jy, v.jz],
            thrust_coefficient: v.thrust_coefficient,
            yaw_moment_ratio: v.yaw_moment_ratio(),
        }
    }

    /// The body rates `w` after `dt` s under rotor speeds `rotor_speeds` (eq. (1): J w' =
    /// -w x J w + tau, the gyroscopic torque left out) and the specific force, body frame.
    fn step(&self, w: [f64; 3], rotor_speeds: [f64; 4], dt: f64) -> ([f64; 3], [f64; 3]) {
        let forces = rotor_speeds.map(|s| self.thrust_coefficient * s * s.abs());
        let u = forces_to_inputs(&forces, self.yaw_moment_ratio);
        let tau = [self.arm * u[2], self.arm * u[1], u[3]];
        let j = self.inertia;
        let jw = [j[0] * w[0], j[1] * w[1], j[2] * w[2]];
        let cross = [
            w[1] * jw[2] - w[2] * jw[1],
            w[2] * jw[0] - w[0] * jw[2],
            w[0] * jw[1] - w[1] * jw[0],
        ];
        let next = [0, 1, 2].map(|i| w[i] + (tau[i] - cross[i]) / j[i] * dt);
        (next, [0.0, 0.0, u[0] / self.mass])
    }
}

impl EstimatorNode {
    /// The estimators of `scenario`'s fleet, each started at its vehicle's state in
    /// `initial` (its pad: known within `[estimator]`'s initial sigmas).
    pub fn new(scenario: &Scenario, initial: &[VehicleState]) -> Result<Self, EstimatorError> {
        let sensors = &scenario.sensors;
        if !sensors.enabled {
            return Err(EstimatorError::NoSensors);
        }
        let vehicles = scenario.fleet.vehicles as usize;
        if initial.len() != vehicles {
            return Err(EstimatorError::Fleet {
                given: initial.len(),
                vehicles,
            });
        }
        let noise = Noise::from_sensors(sensors, scenario.vehicle.gravity);
        let e = &scenario.estimator;
        let sigma =
            InitialSigma::on_the_pad(sensors, e.initial_position_sigma, e.initial_attitude_sigma);
        let dt = scenario.plant.dt;
        // Positions kept for the late fixes: the fix's latency and a margin.
        let history = sensors.fix.latency_ticks(dt) as usize + 8;
        let filters = initial
            .iter()
            .map(|s| {
                Eskf::new(
                    Nominal::at(s.position, s.velocity, s.euler),
                    sigma,
                    noise,
                    s.header.sim_time_ns,
                    history,
                )
                .with_output_time_constant(e.output_time_constant)
            })
            .collect();
        Ok(Self {
            filters,
            rates: initial.iter().map(|s| s.body_rates).collect(),
            estimates: initial.to_vec(),
            earth_field: sensors.magnetometer.field,
            fusions: Fusions::default(),
            rejected: vec![0; vehicles],
            watch: initial
                .iter()
                .map(|s| {
                    let fitted = [true, true, true, sensors.fix.source != FixSource::None];
                    let mut w = Watch {
                        imu_bits: None,
                        repeats: 0,
                        detect_stuck: noise.gyro_density > 0.0 && noise.accel_density > 0.0,
                        taken_ns: [s.header.sim_time_ns; 4],
                        troubled_ns: [None; 4],
                        fitted,
                        health: SensorHealth::default(),
                    };
                    w.judge(s.header.sim_time_ns, false);
                    w
                })
                .collect(),
            model: RigidBody::of(&scenario.vehicle),
        })
    }

    /// Tick k: each vehicle's filter predicts with its IMU sample and fuses the barometer,
    /// magnetometer and fix readings of the tick; returns the estimated states, each with the
    /// header and rotor speeds of its entry in `states` (the rotor speeds are the motors'
    /// own telemetry, not estimated).
    pub fn step(&mut self, readings: &[Readings], states: &[VehicleState]) -> &[VehicleState] {
        for (i, (r, s)) in readings.iter().zip(states).enumerate() {
            self.update(i, r, s.header, s.rotor_speeds);
        }
        &self.estimates
    }

    /// Tick k from the wire: [`EstimatorNode::step`] with each vehicle's [`SensorSample`]
    /// (its readings, header and rotor speeds), entry i for vehicle i.
    pub fn step_samples(&mut self, samples: &[SensorSample]) -> &[VehicleState] {
        for (i, s) in samples.iter().enumerate() {
            self.update(i, &Readings::of_sample(s), s.header, s.rotor_speeds);
        }
        &self.estimates
    }

    /// Vehicle `i`'s filter takes the readings of a tick; its estimate gets `header` and the
    /// motors' telemetry `rotor_speeds`.
    fn update(&mut self, i: usize, r: &Readings, header: Header, rotor_speeds: [f64; 4]) {
        let f = &mut self.filters[i];
        let w = &mut self.watch[i];
        let now = header.sim_time_ns;
        let mut rejected = 0;
        if let Some(imu) = r.imu {
            let bits = [
                imu.gyro[0],
                imu.gyro[1],
                imu.gyro[2],
                imu.accel[0],
                imu.accel[1],
                imu.accel[2],
            ]
            .map(f64::to_bits);
            w.repeats = if w.detect_stuck && w.imu_bits == Some(bits) {
                w.repeats.saturating_add(1)
            } else {
                0
            };
            w.imu_bits = Some(bits);
            let dt = imu.t_ns.saturating_sub(f.time_ns()) as f64 * 1e-9;
            if w.repeats >= STUCK_REPEATS {
                // Stuck: not trusted. The filter coasts on the vehicle's model, driven by the
                // motors' telemetry from the last rates estimated; those are the rates given.
                if dt > 0.0 {
                    let (next, force) = self.model.step(self.rates[i], rotor_speeds, dt);
                    f.coast(self.rates[i], force, dt, imu.t_ns);
                    self.rates[i] = next;
                }
                w.health.imu_stuck_samples += 1;
                rejected |= sensor::IMU;
            } else {
                if dt > 0.0 {
                    f.predict(imu.gyro, imu.accel, dt, imu.t_ns, imu.saturated);
                }
                let b = f.state().gyro_bias;
                self.rates[i] = [imu.gyro[0] - b.x, imu.gyro[1] - b.y, imu.gyro[2] - b.z];
                self.fusions.imu_saturated += u64::from(imu.saturated);
                w.taken_ns[IMU] = now;
                if imu.saturated {
                    w.troubled_ns[IMU] = Some(now);
                }
            }
            self.fusions.imu_samples += 1;
        }
        if let Some(b) = r.barometer {
            let f = f.fuse_altitude(b.altitude);
            rejected |= rejection(f, sensor::BAROMETER);
            count(&mut self.fusions.altitude, f);
            w.took(BAROMETER, now, f);
        }
        if let Some(m) = r.magnetometer {
            let f = f.fuse_magnetometer(m.field, self.earth_field);
            rejected |= rejection(f, sensor::MAGNETOMETER);
            count(&mut self.fusions.magnetometer, f);
            w.took(MAGNETOMETER, now, f);
        }
        if let Some(p) = r.fix {
            let f = f.fuse_position(p.measured_ns, p.position);
            rejected |= rejection(f, sensor::FIX);
            count(&mut self.fusions.position, f);
            w.took(FIX, now, f);
        }
        w.judge(now, w.repeats >= STUCK_REPEATS);
        self.rejected[i] = rejected;
        // What the controller flies on: the output predictor's state.
        let x = f.output();
        self.estimates[i] = VehicleState {
            header,
            position: x.position.into(),
            velocity: x.velocity.into(),
            euler: x.euler(),
            body_rates: self.rates[i],
            rotor_speeds,
        };
    }

    /// Stamps the estimates of the last tick with their publication time.
    pub fn stamp(&mut self, publish_ns: u64) {
        for e in &mut self.estimates {
            e.header.publish_time_ns = publish_ns;
        }
    }

    /// Marks the estimates of the last tick as the end of the run.
    pub fn mark_end_of_run(&mut self) {
        for e in &mut self.estimates {
            e.header.flags |= shared_types::FLAG_END_OF_RUN;
        }
    }

    /// The estimated states of the last tick.
    pub fn estimates(&self) -> &[VehicleState] {
        &self.estimates
    }

    /// Vehicle `i`'s filter.
    pub fn filter(&self, i: usize) -> &Eskf {
        &self.filters[i]
    }

    /// Vehicle `i`'s account of the last tick for the wire: the standard deviations of its
    /// estimate, its biases and the readings rejected; the header is the estimate's, the
    /// timing fields are the process's to fill.
    pub fn status(&self, i: usize) -> EstimateStatus {
        let f = &self.filters[i];
        let sigma = |at: usize| {
            let b = f.block(at);
            [0, 1, 2].map(|j| b[(j, j)].max(0.0).sqrt())
        };
        let x = f.state();
        EstimateStatus {
            header: self.estimates[i].header,
            position_sigma: sigma(0),
            velocity_sigma: sigma(3),
            attitude_sigma: sigma(6),
            accel_bias: x.accel_bias.into(),
            gyro_bias: x.gyro_bias.into(),
            rejected: self.rejected[i],
            ..EstimateStatus::default()
        }
    }

    /// Vehicle `i`'s readings of the last tick that were not fused ([`sensor`] bits).
    pub fn rejected(&self, i: usize) -> u32 {
        self.rejected[i]
    }

    /// Vehicle `i`'s sensors' health as its filter judges them (after the last tick).
    pub fn health(&self, i: usize) -> &SensorHealth {
        &self.watch[i].health
    }

    /// Whether vehicle `i`'s IMU is taken as stuck (its filter coasting).
    pub fn imu_stuck(&self, i: usize) -> bool {
        self.watch[i].repeats >= STUCK_REPEATS
    }

    /// What became of the readings so far, over the fleet.
    pub fn fusions(&self) -> &Fusions {
        &self.fusions
    }
}

/// `bit` when the reading was not fused.
fn rejection(f: Fusion, bit: u32) -> u32 {
    match f {
        Fusion::Fused { .. } => 0,
        Fusion::Gated { .. } | Fusion::Refused => bit,
    }
}

fn count(c: &mut shared_types::report::estimator::Outcomes, f: Fusion) {
    match f {
        Fusion::Fused { .. } => c.fused += 1,
        Fusion::Gated { .. } => c.gated += 1,
        Fusion::Refused => c.refused += 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::sensors::{FixReading, ImuReading};

    fn scenario() -> Scenario {
        let mut s = Scenario::paper();
        s.sensors.enabled = true;
        s.estimator.enabled = true;
        s
    }

    #[test]
    fn without_sensors_or_with_another_fleet_size_the_node_is_refused() {
        let one = [VehicleState::default()];
        assert_eq!(
            EstimatorNode::new(&Scenario::paper(), &one).unwrap_err(),
            EstimatorError::NoSensors
        );
        assert!(matches!(
            EstimatorNode::new(&scenario(), &[]).unwrap_err(),
            EstimatorError::Fleet { given: 0, .. }
        ));
    }

    /// On a fake clock: exact readings of a vehicle at rest hold the estimate (x and y: the
    /// repeated readings of an IMU with noise are taken as stuck from the 5th on, and the
    /// filter coasts on the model, whose rotors here do not turn), and every reading is
    /// counted by what became of it.
    #[test]
    fn exact_readings_at_rest_hold_the_estimate_and_are_counted() {
        let s = scenario();
        let start = VehicleState {
            position: [1.0, 2.0, 0.0],
            ..VehicleState::default()
        };
        let mut node = EstimatorNode::new(&s, &[start]).unwrap();
        let g = s.vehicle.gravity;
        for k in 1..=200u64 {
            let t_ns = k * 1_000_000;
            let mut state = start;
            state.header.seq = k;
            state.header.sim_time_ns = t_ns;
            let r = Readings {
                imu: Some(ImuReading {
                    t_ns,
                    gyro: [0.0; 3],
                    accel: [0.0, 0.0, g],
                    saturated: false,
                }),
                fix: (k % 100 == 0).then_some(FixReading {
                    measured_ns: t_ns,
                    available_ns: t_ns,
                    position: [1.0, 2.0, 0.0],
                }),
                ..Readings::default()
            };
            let e = node.step(&[r], &[state])[0];
            assert_eq!(e.header.seq, k);
            assert!((e.position[0] - 1.0).abs() < 1e-9 && (e.position[1] - 2.0).abs() < 1e-9);
        }
        let f = node.fusions();
        assert_eq!(f.imu_samples, 200);
        // The scenario's IMU has noise: exact repeats are a stuck IMU, and were caught.
        assert!(node.imu_stuck(0));
        assert_eq!(
            node.health(0).imu_stuck_samples,
            200 - u64::from(STUCK_REPEATS)
        );
        assert_eq!(f.position.fused, 2);
        assert_eq!(f.altitude.fused + f.magnetometer.fused, 0);
    }

    /// On a fake clock: a noisy IMU reads on, then repeats one reading; the repeats are taken
    /// as stuck at the STUCK_REPEATS-th, the IMU goes lost (the filter coasting, the IMU bit
    /// rejected), and back to ok when it reads again. The barometer, gated, goes degraded;
    /// silent for 0.5 s, lost; fused again, degraded, then ok a second later. No fix source:
    /// absent.
    #[test]
    fn stuck_readings_and_gated_or_missing_ones_move_the_health_states() {
        let mut s = scenario();
        s.sensors.fix.source = FixSource::None;
        let start = VehicleState::default();
        let mut node = EstimatorNode::new(&s, &[start]).unwrap();
        assert_eq!(node.health(0).fix.state, SourceState::Absent);
        let g = s.vehicle.gravity;
        let noisy = |k: u64| {
            let w = 1e-3 * ((k * 7919 % 13) as f64 - 6.0);
            ([w, -w, 0.5 * w], [w, w, g + w])
        };
        let mut stuck_at = None;
        let mut held = noisy(0);
        for k in 1..=4000u64 {
            let t_ns = k * 1_000_000;
            let mut state = start;
            state.header.sim_time_ns = t_ns;
            // Stuck from 1 s for 0.1 s.
            let (gyro, accel) = if (1000..1100).contains(&k) {
                held
            } else {
                held = noisy(k);
                held
            };
            let altitude = match k {
                // Gated (100 sigma off) at 2 s, then silent 2.0-2.6 s.
                2000 => Some(10.0),
                2001..=2600 => None,
                _ => (k % 20 == 0).then_some(0.0),
            };
            let r = Readings {
                imu: Some(ImuReading {
                    t_ns,
                    gyro,
                    accel,
                    saturated: false,
                }),
                barometer: altitude
                    .map(|a| shared_types::sensors::BarometerReading { t_ns, altitude: a }),
                ..Readings::default()
            };
            node.step(&[r], &[state]);
            if stuck_at.is_none() && node.imu_stuck(0) {
                stuck_at = Some(k);
                assert_eq!(node.rejected(0) & sensor::IMU, sensor::IMU);
                assert_eq!(node.health(0).imu.state, SourceState::Lost);
            }
            let h = node.health(0);
            match k {
                1100 => assert_eq!(h.imu.state, SourceState::Ok),
                2000 => assert_eq!(h.barometer.state, SourceState::Degraded),
                2600 => assert_eq!(h.barometer.state, SourceState::Lost),
                2620 => assert_eq!(h.barometer.state, SourceState::Degraded),
                3700 => assert_eq!(h.barometer.state, SourceState::Ok),
                _ => {}
            }
        }
        // The reading of tick 999 repeated from 1000 on: the 5th repeat is tick 1004.
        assert_eq!(stuck_at, Some(999 + u64::from(STUCK_REPEATS)));
        let h = node.health(0);
        assert_eq!(h.imu_stuck_samples, 100 - u64::from(STUCK_REPEATS) + 1);
        assert_eq!((h.imu.to_lost, h.imu.to_ok), (1, 1));
        assert_eq!(
            (
                h.barometer.to_degraded,
                h.barometer.to_lost,
                h.barometer.to_ok
            ),
            (2, 1, 1)
        );
        assert_eq!(h.fix.state, SourceState::Absent);
    }
}
