//! `[estimator]`: the state estimator (an error-state EKF fusing `[sensors]`, docs/SENSORS.md)
//! and what the controller flies on. Off by default: the controller is given the true state.

use super::validate::{invalid, positive, InvalidValue};
use serde::{Deserialize, Serialize};

/// What the controller is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerInput {
    /// The plant's state (with `[plant.state_noise]` when set): the paper's set-up.
    #[default]
    Truth,
    /// The estimator's estimate.
    Estimate,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Run the estimator (it needs `sensors.enabled`).
    pub enabled: bool,
    /// What the controller flies on: `truth` or `estimate` (which needs `enabled`).
    pub controller_input: ControllerInput,
    /// How well the vehicle knows its position on the pad at the start (1 sigma), m.
    pub initial_position_sigma: f64,
    /// How well it knows its attitude there (1 sigma), rad.
    pub initial_attitude_sigma: f64,
    /// The estimation metrics count from this time on, s.
    pub metrics_from: f64,
    /// The output predictor's time constant, s (PX4 EKF2's output complementary filter): each
    /// correction of the filter reaches the estimate the controller flies on over this time,
    /// not as a step. 0: the controller is given the filter's state itself.
    pub output_time_constant: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            controller_input: ControllerInput::Truth,
            initial_position_sigma: 0.05,
            initial_attitude_sigma: 0.02,
            metrics_from: 5.0,
            output_time_constant: 0.0,
        }
    }
}

impl EstimatorConfig {
    /// Checks the table; `sensors` tells whether `[sensors]` is enabled.
    pub fn validate(&self, sensors: bool) -> Result<(), InvalidValue> {
        positive(
            "estimator.initial_position_sigma",
            self.initial_position_sigma,
        )?;
        positive(
            "estimator.initial_attitude_sigma",
            self.initial_attitude_sigma,
        )?;
        if !(self.metrics_from.is_finite() && self.metrics_from >= 0.0) {
            return Err(invalid(
                "estimator.metrics_from",
                self.metrics_from,
                "must be a finite number >= 0",
            ));
        }
        if !(self.output_time_constant.is_finite() && self.output_time_constant >= 0.0) {
            return Err(invalid(
                "estimator.output_time_constant",
                self.output_time_constant,
                "must be a finite number >= 0",
            ));
        }
        if self.enabled && !sensors {
            return Err(invalid(
                "estimator.enabled",
                true,
                "needs sensors.enabled = true (the estimator fuses the sensors)",
            ));
        }
        if self.controller_input == ControllerInput::Estimate && !self.enabled {
            return Err(invalid(
                "estimator.controller_input",
                "\"estimate\"",
                "needs estimator.enabled = true",
            ));
        }
        Ok(())
    }

    /// Turns the estimator on and feeds the controller its estimate; `sensors`: whether
    /// `[sensors]` is enabled (the estimator needs them).
    pub fn feed_controller(&mut self, sensors: bool) -> Result<(), InvalidValue> {
        if !sensors {
            return Err(invalid(
                "--estimator",
                true,
                "needs sensors.enabled = true: add [sensors] enabled = true to the scenario, or use scenarios/mocap.toml or scenarios/gnss.toml",
            ));
        }
        self.enabled = true;
        self.controller_input = ControllerInput::Estimate;
        Ok(())
    }

    /// The controller flies on the estimate.
    pub fn feeds_controller(&self) -> bool {
        self.enabled && self.controller_input == ControllerInput::Estimate
    }
}
