//! The plant's failsafe: what the vehicle does when its controller stops answering.
//!
//! Two parts, kept apart from the loop that runs them:
//! * [`Supervisor`], a small state machine fed once per settled deadline (was the command on
//!   time? is the controller's node alive?) that decides who flies: the controller, or the
//!   failsafe law;
//! * [`SafeDescent`], the failsafe law: level attitude, yaw rate to zero, descent at a bounded
//!   vertical speed, motors off once on the ground.
//!
//! Policy: after `trip_after` consecutive cycles without a timely command (default 3), or at once
//! when the controller's node is known dead, the plant flies [`SafeDescent`]. Control is handed
//! back after `hand_back_after` consecutive timely commands (default 10): a restarted controller
//! must first prove it is answering every cycle.

use shared_types::config::VehicleParams;
use shared_types::saturation;

/// Who flies the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The controller's commands are applied.
    Nominal,
    /// The failsafe law flies; `good` timely commands seen in a row since.
    Failsafe { good: u32 },
}

/// Settings of the supervisor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Policy {
    /// Consecutive cycles without a timely command that trip the failsafe.
    pub trip_after: u32,
    /// Consecutive timely commands that hand control back.
    pub hand_back_after: u32,
}

impl Default for Policy {
    fn default() -> Self {
        Self {
            trip_after: 3,
            hand_back_after: 10,
        }
    }
}

/// What changed in a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    None,
    Tripped,
    HandedBack,
}

/// The failsafe state machine.
#[derive(Debug, Clone)]
pub struct Supervisor {
    policy: Policy,
    mode: Mode,
    missed_in_a_row: u32,
    trips: u64,
    hand_backs: u64,
}

impl Supervisor {
    pub fn new(policy: Policy) -> Self {
        Self {
            policy,
            mode: Mode::Nominal,
            missed_in_a_row: 0,
            trips: 0,
            hand_backs: 0,
        }
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn in_failsafe(&self) -> bool {
        matches!(self.mode, Mode::Failsafe { .. })
    }

    /// Failsafe entries and hand-backs so far.
    pub fn trips(&self) -> u64 {
        self.trips
    }

    pub fn hand_backs(&self) -> u64 {
        self.hand_backs
    }

    /// One settled deadline: `timely` when a command for the state came on time;
    /// `controller_dead` when the controller's node is known to be dead.
    pub fn cycle(&mut self, timely: bool, controller_dead: bool) -> Transition {
        if timely && !controller_dead {
            self.missed_in_a_row = 0;
        } else {
            self.missed_in_a_row = self.missed_in_a_row.saturating_add(1);
        }
        match self.mode {
            Mode::Nominal => {
                if controller_dead || self.missed_in_a_row >= self.policy.trip_after {
                    self.mode = Mode::Failsafe { good: 0 };
                    self.trips += 1;
                    return Transition::Tripped;
                }
            }
            Mode::Failsafe { good } => {
                let good = if timely && !controller_dead {
                    good + 1
                } else {
                    0
                };
                if good >= self.policy.hand_back_after {
                    self.mode = Mode::Nominal;
                    self.hand_backs += 1;
                    return Transition::HandedBack;
                }
                self.mode = Mode::Failsafe { good };
            }
        }
        Transition::None
    }
}

/// The failsafe law: level attitude and a bounded descent, motors off on the ground.
#[derive(Debug, Clone)]
pub struct SafeDescent {
    vehicle: VehicleParams,
    /// Descent speed, m/s (the vehicle meets the ground at about this speed).
    pub descent_speed: f64,
    /// Vertical speed loop gain, 1/s.
    pub k_vz: f64,
    /// Attitude loop: natural frequency (rad/s) and damping.
    pub wn: f64,
    pub zeta: f64,
    /// Largest upward acceleration asked beyond gravity, m/s^2.
    pub max_climb_accel: f64,
}

impl SafeDescent {
    pub fn new(vehicle: &VehicleParams) -> Self {
        Self {
            vehicle: vehicle.clone(),
            descent_speed: 0.5,
            k_vz: 4.0,
            wn: 12.0,
            zeta: 0.9,
            max_climb_accel: 5.0,
        }
    }

    /// (u1..u4) of eq. (3) for the state (position z, vertical speed, Euler angles, Euler-angle
    /// rates), and the saturation flags (always [`saturation::FAILSAFE`]).
    pub fn command(&self, z: f64, vz: f64, euler: &[f64; 3], rates: &[f64; 3]) -> ([f64; 4], u32) {
        let v = &self.vehicle;
        let flags = saturation::FAILSAFE;
        if z <= 1e-3 && vz.abs() < 1e-3 {
            return ([0.0; 4], flags);
        }
        // Vertical speed to -descent_speed: a_z = k (v_ref - v_z), thrust along the body axis.
        let a_z = (self.k_vz * (-self.descent_speed - vz)).clamp(-v.gravity, self.max_climb_accel);
        let tilt = (euler[0].cos() * euler[1].cos()).max(0.5);
        let u1 = (v.mass * (v.gravity + a_z) / tilt).max(0.0);
        // Level attitude: second-order PD on phi and theta, yaw rate to zero.
        let (kp, kd) = (self.wn * self.wn, 2.0 * self.zeta * self.wn);
        let u3 = v.jx / v.arm_length * (-kp * euler[0] - kd * rates[0]);
        let u2 = v.jy / v.arm_length * (-kp * euler[1] - kd * rates[1]);
        let u4 = v.jz * (-kd * rates[2]);
        ([u1, u2, u3, u4], flags)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::euler_rates;
    use crate::plant::Plant;
    use shared_types::config::PlantConfig;

    #[test]
    fn three_missed_cycles_trip_the_failsafe() {
        let mut s = Supervisor::new(Policy::default());
        assert_eq!(s.cycle(true, false), Transition::None);
        assert_eq!(s.cycle(false, false), Transition::None);
        assert_eq!(s.cycle(false, false), Transition::None);
        assert_eq!(
            s.cycle(true, false),
            Transition::None,
            "a timely command resets the count"
        );
        assert_eq!(s.cycle(false, false), Transition::None);
        assert_eq!(s.cycle(false, false), Transition::None);
        assert_eq!(s.cycle(false, false), Transition::Tripped);
        assert!(s.in_failsafe());
        assert_eq!(s.trips(), 1);
    }

    #[test]
    fn a_dead_controller_trips_at_once() {
        let mut s = Supervisor::new(Policy::default());
        assert_eq!(s.cycle(true, true), Transition::Tripped);
    }

    #[test]
    fn control_is_handed_back_after_enough_good_commands() {
        let mut s = Supervisor::new(Policy {
            trip_after: 3,
            hand_back_after: 4,
        });
        for _ in 0..3 {
            s.cycle(false, false);
        }
        assert!(s.in_failsafe());
        for _ in 0..3 {
            assert_eq!(s.cycle(true, false), Transition::None);
        }
        assert_eq!(
            s.cycle(false, false),
            Transition::None,
            "a miss restarts the count"
        );
        for _ in 0..3 {
            assert_eq!(s.cycle(true, false), Transition::None);
        }
        assert_eq!(s.cycle(true, false), Transition::HandedBack);
        assert_eq!(s.mode(), Mode::Nominal);
        assert_eq!(s.hand_backs(), 1);
    }

    /// From a tilted, fast, high state the failsafe levels out and lands under 1 m/s.
    #[test]
    fn safe_descent_levels_and_lands_gently() {
        let v = VehicleParams::default();
        let cfg = PlantConfig {
            initial_position: [3.0, 2.0, 1.5],
            initial_velocity: [0.5, 1.6, 0.8],
            initial_euler: [0.8, -0.4, 0.3],
            initial_body_rates: [2.0, -1.0, 0.5],
            ..PlantConfig::default()
        };
        let mut p = Plant::new(&v, &cfg).unwrap();
        let law = SafeDescent::new(&v);
        let mut landed_at = None;
        for k in 0..20_000 {
            let s = *p.state();
            let rates = euler_rates(&s.euler, &s.body_rates);
            let (u, _) = law.command(s.position[2], s.velocity[2], &s.euler, &rates);
            p.set_command(&u).unwrap();
            p.step().unwrap();
            if k > 1500 {
                assert!(p.state().euler[0].abs() < 0.02 && p.state().euler[1].abs() < 0.02);
            }
            if landed_at.is_none() && p.state().position[2] == 0.0 {
                landed_at = Some(k);
            }
        }
        assert!(landed_at.is_some(), "it must land");
        assert!(
            p.max_touchdown_speed() <= 1.0,
            "touchdown at {} m/s",
            p.max_touchdown_speed()
        );
        assert_eq!(p.command(), &[0.0; 4], "motors off on the ground");
    }
}
