//! `[planner]` section: the photogrammetric scene and the slalom reference of eqs. (45)-(46).

use super::{finite, invalid, non_negative, positive, InvalidValue};
use serde::{Deserialize, Serialize};

/// Where f_ref of eq. (46) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FrequencyMode {
    /// f_ref = 1 / (2 (W_s1 + W_s2 + T_t)) from the measured scene (0.12525 cycles/m, errata R1).
    #[default]
    Scene,
    /// The paper's rounded 0.125 cycles/m, as used in eq. (45).
    PaperRounded,
}

/// psi_ref is never defined by the paper (errata R6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PsiMode {
    /// psi_ref = `psi_constant` (default 0).
    #[default]
    Constant,
    /// psi_ref = atan2(y_ref_dot, x_ref_dot), the path tangent.
    PathTangent,
}

/// How the reference begins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum StartMode {
    /// The paper: the slalom of eq. (45) from t = 0, whatever the vehicle's state (a step).
    #[default]
    Step,
    /// A feasible start: from the vehicle's initial state (brake, climb to `altitude`), blended
    /// smoothly (C4: up to snap) into the slalom, which it equals from blend_start + blend_time on.
    Takeoff,
}

/// `[planner.takeoff]`: timing of the take-off and of the blend into the slalom (start = "takeoff").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TakeoffConfig {
    /// The reference stays at the initial position this long (rotor spin-up), s.
    pub hold_time: f64,
    /// Duration of the climb from the initial altitude to `planner.altitude`, s.
    pub climb_time: f64,
    /// An initial velocity is brought to zero over this time, s.
    pub brake_time: f64,
    /// Start of the blend into the slalom, s from t = 0.
    pub blend_start: f64,
    /// Duration of the blend, s: the reference is the slalom from blend_start + blend_time on.
    pub blend_time: f64,
}

impl Default for TakeoffConfig {
    fn default() -> Self {
        Self {
            hold_time: 0.0,
            climb_time: 2.0,
            brake_time: 1.0,
            blend_start: 1.0,
            blend_time: 3.5,
        }
    }
}

impl TakeoffConfig {
    /// Time from which the reference is the slalom itself, s.
    pub fn end(&self) -> f64 {
        self.blend_start + self.blend_time
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        non_negative("planner.takeoff.hold_time", self.hold_time)?;
        positive("planner.takeoff.climb_time", self.climb_time)?;
        positive("planner.takeoff.brake_time", self.brake_time)?;
        non_negative("planner.takeoff.blend_start", self.blend_start)?;
        positive("planner.takeoff.blend_time", self.blend_time)?;
        if self.end() > 600.0 {
            return Err(invalid(
                "planner.takeoff.blend_time",
                self.blend_time,
                "blend_start + blend_time must be at most 600 s",
            ));
        }
        Ok(())
    }
}

/// The planner's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Scene file (photogrammetric measurements of the trees), relative to the scenario file.
    /// None: the paper's scene, built in.
    pub scene: Option<String>,
    /// f_ref of eq. (46).
    pub frequency: FrequencyMode,
    /// A_ref of eq. (45), m (errata R2: 4.25 = 5 W_f).
    pub amplitude: f64,
    /// v_x^* of eq. (45), m/s (errata C3).
    pub speed: f64,
    /// z_ref of eq. (45), m.
    pub altitude: f64,
    /// How psi_ref is defined.
    pub psi_mode: PsiMode,
    /// psi_ref in constant mode, rad.
    pub psi_constant: f64,
    /// Clearance added to the vehicle radius l when checking the path against the trees, m.
    pub clearance_margin: f64,
    /// How many ticks ahead of the controller the planner keeps published.
    pub lead_ticks: u32,
    /// How the reference begins: the paper's step, or a take-off blended into the slalom.
    pub start: StartMode,
    /// Take-off and blend timing (used with start = "takeoff").
    pub takeoff: TakeoffConfig,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            scene: None,
            frequency: FrequencyMode::Scene,
            amplitude: 4.25,
            speed: 0.5,
            altitude: 1.0,
            psi_mode: PsiMode::Constant,
            psi_constant: 0.0,
            clearance_margin: 0.1,
            lead_ticks: 500,
            start: StartMode::Step,
            takeoff: TakeoffConfig::default(),
        }
    }
}

impl PlannerConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        if let Some(scene) = &self.scene {
            if scene.trim().is_empty() {
                return Err(invalid(
                    "planner.scene",
                    format!("{scene:?}"),
                    "must name a scene file (or be left out for the paper's scene)",
                ));
            }
        }
        non_negative("planner.amplitude", self.amplitude)?;
        positive("planner.speed", self.speed)?;
        finite("planner.altitude", self.altitude)?;
        finite("planner.psi_constant", self.psi_constant)?;
        if self.psi_constant.abs() > std::f64::consts::PI {
            return Err(invalid(
                "planner.psi_constant",
                self.psi_constant,
                "must be in [-pi, pi] rad",
            ));
        }
        non_negative("planner.clearance_margin", self.clearance_margin)?;
        if !(16..=1000).contains(&self.lead_ticks) {
            return Err(invalid(
                "planner.lead_ticks",
                self.lead_ticks,
                "must be in 16..=1000",
            ));
        }
        self.takeoff.validate()?;
        Ok(())
    }
}
