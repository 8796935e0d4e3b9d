//! The scenario file: one TOML file shared by all three processes.
//!
//! Every section and key has a default (the paper's scenario); unknown keys are rejected with the
//! key name and its line and column. [`Scenario::validate`] checks ranges and names the bad field.

mod controller;
mod estimator;
mod faults;
mod fleet;
mod launch;
mod planner;
mod plant;
mod run;
mod sensors;
mod validate;
mod vehicle;

pub use controller::*;
pub use estimator::{ControllerInput, EstimatorConfig};
pub use faults::{ChannelFaults, FaultsConfig};
pub use fleet::*;
pub use launch::{Host, LaunchConfig, ProcessLaunch};
pub use planner::{FrequencyMode, PlannerConfig, PsiMode, StartMode, TakeoffConfig};
pub use plant::*;
pub use run::RunConfig;
pub use sensors::{
    period_ticks, BarometerConfig, BarometerPart, FixConfig, FixSource, ImuConfig, ImuPart,
    MagnetometerConfig, MagnetometerPart, SensorsConfig, STANDARD_GRAVITY,
};
pub use validate::{finite, invalid, non_negative, positive, toml_error_text, InvalidValue};
pub use vehicle::VehicleParams;

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Errors of reading a scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read scenario file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("scenario file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("scenario file {path}: {source}")]
    Invalid { path: PathBuf, source: InvalidValue },
}

/// The whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    pub vehicle: VehicleParams,
    pub plant: PlantConfig,
    pub controller: ControllerConfig,
    pub planner: PlannerConfig,
    pub run: RunConfig,
    pub faults: FaultsConfig,
    pub fleet: FleetConfig,
    /// The vehicle's own sensors (off by default: the controller is given the true state).
    pub sensors: SensorsConfig,
    /// The state estimator and what the controller flies on (off: the true state).
    pub estimator: EstimatorConfig,
    /// How `quadsim run` starts the processes (the launcher's; the processes ignore it).
    pub launch: LaunchConfig,
    /// Directory of the scenario file; relative paths inside it (the scene) resolve against it.
    #[serde(skip)]
    pub base_dir: Option<PathBuf>,
}

impl Scenario {
    /// The paper's scenario (all defaults).
    pub fn paper() -> Self {
        Self::default()
    }

    /// `--estimator`: the controller flies on the estimate of the scenario's sensors.
    pub fn fly_on_estimate(&mut self) -> Result<(), InvalidValue> {
        self.estimator.feed_controller(self.sensors.enabled)
    }

    /// Parses TOML text; `origin` names the source in messages.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_path_buf(),
            message: toml_error_text(text, &e),
        })?;
        scenario.base_dir = origin.parent().map(Path::to_path_buf);
        scenario.validate().map_err(|source| ConfigError::Invalid {
            path: origin.to_path_buf(),
            source,
        })?;
        Ok(scenario)
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Loads `path`, or the paper's scenario when `None`.
    pub fn load_or_paper(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::paper()),
        }
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        self.vehicle.validate()?;
        self.plant.validate()?;
        self.controller.validate()?;
        self.planner.validate()?;
        self.run.validate()?;
        self.faults.validate()?;
        self.fleet.validate()?;
        self.sensors.validate(self.plant.dt)?;
        self.estimator.validate(self.sensors.enabled)?;
        self.launch.validate()?;
        self.validate_fleet_expansion()?;
        for (name, channel) in [
            ("state", &self.faults.state),
            ("command", &self.faults.command),
            ("reference", &self.faults.reference),
        ] {
            if let Some((j, v)) = channel
                .vehicles
                .iter()
                .enumerate()
                .find(|(_, v)| **v >= self.fleet.vehicles)
            {
                return Err(invalid(
                    &format!("faults.{name}.vehicles[{j}]"),
                    v,
                    &format!(
                        "must be a vehicle index below fleet.vehicles = {}",
                        self.fleet.vehicles
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Number of ticks in the run: round(duration / dt).
    pub fn ticks(&self) -> u64 {
        (self.run.duration / self.plant.dt).round() as u64
    }

    /// Simulation time of tick k, ns.
    pub fn tick_time_ns(&self, k: u64) -> u64 {
        (k as f64 * self.plant.dt * 1e9).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ConfigError> {
        Scenario::from_toml_str(text, Path::new("test.toml"))
    }

    #[test]
    fn empty_file_is_the_paper_scenario() {
        let s = parse("").unwrap();
        assert_eq!(s.vehicle, VehicleParams::default());
        assert_eq!(s.ticks(), 40_000);
        assert!((s.vehicle.yaw_moment_ratio() - 0.11).abs() < 1e-12);
    }

    #[test]
    fn unknown_key_is_named_with_its_position() {
        let err = parse("[controller]\nkx1 = 5.0\nkx9 = 1.0\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("kx9"), "{err}");
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn the_health_monitor_settings_refuse_unknown_keys_and_bad_values_by_name() {
        let err = parse("[controller.monitor]\nwindow = 0.05\nfloors = 1.0\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("floors") && err.contains("line 3"), "{err}");
        let err = parse("[controller.monitor]\ntolerance = 0.5\n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("controller.monitor.tolerance") && err.contains(">= 1"),
            "{err}"
        );
        let err = parse("[controller.monitor]\nwindow = 0.0\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("controller.monitor.window"), "{err}");
        let s = parse("[controller.monitor]\nenabled = false\nfloor = 0.5\n").unwrap();
        assert!(!s.controller.monitor.enabled);
        assert_eq!(s.controller.monitor.floor, 0.5);
    }

    #[test]
    fn unknown_section_is_rejected() {
        let err = parse("[controler]\nkx1 = 5.0\n").unwrap_err().to_string();
        assert!(err.contains("controler"), "{err}");
    }

    #[test]
    fn wrong_type_is_rejected() {
        let err = parse("[vehicle]\nmass = \"heavy\"\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 2"), "{err}");
    }

    #[test]
    fn bad_values_name_the_field_and_the_range() {
        for (text, field) in [
            ("[vehicle]\nmass = 0.0\n", "vehicle.mass"),
            ("[vehicle]\njx = -1e-3\n", "vehicle.jx"),
            ("[vehicle]\njz = nan\n", "vehicle.jz"),
            ("[controller]\nkx1 = -5.0\n", "controller.kx1"),
            ("[controller]\nktheta2 = inf\n", "controller.ktheta2"),
            ("[controller]\nk3 = 0.0\n", "controller.k3"),
            ("[plant]\ndt = 0.0\n", "plant.dt"),
            ("[plant]\ndt = -0.001\n", "plant.dt"),
            ("[run]\nduration = -1.0\n", "run.duration"),
            ("[plant.wind]\ndrag = -0.1\n", "plant.wind.drag"),
            (
                "[plant.wind]\nsteady = [3.0, 0.0, 0.0]\n",
                "plant.wind.drag",
            ),
            (
                "[plant.wind]\ndrag = 0.3\ngust_length_scale = [0.0, 1.0, 1.0]\n",
                "plant.wind.gust_length_scale[0]",
            ),
            (
                "[plant.state_noise]\nangle_std = -1.0\n",
                "plant.state_noise.angle_std",
            ),
            (
                "[controller]\ntorque_headroom = 0.5\n",
                "controller.torque_headroom",
            ),
            (
                "[controller]\nintegral_gains = [1.0, -1.0, 0.0]\n",
                "controller.integral_gains[1]",
            ),
            (
                "[controller]\nintegral_zone = 0.0\n",
                "controller.integral_zone",
            ),
            (
                "[planner.takeoff]\nclimb_time = 0.0\n",
                "planner.takeoff.climb_time",
            ),
        ] {
            let err = parse(text).unwrap_err();
            let ConfigError::Invalid { source, .. } = &err else {
                panic!("{text}: {err}")
            };
            assert_eq!(source.field, field, "{text}");
            assert!(err.to_string().contains("must"), "{err}");
        }
    }
}

#[cfg(test)]
mod rotor_range_tests {
    use super::*;

    #[test]
    fn rotor_force_range_combines_force_and_speed_limits() {
        let v = VehicleParams::default();
        let mut p = PlantConfig::default();
        assert_eq!(p.rotor_force_range(&v), (f64::NEG_INFINITY, f64::INFINITY));
        p.rotor_speed_max = Some(700.0);
        assert_eq!(p.rotor_force_range(&v), (-4.9, 4.9));
        p.rotor_force_min = Some(0.0);
        p.rotor_force_max = Some(4.0);
        assert_eq!(p.rotor_force_range(&v), (0.0, 4.0));
    }
}

#[cfg(test)]
mod paper_file_tests {
    use super::*;

    #[test]
    fn scenarios_paper_toml_lists_exactly_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper.toml");
        let mut s = Scenario::load(&path).unwrap();
        s.base_dir = None;
        assert_eq!(s, Scenario::paper());
    }
}
