//! The quadsim reference planner (Section 5 of the paper): a pure library, no IPC, no clock.
//!
//! * [`photogrammetry`]: pixel extents of the frontal and lateral photos to W_f, W_s1, W_s2 and T_t
//!   (with first-order sigmas) and the trees' footprints.
//! * [`reference`](mod@reference): the slalom of eqs. (45)-(46) with analytic derivatives up to
//!   snap, and psi_ref.
//! * [`clearance`]: the path against every tree, with the vehicle radius plus a margin.
//! * [`takeoff`]: a feasible start (`planner.start = "takeoff"`): from the vehicle's initial
//!   state, C4-smooth, into the slalom, checked against the thrust and tilt limits and the trees.
//! * [`Planner`]: all of them from a [`PlannerConfig`] ([`Planner::from_scenario`] for the
//!   take-off, which needs the vehicle's state and limits).
//!
//! Evaluating the reference ([`Slalom::sample`]) is deterministic and allocates nothing.

pub mod clearance;
pub mod node;
pub mod photogrammetry;
pub mod reference;
pub mod takeoff;

pub use clearance::{ClearanceError, ClearanceReport, TreeClearance};
pub use photogrammetry::{Measured, Scene, SceneError, SceneGeometry, Tree};
pub use reference::Slalom;
pub use takeoff::{StartLimits, StartState, Takeoff, TakeoffCheck, TakeoffError};

use shared_types::config::{
    invalid, positive, Allocation, InvalidValue, PlannerConfig, Scenario, StartMode,
};
use shared_types::ReferenceSample;
use std::path::Path;

/// Errors of building a [`Planner`].
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    #[error("planner settings: {0}")]
    Config(#[from] InvalidValue),
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Clearance(#[from] ClearanceError),
    #[error("planner.takeoff: {0}")]
    Takeoff(#[from] TakeoffError),
}

/// Sampling step of [`Takeoff::check`], s.
pub const TAKEOFF_CHECK_STEP: f64 = 1e-3;

/// Loads the scene of `cfg.scene` (a path relative to `base_dir`, or to the working directory
/// without one), or the built-in paper scene when `cfg.scene` is None.
pub fn load_scene(cfg: &PlannerConfig, base_dir: Option<&Path>) -> Result<Scene, SceneError> {
    match &cfg.scene {
        None => Scene::paper(),
        Some(file) => {
            let path = match base_dir {
                Some(dir) => dir.join(file),
                None => Path::new(file).to_path_buf(),
            };
            Scene::load(&path)
        }
    }
}

/// A measured scene, its slalom, and the clearance check that accepted it.
#[derive(Debug, Clone, PartialEq)]
pub struct Planner {
    geometry: SceneGeometry,
    slalom: Slalom,
    clearance: ClearanceReport,
    takeoff: Option<(Takeoff, TakeoffCheck)>,
}

impl Planner {
    /// Loads the scene (see [`load_scene`]), measures it, builds the slalom of eq. (45) and checks
    /// the path over [0, duration] s against every tree with `vehicle_radius` (the arm length l)
    /// plus `cfg.clearance_margin`. Refuses `start = "takeoff"` (it needs the vehicle's state and
    /// limits): use [`Planner::from_scenario`].
    pub fn from_config(
        cfg: &PlannerConfig,
        base_dir: Option<&Path>,
        vehicle_radius: f64,
        duration: f64,
    ) -> Result<Self, PlannerError> {
        cfg.validate()?;
        let scene = load_scene(cfg, base_dir)?;
        Self::from_scene(cfg, &scene, vehicle_radius, duration)
    }

    /// The planner of a whole scenario: [`Planner::from_config`] for `start = "step"` (the paper),
    /// and for `start = "takeoff"` the take-off from the vehicle's initial state
    /// (`plant.initial_position`, `initial_velocity`, `initial_euler[2]`), checked against the
    /// collective thrust the controller may ask for (4 F_hi, less `controller.torque_headroom`
    /// with thrust-priority allocation), `controller.max_tilt_deg` and the trees.
    pub fn from_scenario(scenario: &Scenario) -> Result<Self, PlannerError> {
        let cfg = &scenario.planner;
        let mut step = cfg.clone();
        step.start = StartMode::Step;
        let mut planner = Self::from_config(
            &step,
            scenario.base_dir.as_deref(),
            scenario.vehicle.arm_length,
            scenario.run.duration,
        )?;
        if cfg.start == StartMode::Takeoff {
            let p = &scenario.plant;
            let start = StartState {
                position: p.initial_position,
                velocity: p.initial_velocity,
                psi: p.initial_euler[2],
            };
            let limits = StartLimits {
                mass: scenario.vehicle.mass,
                gravity: scenario.vehicle.gravity,
                max_thrust: max_collective_thrust(scenario),
                max_tilt_deg: scenario.controller.max_tilt_deg,
                required_clearance: planner.clearance.required,
            };
            let takeoff = Takeoff::new(planner.slalom, &cfg.takeoff, &start);
            let check = takeoff.check(&limits, &planner.geometry.trees, TAKEOFF_CHECK_STEP)?;
            planner.takeoff = Some((takeoff, check));
        }
        Ok(planner)
    }

    /// As [`Planner::from_config`], for a scene already loaded.
    pub fn from_scene(
        cfg: &PlannerConfig,
        scene: &Scene,
        vehicle_radius: f64,
        duration: f64,
    ) -> Result<Self, PlannerError> {
        positive("vehicle_radius", vehicle_radius)?;
        positive("duration", duration)?;
        let geometry = scene.measure()?;
        let slalom = Slalom::new(cfg, &geometry)?;
        let clearance = clearance::check(
            &slalom,
            &geometry.trees,
            vehicle_radius,
            cfg.clearance_margin,
            duration,
        )?;
        if cfg.start == StartMode::Takeoff {
            return Err(PlannerError::Config(invalid(
                "planner.start",
                "\"takeoff\"",
                "needs the vehicle's initial state and limits: build the planner with \
                 Planner::from_scenario",
            )));
        }
        Ok(Self {
            geometry,
            slalom,
            clearance,
            takeoff: None,
        })
    }

    pub fn geometry(&self) -> &SceneGeometry {
        &self.geometry
    }

    pub fn slalom(&self) -> &Slalom {
        &self.slalom
    }

    pub fn clearance(&self) -> &ClearanceReport {
        &self.clearance
    }

    /// The take-off and what it needs (None with `start = "step"`).
    pub fn takeoff(&self) -> Option<&Takeoff> {
        self.takeoff.as_ref().map(|(t, _)| t)
    }

    /// The take-off's requirements as checked (None with `start = "step"`).
    pub fn takeoff_check(&self) -> Option<&TakeoffCheck> {
        self.takeoff.as_ref().map(|(_, c)| c)
    }

    /// The reference for tick k: the slalom ([`Slalom::sample`]), or the take-off blended into it
    /// ([`Takeoff::sample`]).
    #[inline]
    pub fn sample(&self, k: u64, dt: f64) -> ReferenceSample {
        match &self.takeoff {
            None => self.slalom.sample(k, dt),
            Some((t, _)) => t.sample(k, dt),
        }
    }

    /// The reference at time t, s.
    pub fn at_time(&self, t: f64) -> ReferenceSample {
        match &self.takeoff {
            None => self.slalom.at_time(t),
            Some((to, _)) => to.at_time(t),
        }
    }
}

/// The highest collective thrust the controller of `scenario` asks for, N: 4 F_hi, or with
/// thrust-priority allocation 4 (F_hi - h (F_hi - F_lo)) (h = `controller.torque_headroom`);
/// infinite without rotor limits.
pub fn max_collective_thrust(scenario: &Scenario) -> f64 {
    let (lo, hi) = scenario.plant.rotor_force_range(&scenario.vehicle);
    if !hi.is_finite() {
        return f64::INFINITY;
    }
    match scenario.controller.allocation {
        Allocation::ThrustPriority if lo.is_finite() => {
            4.0 * (hi - scenario.controller.torque_headroom * (hi - lo))
        }
        _ => 4.0 * hi,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::config::FrequencyMode;

    const ARM_LENGTH: f64 = 0.223;

    /// A fresh directory under the system temp dir (unique per test and process).
    fn temp_dir(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("planner-test-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// The default configuration: the built-in paper scene, eq. (46) f_ref = 1/7.984, a path that
    /// clears the five trees.
    #[test]
    fn default_config_uses_the_builtin_scene() {
        let p = Planner::from_config(&PlannerConfig::default(), None, ARM_LENGTH, 40.0).unwrap();
        assert!((p.geometry().w_f.value - 0.85).abs() < 1e-12);
        assert_eq!(p.geometry().trees.len(), 5);
        assert!((p.slalom().frequency() - 1.0 / 7.984).abs() < 1e-15);
        assert!(p.clearance().min_clearance() > p.clearance().required);
        assert_eq!(p.sample(5, 1e-3), p.slalom().sample(5, 1e-3));
    }

    /// A scene file named relative to the scenario's directory; with A_ref = 0 the straight path
    /// of eq. (45) runs into tree 0 and the planner refuses it.
    #[test]
    fn scene_file_relative_to_base_dir() {
        let dir = temp_dir("relative");
        std::fs::write(
            dir.join("row.toml"),
            photogrammetry::PAPER_SCENE_TOML.replace("# count = 5", "count = 2"),
        )
        .unwrap();
        let cfg = PlannerConfig {
            scene: Some("row.toml".to_string()),
            frequency: FrequencyMode::PaperRounded,
            ..PlannerConfig::default()
        };
        let p = Planner::from_config(&cfg, Some(&dir), ARM_LENGTH, 40.0).unwrap();
        assert_eq!(p.geometry().trees.len(), 2);
        assert_eq!(p.slalom().frequency(), 0.125);
        let straight = PlannerConfig {
            amplitude: 0.0,
            ..cfg.clone()
        };
        let err = Planner::from_config(&straight, Some(&dir), ARM_LENGTH, 40.0).unwrap_err();
        assert!(
            matches!(
                err,
                PlannerError::Clearance(ClearanceError::Collision { tree: 0, .. })
            ),
            "{err}"
        );
        let missing = PlannerConfig {
            scene: Some("nope.toml".to_string()),
            ..cfg
        };
        let err = Planner::from_config(&missing, Some(&dir), ARM_LENGTH, 40.0).unwrap_err();
        assert!(
            matches!(err, PlannerError::Scene(SceneError::Read { .. })),
            "{err}"
        );
        assert!(err.to_string().contains("nope.toml"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_arguments_are_refused() {
        let cfg = PlannerConfig::default();
        let err = Planner::from_config(&cfg, None, -0.2, 40.0).unwrap_err();
        assert!(
            matches!(&err, PlannerError::Config(e) if e.field == "vehicle_radius"),
            "{err}"
        );
        let err = Planner::from_config(&cfg, None, ARM_LENGTH, 0.0).unwrap_err();
        assert!(
            matches!(&err, PlannerError::Config(e) if e.field == "duration"),
            "{err}"
        );
        let bad = PlannerConfig {
            amplitude: -1.0,
            ..PlannerConfig::default()
        };
        let err = Planner::from_config(&bad, None, ARM_LENGTH, 40.0).unwrap_err();
        assert!(
            matches!(&err, PlannerError::Config(e) if e.field == "planner.amplitude"),
            "{err}"
        );
        let empty = PlannerConfig {
            scene: Some(" ".to_string()),
            ..PlannerConfig::default()
        };
        let err = Planner::from_config(&empty, None, ARM_LENGTH, 40.0).unwrap_err();
        assert!(
            matches!(&err, PlannerError::Config(e) if e.field == "planner.scene"),
            "{err}"
        );
    }
}
