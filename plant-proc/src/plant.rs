//! The plant: actuators, fixed-step RK4 with zero-order hold of the command, the ground, and
//! detection of non-finite numbers.

use crate::dynamics::{inputs_to_forces, rk4, NewtonEuler, RigidState, StepInputs};
use crate::wind::{StateNoise, Wind};
use shared_types::config::{InvalidValue, PlantConfig, VehicleParams};
use shared_types::{saturation, Header, VehicleState};

/// Errors of the plant. A failed step leaves the state as it was.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    #[error(transparent)]
    Invalid(#[from] InvalidValue),
    #[error("command u = {u:?} is not finite; the last good command is kept")]
    CommandNotFinite { u: [f64; 4] },
    #[error("the state became non-finite at tick {tick} ({field}); the step was refused")]
    NonFiniteState { tick: u64, field: &'static str },
    #[error(transparent)]
    SensorRate(#[from] crate::sensors::RateError),
}

/// The simulated vehicle.
#[derive(Debug, Clone)]
pub struct Plant {
    model: NewtonEuler,
    cfg: PlantConfig,
    state: RigidState,
    inputs: StepInputs,
    command: [f64; 4],
    actuator_flags: u32,
    tick: u64,
    max_touchdown_speed: f64,
    wind: Option<Wind>,
    noise: Option<StateNoise>,
}

impl Plant {
    pub fn new(vehicle: &VehicleParams, cfg: &PlantConfig) -> Result<Self, PlantError> {
        vehicle.validate()?;
        cfg.validate()?;
        let state = RigidState {
            position: cfg.initial_position,
            velocity: cfg.initial_velocity,
            euler: cfg.initial_euler,
            body_rates: cfg.initial_body_rates,
            rotor_speeds: cfg.initial_rotor_speeds,
        };
        let wind = (!cfg.wind.is_off()).then(|| Wind::new(&cfg.wind, cfg.dt));
        let inputs = StepInputs {
            disturbance_force: cfg.disturbance_force,
            disturbance_torque: cfg.disturbance_torque,
            wind_velocity: wind.as_ref().map_or([0.0; 3], Wind::velocity),
            ..StepInputs::default()
        };
        Ok(Self {
            model: NewtonEuler::new(vehicle, cfg),
            cfg: cfg.clone(),
            state,
            inputs,
            command: [0.0; 4],
            actuator_flags: 0,
            tick: 0,
            max_touchdown_speed: 0.0,
            wind,
            noise: StateNoise::new(&cfg.state_noise),
        })
    }

    pub fn state(&self) -> &RigidState {
        &self.state
    }

    /// Replaces the state (tests and restarts).
    pub fn set_state(&mut self, state: RigidState) {
        self.state = state;
    }

    pub fn tick(&self) -> u64 {
        self.tick
    }

    pub fn dt(&self) -> f64 {
        self.cfg.dt
    }

    pub fn model(&self) -> &NewtonEuler {
        &self.model
    }

    /// The command held over the next step (ZOH).
    pub fn command(&self) -> &[f64; 4] {
        &self.command
    }

    /// [`saturation::ROTOR_LIMIT`] when the last command was clipped by the actuator limits.
    pub fn actuator_flags(&self) -> u32 {
        self.actuator_flags
    }

    /// Highest vertical speed at which the vehicle met the ground so far, m/s.
    pub fn max_touchdown_speed(&self) -> f64 {
        self.max_touchdown_speed
    }

    /// Sets the command (u1..u4 of eq. (3)) held over the following steps. Rotor forces come
    /// from the inverse mixer, then the actuator limits (if any) clip them.
    pub fn set_command(&mut self, u: &[f64; 4]) -> Result<u32, PlantError> {
        if !u.iter().all(|v| v.is_finite()) {
            return Err(PlantError::CommandNotFinite { u: *u });
        }
        let veh = &self.model.vehicle;
        let b = veh.thrust_coefficient;
        let mut forces = inputs_to_forces(u, veh.yaw_moment_ratio());
        let mut flags = 0;
        for f in forces.iter_mut() {
            let lo = self.cfg.rotor_force_min.unwrap_or(f64::NEG_INFINITY);
            let hi = self.cfg.rotor_force_max.unwrap_or(f64::INFINITY);
            let clipped = f.clamp(lo, hi);
            if clipped != *f {
                flags |= saturation::ROTOR_LIMIT;
                *f = clipped;
            }
        }
        let mut speeds = [0.0; 4];
        for i in 0..4 {
            // F_i = b w_i^2 (errata E8); reversible ideal rotors keep the sign of the force.
            let mut w = (forces[i].abs() / b).sqrt().copysign(forces[i]);
            if let Some(w_max) = self.cfg.rotor_speed_max {
                if w.abs() > w_max {
                    flags |= saturation::ROTOR_LIMIT;
                    w = w_max.copysign(w);
                    forces[i] = b * w * w.abs();
                }
            }
            speeds[i] = w;
        }
        self.inputs.rotor_forces = forces;
        self.inputs.rotor_speed_commands = speeds;
        if self.cfg.motor_time_constant <= 0.0 {
            self.state.rotor_speeds = speeds;
        }
        self.command = *u;
        self.actuator_flags = flags;
        Ok(flags)
    }

    /// Advances one tick of `dt` with the held command (RK4, `substeps` substeps).
    pub fn step(&mut self) -> Result<(), PlantError> {
        let h = self.cfg.dt / f64::from(self.cfg.substeps);
        let mut x = self.state.to_vector();
        for _ in 0..self.cfg.substeps {
            x = rk4(&x, h, |s| self.model.derivative(s, &self.inputs));
        }
        let mut next = RigidState::from_vector(&x);
        if let Some(field) = first_non_finite(&next) {
            return Err(PlantError::NonFiniteState {
                tick: self.tick + 1,
                field,
            });
        }
        if self.cfg.ground && next.position[2] < 0.0 {
            // Touchdown: the ground stops the vehicle (inelastic contact with friction).
            self.max_touchdown_speed = self.max_touchdown_speed.max(-next.velocity[2]);
            next.position[2] = 0.0;
            next.velocity = [0.0; 3];
            next.body_rates = [0.0; 3];
        }
        next.euler[2] = wrap_pi(next.euler[2]);
        self.state = next;
        self.tick += 1;
        if let Some(w) = self.wind.as_mut() {
            w.advance();
            self.inputs.wind_velocity = w.velocity();
        }
        Ok(())
    }

    /// Wind velocity held over the next step, earth frame, m/s (zero without `[plant.wind]`).
    pub fn wind_velocity(&self) -> [f64; 3] {
        self.inputs.wind_velocity
    }

    /// The state the controller is given for tick k = [`Plant::tick`]: [`Plant::sample`] plus the
    /// `[plant.state_noise]` of tick k (a pure function of the seed and k: every call at the same
    /// tick gives the same sample). Equal to [`Plant::sample`] when the noise is off. Log
    /// [`Plant::sample`] (the truth) and control with this.
    pub fn measured_sample(&self) -> VehicleState {
        let mut s = self.sample();
        self.add_state_noise(&mut s);
        s
    }

    /// Adds the `[plant.state_noise]` of tick k = [`Plant::tick`] to `s` (this tick's
    /// [`Plant::sample`]): [`Plant::measured_sample`] in place.
    #[inline]
    pub fn add_state_noise(&self, s: &mut VehicleState) {
        if let Some(n) = &self.noise {
            n.apply(self.tick, s);
        }
    }

    /// The state as a wire sample for tick k = [`Plant::tick`].
    pub fn sample(&self) -> VehicleState {
        let s = &self.state;
        VehicleState {
            header: Header::new(
                self.tick,
                (self.tick as f64 * self.cfg.dt * 1e9).round() as u64,
            ),
            position: s.position,
            velocity: s.velocity,
            euler: s.euler,
            body_rates: s.body_rates,
            rotor_speeds: s.rotor_speeds,
        }
    }
}

/// psi in (-pi, pi] (errata E2).
pub(crate) fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if a > PI || a <= -PI {
        let w = (a + PI).rem_euclid(TAU) - PI;
        if w <= -PI {
            w + TAU
        } else {
            w
        }
    } else {
        a
    }
}

fn first_non_finite(s: &RigidState) -> Option<&'static str> {
    let groups: [(&'static str, &[f64]); 5] = [
        ("position", &s.position),
        ("velocity", &s.velocity),
        ("euler", &s.euler),
        ("body_rates", &s.body_rates),
        ("rotor_speeds", &s.rotor_speeds),
    ];
    groups
        .iter()
        .find(|(_, v)| v.iter().any(|x| !x.is_finite()))
        .map(|(n, _)| *n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hover_plant() -> Plant {
        let cfg = PlantConfig {
            initial_position: [0.5, -0.3, 1.0],
            ..PlantConfig::default()
        };
        Plant::new(&VehicleParams::default(), &cfg).unwrap()
    }

    #[test]
    fn hover_equilibrium_stays_put() {
        let mut p = hover_plant();
        let v = VehicleParams::default();
        p.set_command(&[v.mass * v.gravity, 0.0, 0.0, 0.0]).unwrap();
        let start = *p.state();
        for _ in 0..10_000 {
            p.step().unwrap();
        }
        let s = p.state();
        for i in 0..3 {
            assert!((s.position[i] - start.position[i]).abs() < 1e-12, "{s:?}");
            assert!(s.velocity[i].abs() < 1e-12 && s.euler[i].abs() < 1e-12);
            assert!(s.body_rates[i].abs() < 1e-12);
        }
        // Hover rotor speed: sqrt(m g / (4 b)) = 519.4 rad/s.
        assert!(
            (s.rotor_speeds[0] - 519.40).abs() < 0.01,
            "{:?}",
            s.rotor_speeds
        );
    }

    #[test]
    fn ground_carries_the_vehicle_and_stops_a_fall() {
        let mut p = Plant::new(&VehicleParams::default(), &PlantConfig::default()).unwrap();
        p.set_command(&[0.0; 4]).unwrap();
        for _ in 0..100 {
            p.step().unwrap();
        }
        assert_eq!(p.state().position, [0.0; 3]);
        assert_eq!(p.state().velocity, [0.0; 3]);
        // Dropped from 1 m with no thrust: it meets the ground at about sqrt(2 g h) = 4.43 m/s.
        let mut p = hover_plant();
        p.set_command(&[0.0; 4]).unwrap();
        for _ in 0..1000 {
            p.step().unwrap();
            assert!(p.state().position[2] >= 0.0);
        }
        assert!((p.max_touchdown_speed() - (2.0f64 * 9.81).sqrt()).abs() < 0.02);
    }

    #[test]
    fn non_finite_command_and_state_are_refused() {
        let mut p = hover_plant();
        p.set_command(&[10.0, 0.0, 0.0, 0.0]).unwrap();
        let err = p.set_command(&[f64::NAN, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(matches!(err, PlantError::CommandNotFinite { .. }));
        assert_eq!(p.command()[0], 10.0, "the last good command is kept");
        p.set_command(&[1e308, 1e308, 0.0, 0.0]).unwrap();
        let before = *p.state();
        let err = p.step().unwrap_err();
        assert!(matches!(err, PlantError::NonFiniteState { .. }), "{err}");
        assert_eq!(
            *p.state(),
            before,
            "a refused step leaves the state unchanged"
        );
    }

    #[test]
    fn rotor_limits_clip_and_flag() {
        let cfg = PlantConfig {
            rotor_force_min: Some(0.0),
            rotor_force_max: Some(5.0),
            ..PlantConfig::default()
        };
        let mut p = Plant::new(&VehicleParams::default(), &cfg).unwrap();
        let flags = p.set_command(&[208.8, 10.0, 0.0, 0.0]).unwrap();
        assert_ne!(flags & saturation::ROTOR_LIMIT, 0);
        let b = VehicleParams::default().thrust_coefficient;
        for w in p.state().rotor_speeds {
            assert!(b * w * w <= 5.0 + 1e-9);
        }
    }

    #[test]
    fn bad_plant_settings_are_refused() {
        let cfg = PlantConfig {
            dt: 0.0,
            ..PlantConfig::default()
        };
        let err = Plant::new(&VehicleParams::default(), &cfg).unwrap_err();
        assert!(err.to_string().contains("plant.dt"), "{err}");
        let v = VehicleParams {
            jy: f64::INFINITY,
            ..VehicleParams::default()
        };
        let err = Plant::new(&v, &PlantConfig::default()).unwrap_err();
        assert!(err.to_string().contains("vehicle.jy"), "{err}");
    }
}
