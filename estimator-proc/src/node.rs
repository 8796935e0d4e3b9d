//! The estimator node of a run: one [`Eskf`] per vehicle, fed each tick with what the
//! vehicle's sensors read, giving the estimated states a controller flies on. Time is the
//! readings' own (simulated); nothing here reads a clock, and nothing allocates after
//! [`EstimatorNode::new`].

use crate::eskf::{Eskf, Fusion, InitialSigma, Noise, Nominal};
use shared_types::config::Scenario;
use shared_types::report::estimator::Fusions;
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
        if let Some(imu) = r.imu {
            let dt = imu.t_ns.saturating_sub(f.time_ns()) as f64 * 1e-9;
            if dt > 0.0 {
                f.predict(imu.gyro, imu.accel, dt, imu.t_ns, imu.saturated);
            }
            let b = f.state().gyro_bias;
            self.rates[i] = [imu.gyro[0] - b.x, imu.gyro[1] - b.y, imu.gyro[2] - b.z];
            self.fusions.imu_samples += 1;
            self.fusions.imu_saturated += u64::from(imu.saturated);
        }
        let mut rejected = 0;
        if let Some(b) = r.barometer {
            let f = f.fuse_altitude(b.altitude);
            rejected |= rejection(f, sensor::BAROMETER);
            count(&mut self.fusions.altitude, f);
        }
        if let Some(m) = r.magnetometer {
            let f = f.fuse_magnetometer(m.field, self.earth_field);
            rejected |= rejection(f, sensor::MAGNETOMETER);
            count(&mut self.fusions.magnetometer, f);
        }
        if let Some(p) = r.fix {
            let f = f.fuse_position(p.measured_ns, p.position);
            rejected |= rejection(f, sensor::FIX);
            count(&mut self.fusions.position, f);
        }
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

    /// On a fake clock: exact readings of a vehicle at rest hold the estimate, and every
    /// reading is counted by what became of it.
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
        assert_eq!(f.position.fused, 2);
        assert_eq!(f.altitude.fused + f.magnetometer.fused, 0);
    }
}
