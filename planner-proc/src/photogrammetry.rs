//! Photogrammetry of the tree scene (Section 5, Figures 3 and 4): from pixel extents measured in a
//! frontal and a lateral photo to the metric sizes W_f, W_s1, W_s2 and T_t, with a first-order
//! uncertainty, and the layout of the trees' footprints in the earth frame.
//!
//! Camera model: pinhole with square pixels, objects in a plane facing the camera. A metric extent
//! is `pixels * scale`, where the scale (m/px) of a photo comes either from the range to the scene,
//! `scale = range / focal_px`, or from a reference object of known size in the same plane,
//! `scale = known_size / reference_pixels`.
//!
//! Uncertainty, first order: every measured pixel extent (of a tree, of the gap, of the reference
//! object) has the 1-sigma error `pixel_sigma_px`; the range has its own sigma in metres; the focal
//! length and the reference object's size are taken as exact. For a value `p * s`:
//! `sigma^2 = (s sigma_p)^2 + (p sigma_s)^2`, with `sigma_s / s = sigma_range / range` (range) or
//! `sigma_p / reference_pixels` (reference object).
//!
//! The scene file is TOML with its own schema (unknown keys rejected); the paper's scene,
//! `scenes/paper-trees.toml`, is built in ([`PAPER_SCENE_TOML`]).

use serde::Deserialize;
use shared_types::config::{finite, invalid, non_negative, positive, InvalidValue};
use std::fmt;
use std::path::Path;

/// The paper's scene (`scenes/paper-trees.toml`), embedded at build time.
pub const PAPER_SCENE_TOML: &str = include_str!("../../scenes/paper-trees.toml");

/// Name of the built-in scene in messages.
pub const PAPER_SCENE_ORIGIN: &str = "built-in scene paper-trees.toml";

/// Default 1-sigma error of one measured pixel extent, px.
pub const DEFAULT_PIXEL_SIGMA_PX: f64 = 0.5;

/// Without an explicit `layout.count`, the default row holds every apex tree whose footprint starts
/// before this x, m: 40 s at v_x^* = 0.5 m/s (Section 5).
pub const DEFAULT_COVERED_LENGTH: f64 = 20.0;

/// Most trees a scene may hold.
pub const MAX_TREES: usize = 10_000;

/// A measured value with its 1-sigma uncertainty (same unit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    pub value: f64,
    pub sigma: f64,
}

impl Measured {
    /// Relative uncertainty sigma / |value|.
    pub fn relative_sigma(&self) -> f64 {
        self.sigma / self.value.abs()
    }

    /// True when `other` lies within `k` sigma of the value.
    pub fn agrees_with(&self, other: f64, k: f64) -> bool {
        (self.value - other).abs() <= k * self.sigma
    }
}

impl fmt::Display for Measured {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} +- {}", self.value, self.sigma)
    }
}

/// Errors of reading, parsing and validating a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("cannot read scene file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    /// Bad TOML, a wrong type, a missing or an unknown key (the message names the key).
    #[error("scene {origin}: {message}")]
    Parse { origin: String, message: String },
    /// A value outside its allowed range (names the field and the range).
    #[error("scene {origin}: {source}")]
    Invalid {
        origin: String,
        source: InvalidValue,
    },
    /// Two tree footprints intersect.
    #[error(
        "scene {origin}: the footprints of trees {first} and {second} overlap: tree {first} \
         covers x in [{:.4}, {:.4}] m, y in [{:.4}, {:.4}] m; tree {second} covers x in \
         [{:.4}, {:.4}] m, y in [{:.4}, {:.4}] m",
        first_footprint.x_min(), first_footprint.x_max(), first_footprint.y_min(),
        first_footprint.y_max(), second_footprint.x_min(), second_footprint.x_max(),
        second_footprint.y_min(), second_footprint.y_max()
    )]
    Overlap {
        origin: String,
        first: usize,
        second: usize,
        first_footprint: Tree,
        second_footprint: Tree,
    },
}

/// How the metric scale of one photo is obtained.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scale {
    /// Pinhole: scale = range / focal_length_px.
    Range(RangeScale),
    /// Reference object in the scene's plane: scale = size_m / pixels.
    Reference(ReferenceScale),
}

/// Range from the camera to the photographed plane.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeScale {
    /// Range, m.
    pub range_m: f64,
    /// 1-sigma uncertainty of the range, m.
    pub range_sigma_m: f64,
}

/// A reference object of known size in the photographed plane.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceScale {
    /// Known size of the object, m (taken as exact).
    pub size_m: f64,
    /// Its measured extent in the photo, px (error `pixel_sigma_px`).
    pub pixels: f64,
}

/// The frontal photo (Figure 3): looking along the row, the tree's width across it.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrontalView {
    pub scale: Scale,
    /// W_f in pixels.
    pub tree_width_px: f64,
}

/// The lateral photo (Figure 4): beside the row, two trees and the gap between them.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LateralView {
    pub scale: Scale,
    /// W_s1 in pixels.
    pub tree1_width_px: f64,
    /// W_s2 in pixels.
    pub tree2_width_px: f64,
    /// T_t in pixels.
    pub gap_px: f64,
}

/// Where the trees stand.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Layout {
    /// Number of trees. None: every apex tree whose footprint starts before
    /// [`DEFAULT_COVERED_LENGTH`] (or the number of explicit positions).
    pub count: Option<usize>,
    /// Explicit tree centres (x, y), m. None: the apex layout (see [`Scene::measure`]).
    pub positions: Option<Vec<[f64; 2]>>,
}

/// A scene file: the photogrammetric measurements of the trees.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Camera focal length, px; needed when a photo's scale comes from the range.
    #[serde(default)]
    pub focal_length_px: Option<f64>,
    /// 1-sigma error of one measured pixel extent, px.
    #[serde(default = "default_pixel_sigma")]
    pub pixel_sigma_px: f64,
    pub frontal: FrontalView,
    pub lateral: LateralView,
    #[serde(default)]
    pub layout: Layout,
    /// Where the scene came from (for messages).
    #[serde(skip)]
    pub origin: String,
}

fn default_pixel_sigma() -> f64 {
    DEFAULT_PIXEL_SIGMA_PX
}

/// A tree's footprint: an axis-aligned rectangle in the x-y plane of the earth frame. Trees are
/// taken as prisms taller than the flight altitude, so the clearance check is planar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tree {
    /// Index in the scene (0-based, along the row for the default layout).
    pub index: usize,
    /// Centre (x, y), m.
    pub centre: [f64; 2],
    /// Size (along x, along y), m: (W_s1 or W_s2, W_f) for the paper's row.
    pub size: [f64; 2],
}

impl Tree {
    pub fn x_min(&self) -> f64 {
        self.centre[0] - 0.5 * self.size[0]
    }
    pub fn x_max(&self) -> f64 {
        self.centre[0] + 0.5 * self.size[0]
    }
    pub fn y_min(&self) -> f64 {
        self.centre[1] - 0.5 * self.size[1]
    }
    pub fn y_max(&self) -> f64 {
        self.centre[1] + 0.5 * self.size[1]
    }

    /// Signed distance from (x, y) to the footprint, m: the Euclidean distance outside, minus the
    /// depth (distance to the nearest edge) inside.
    pub fn signed_distance(&self, x: f64, y: f64) -> f64 {
        let dx = (x - self.centre[0]).abs() - 0.5 * self.size[0];
        let dy = (y - self.centre[1]).abs() - 0.5 * self.size[1];
        let outside = dx.max(0.0).hypot(dy.max(0.0));
        let inside = dx.max(dy).min(0.0);
        outside + inside
    }

    /// True when the two footprints share interior points (touching edges do not count).
    pub fn overlaps(&self, other: &Tree) -> bool {
        self.x_min() < other.x_max()
            && other.x_min() < self.x_max()
            && self.y_min() < other.y_max()
            && other.y_min() < self.y_max()
    }
}

/// The measured scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneGeometry {
    /// W_f: the trees' width across the row (frontal view), m.
    pub w_f: Measured,
    /// W_s1: the first tree's width along the row (lateral view), m.
    pub w_s1: Measured,
    /// W_s2: the second tree's width along the row (lateral view), m.
    pub w_s2: Measured,
    /// T_t: the gap between the two trees (lateral view), m.
    pub t_t: Measured,
    /// T_ref = 2 (W_s1 + W_s2 + T_t) of eq. (46), m. Its sigma accounts for the three lateral
    /// values sharing one scale (their errors are correlated).
    pub period: Measured,
    /// Scale of the frontal photo, m/px.
    pub frontal_scale: Measured,
    /// Scale of the lateral photo, m/px.
    pub lateral_scale: Measured,
    /// The trees' footprints.
    pub trees: Vec<Tree>,
}

impl SceneGeometry {
    /// f_ref = 1 / T_ref of eq. (46), cycles/m, with sigma_f = sigma_T / T^2.
    pub fn frequency(&self) -> Measured {
        let t = self.period.value;
        Measured {
            value: 1.0 / t,
            sigma: self.period.sigma / (t * t),
        }
    }
}

impl Scene {
    /// The paper's scene (built in).
    pub fn paper() -> Result<Self, SceneError> {
        Self::from_toml_str(PAPER_SCENE_TOML, PAPER_SCENE_ORIGIN)
    }

    /// Parses a scene; `origin` names it in messages. Values are checked by [`Scene::measure`].
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, SceneError> {
        let mut scene: Scene = toml::from_str(text).map_err(|e| SceneError::Parse {
            origin: origin.to_string(),
            message: shared_types::config::toml_error_text(text, &e),
        })?;
        scene.origin = origin.to_string();
        Ok(scene)
    }

    /// Reads and parses a scene file.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    fn invalid(&self, source: InvalidValue) -> SceneError {
        SceneError::Invalid {
            origin: self.origin.clone(),
            source,
        }
    }

    /// Checks every value's range; the error names the field.
    pub fn validate(&self) -> Result<(), SceneError> {
        self.validate_values().map_err(|e| self.invalid(e))
    }

    fn validate_values(&self) -> Result<(), InvalidValue> {
        if let Some(focal) = self.focal_length_px {
            positive("focal_length_px", focal)?;
        }
        non_negative("pixel_sigma_px", self.pixel_sigma_px)?;
        self.validate_scale("frontal.scale", &self.frontal.scale)?;
        positive("frontal.tree_width_px", self.frontal.tree_width_px)?;
        self.validate_scale("lateral.scale", &self.lateral.scale)?;
        positive("lateral.tree1_width_px", self.lateral.tree1_width_px)?;
        positive("lateral.tree2_width_px", self.lateral.tree2_width_px)?;
        positive("lateral.gap_px", self.lateral.gap_px)?;
        if let Some(count) = self.layout.count {
            if count > MAX_TREES {
                return Err(invalid(
                    "layout.count",
                    count,
                    &format!("must be in 0..={MAX_TREES}"),
                ));
            }
        }
        if let Some(positions) = &self.layout.positions {
            if positions.len() > MAX_TREES {
                return Err(invalid(
                    "layout.positions",
                    format!("{} entries", positions.len()),
                    &format!("must hold at most {MAX_TREES} trees"),
                ));
            }
            if let Some(count) = self.layout.count {
                if count != positions.len() {
                    return Err(invalid(
                        "layout.count",
                        count,
                        &format!(
                            "must equal the number of layout.positions ({}) or be left out",
                            positions.len()
                        ),
                    ));
                }
            }
            for (n, p) in positions.iter().enumerate() {
                finite(&format!("layout.positions[{n}][0]"), p[0])?;
                finite(&format!("layout.positions[{n}][1]"), p[1])?;
            }
        }
        Ok(())
    }

    fn validate_scale(&self, field: &str, scale: &Scale) -> Result<(), InvalidValue> {
        match scale {
            Scale::Range(r) => {
                if self.focal_length_px.is_none() {
                    return Err(invalid(
                        "focal_length_px",
                        "missing",
                        &format!("is required (a finite number > 0 px) because {field} is a range"),
                    ));
                }
                positive(&format!("{field}.range.range_m"), r.range_m)?;
                non_negative(&format!("{field}.range.range_sigma_m"), r.range_sigma_m)?;
            }
            Scale::Reference(r) => {
                positive(&format!("{field}.reference.size_m"), r.size_m)?;
                positive(&format!("{field}.reference.pixels"), r.pixels)?;
            }
        }
        Ok(())
    }

    /// Scale of a photo, m/px, with its sigma. Call after validation.
    fn scale(&self, scale: &Scale) -> Measured {
        match scale {
            Scale::Range(r) => {
                // Validated: a range scale implies a focal length.
                let focal = self.focal_length_px.unwrap_or(f64::NAN);
                let value = r.range_m / focal;
                Measured {
                    value,
                    sigma: value * r.range_sigma_m / r.range_m,
                }
            }
            Scale::Reference(r) => {
                let value = r.size_m / r.pixels;
                Measured {
                    value,
                    sigma: value * self.pixel_sigma_px / r.pixels,
                }
            }
        }
    }

    /// Measures the scene: metric sizes with first-order sigmas, and the trees' footprints.
    ///
    /// Default layout (the paper gives no positions): the trees stand on the line y = 0, tree n
    /// centred at x = T_ref/4 + n T_ref/2, the apexes of the slalom of eq. (45)
    /// (y_ref = A_ref sin(2 pi f_ref x_ref) = +-A_ref there), so the path passes them alternately
    /// on the left and on the right. Footprint: W_s1 (even n) or W_s2 (odd n) along x, W_f along
    /// y. Explicit `layout.positions` replace the centres and keep the footprints.
    ///
    /// Errors: a value out of range (naming the field), overlapping footprints (naming both trees).
    pub fn measure(&self) -> Result<SceneGeometry, SceneError> {
        self.validate()?;
        let pixel_sigma = self.pixel_sigma_px;
        let frontal_scale = self.scale(&self.frontal.scale);
        let lateral_scale = self.scale(&self.lateral.scale);
        let extent = |pixels: f64, scale: Measured| Measured {
            value: pixels * scale.value,
            sigma: (scale.value * pixel_sigma).hypot(pixels * scale.sigma),
        };
        let w_f = extent(self.frontal.tree_width_px, frontal_scale);
        let w_s1 = extent(self.lateral.tree1_width_px, lateral_scale);
        let w_s2 = extent(self.lateral.tree2_width_px, lateral_scale);
        let t_t = extent(self.lateral.gap_px, lateral_scale);
        // eq. (46): T_ref = 2 (W_s1 + W_s2 + T_t) = 2 s (p1 + p2 + p_gap); three independent
        // pixel errors and one shared scale error.
        let lateral_pixels =
            self.lateral.tree1_width_px + self.lateral.tree2_width_px + self.lateral.gap_px;
        let period = Measured {
            value: 2.0 * (w_s1.value + w_s2.value + t_t.value),
            sigma: (2.0 * lateral_scale.value * pixel_sigma * 3f64.sqrt())
                .hypot(2.0 * lateral_pixels * lateral_scale.sigma),
        };
        let trees = self.layout_trees(w_f.value, w_s1.value, w_s2.value, period.value);
        for tree in &trees {
            for (name, v) in [
                ("x", tree.centre[0]),
                ("y", tree.centre[1]),
                ("size x", tree.size[0]),
                ("size y", tree.size[1]),
            ] {
                finite(&format!("tree {} {name}", tree.index), v).map_err(|e| self.invalid(e))?;
            }
        }
        self.check_overlaps(&trees)?;
        Ok(SceneGeometry {
            w_f,
            w_s1,
            w_s2,
            t_t,
            period,
            frontal_scale,
            lateral_scale,
            trees,
        })
    }

    fn layout_trees(&self, w_f: f64, w_s1: f64, w_s2: f64, period: f64) -> Vec<Tree> {
        let size = |n: usize| [if n.is_multiple_of(2) { w_s1 } else { w_s2 }, w_f];
        let apex = |n: usize| 0.25 * period + n as f64 * 0.5 * period;
        match &self.layout.positions {
            Some(positions) => positions
                .iter()
                .enumerate()
                .map(|(n, p)| Tree {
                    index: n,
                    centre: *p,
                    size: size(n),
                })
                .collect(),
            None => {
                let count = self.layout.count.unwrap_or_else(|| {
                    (0..MAX_TREES)
                        .take_while(|&n| apex(n) - 0.5 * size(n)[0] < DEFAULT_COVERED_LENGTH)
                        .count()
                });
                (0..count)
                    .map(|n| Tree {
                        index: n,
                        centre: [apex(n), 0.0],
                        size: size(n),
                    })
                    .collect()
            }
        }
    }

    /// Sweep along x: reports the first overlapping pair (lower index first).
    fn check_overlaps(&self, trees: &[Tree]) -> Result<(), SceneError> {
        let mut order: Vec<usize> = (0..trees.len()).collect();
        order.sort_by(|&a, &b| {
            trees[a]
                .x_min()
                .total_cmp(&trees[b].x_min())
                .then(a.cmp(&b))
        });
        for (k, &i) in order.iter().enumerate() {
            for &j in &order[k + 1..] {
                if trees[j].x_min() >= trees[i].x_max() {
                    break;
                }
                if trees[i].overlaps(&trees[j]) {
                    let (a, b) = if i < j { (i, j) } else { (j, i) };
                    return Err(SceneError::Overlap {
                        origin: self.origin.clone(),
                        first: a,
                        second: b,
                        first_footprint: trees[a],
                        second_footprint: trees[b],
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_geometry() -> SceneGeometry {
        Scene::paper().unwrap().measure().unwrap()
    }

    /// The lateral/frontal sections of the paper scene, with a custom tail appended.
    fn scene_with(extra_top: &str, layout: &str) -> String {
        format!(
            "{extra_top}\nfocal_length_px = 1500.0\n\
             [frontal]\ntree_width_px = 212.5\n\
             [frontal.scale.range]\nrange_m = 6.0\nrange_sigma_m = 0.05\n\
             [lateral]\ntree1_width_px = 187.5\ntree2_width_px = 130.5\ngap_px = 680.0\n\
             [lateral.scale.reference]\nsize_m = 2.0\npixels = 500.0\n\
             [layout]\n{layout}\n"
        )
    }

    fn measure_text(text: &str) -> Result<SceneGeometry, SceneError> {
        Scene::from_toml_str(text, "test.toml")?.measure()
    }

    /// Section 5: W_f = 0.85 m, W_s1 = 0.75 m, W_s2 = 0.522 m, T_t = 2.72 m, reproduced within the
    /// propagated 1 sigma and within 1 %.
    #[test]
    fn paper_scene_reproduces_section5_sizes() {
        let g = paper_geometry();
        for (name, m, paper) in [
            ("W_f", g.w_f, 0.85),
            ("W_s1", g.w_s1, 0.75),
            ("W_s2", g.w_s2, 0.522),
            ("T_t", g.t_t, 2.72),
        ] {
            assert!(m.sigma > 0.0, "{name}: {m}");
            assert!(m.agrees_with(paper, 1.0), "{name}: {m} vs paper {paper}");
            assert!((m.value - paper).abs() <= 0.01 * paper, "{name}: {m}");
            // A useful measurement: the propagated uncertainty stays below 1 %.
            assert!(m.relative_sigma() < 0.01, "{name}: {m}");
        }
    }

    /// Hand-computed first-order sigmas of the paper scene (numbers in scenes/paper-trees.toml).
    #[test]
    fn paper_scene_sigmas_match_hand_computation() {
        let g = paper_geometry();
        // W_f = 212.5 px * 6/1500: (0.5/212.5)^2 + (0.05/6)^2 relative.
        let w_f = 0.85 * ((0.5f64 / 212.5).powi(2) + (0.05f64 / 6.0).powi(2)).sqrt();
        assert!((g.w_f.sigma - w_f).abs() < 1e-12, "{}", g.w_f);
        // T_t = 680 px * 2/500: (0.5/680)^2 + (0.5/500)^2 relative.
        let t_t = 2.72 * ((0.5f64 / 680.0).powi(2) + (0.5f64 / 500.0).powi(2)).sqrt();
        assert!((g.t_t.sigma - t_t).abs() < 1e-12, "{}", g.t_t);
        assert!((g.w_f.sigma - 0.00736027).abs() < 1e-8);
        assert!((g.period.sigma - 0.01057092).abs() < 1e-8, "{}", g.period);
    }

    /// First-order propagation checked against numerical partial derivatives of value(inputs):
    /// sigma^2 = sum_i (d value / d input_i * sigma_i)^2, independent of the closed form, for both
    /// scale kinds and for T_ref of eq. (46) (correlated through the shared lateral scale).
    #[test]
    fn propagation_matches_numerical_partial_derivatives() {
        let base = Scene::paper().unwrap();
        let g = base.measure().unwrap();
        let h = 1e-6;
        let sigma_px = base.pixel_sigma_px;
        // Each input with its sigma, as a setter on a copy of the scene.
        type Setter = fn(&mut Scene, f64);
        let inputs: [(Setter, f64); 6] = [
            (|s, d| s.frontal.tree_width_px += d, sigma_px),
            (
                |s, d| {
                    if let Scale::Range(r) = &mut s.frontal.scale {
                        r.range_m += d
                    }
                },
                0.05,
            ),
            (|s, d| s.lateral.tree1_width_px += d, sigma_px),
            (|s, d| s.lateral.tree2_width_px += d, sigma_px),
            (|s, d| s.lateral.gap_px += d, sigma_px),
            (
                |s, d| {
                    if let Scale::Reference(r) = &mut s.lateral.scale {
                        r.pixels += d
                    }
                },
                sigma_px,
            ),
        ];
        type Getter = fn(&SceneGeometry) -> f64;
        let outputs: [(&str, Getter, f64); 5] = [
            ("W_f", |g| g.w_f.value, g.w_f.sigma),
            ("W_s1", |g| g.w_s1.value, g.w_s1.sigma),
            ("W_s2", |g| g.w_s2.value, g.w_s2.sigma),
            ("T_t", |g| g.t_t.value, g.t_t.sigma),
            ("T_ref", |g| g.period.value, g.period.sigma),
        ];
        for (name, get, sigma) in outputs {
            let mut variance = 0.0;
            for (set, input_sigma) in inputs {
                let mut plus = base.clone();
                set(&mut plus, h);
                let mut minus = base.clone();
                set(&mut minus, -h);
                let slope =
                    (get(&plus.measure().unwrap()) - get(&minus.measure().unwrap())) / (2.0 * h);
                variance += (slope * input_sigma).powi(2);
            }
            let numeric = variance.sqrt();
            assert!(
                (numeric - sigma).abs() <= 1e-6 * sigma,
                "{name}: numeric {numeric} vs propagated {sigma}"
            );
        }
    }

    /// eq. (46): f_ref = 1/T_ref with sigma_f = sigma_T / T_ref^2.
    #[test]
    fn frequency_of_paper_scene() {
        let f = paper_geometry().frequency();
        assert!((f.value - 1.0 / 7.984).abs() < 1e-14, "{f}");
        assert!((f.sigma - 0.01057092 / (7.984 * 7.984)).abs() < 1e-9, "{f}");
        // The paper's rounded 0.125 (errata R1) is 1.5 sigma away: plausible, but not the value.
        assert!(
            !f.agrees_with(0.125, 1.0) && f.agrees_with(0.125, 2.0),
            "{f}"
        );
    }

    /// Default layout: trees at the slalom's apexes x = T_ref/4 + n T_ref/2, y = 0, W_s1/W_s2
    /// alternating along x, W_f along y; five trees cover x <= 20 m.
    #[test]
    fn default_layout_puts_trees_at_the_apexes() {
        let g = paper_geometry();
        assert_eq!(g.trees.len(), 5);
        for (n, tree) in g.trees.iter().enumerate() {
            assert_eq!(tree.index, n);
            let x = 7.984 / 4.0 + n as f64 * 7.984 / 2.0;
            assert!((tree.centre[0] - x).abs() < 1e-12, "{tree:?}");
            assert_eq!(tree.centre[1], 0.0);
            let w_s = if n.is_multiple_of(2) { 0.75 } else { 0.522 };
            assert!((tree.size[0] - w_s).abs() < 1e-12, "{tree:?}");
            assert!((tree.size[1] - 0.85).abs() < 1e-12, "{tree:?}");
        }
        assert!(g.trees[4].x_min() < DEFAULT_COVERED_LENGTH);
        assert!(g.trees[4].centre[0] + 7.984 / 2.0 - 0.375 >= DEFAULT_COVERED_LENGTH);
    }

    #[test]
    fn explicit_count_and_positions() {
        let g = measure_text(&scene_with("", "count = 2")).unwrap();
        assert_eq!(g.trees.len(), 2);
        let g = measure_text(&scene_with("", "positions = [[3.0, 1.0], [8.0, -1.0]]")).unwrap();
        assert_eq!(g.trees.len(), 2);
        assert_eq!(g.trees[1].centre, [8.0, -1.0]);
        assert!((g.trees[1].size[0] - 0.522).abs() < 1e-12);
        let err = measure_text(&scene_with("", "count = 3\npositions = [[3.0, 1.0]]")).unwrap_err();
        let SceneError::Invalid { source, .. } = &err else {
            panic!("{err}")
        };
        assert_eq!(source.field, "layout.count");
    }

    #[test]
    fn signed_distance_to_a_footprint() {
        let t = Tree {
            index: 0,
            centre: [1.0, 2.0],
            size: [2.0, 1.0],
        };
        assert!((t.signed_distance(1.0, 2.0) + 0.5).abs() < 1e-15); // centre: depth W_y/2
        assert!((t.signed_distance(1.0, 3.5) - 1.0).abs() < 1e-15); // above the top edge
        assert!((t.signed_distance(5.0, 6.5) - 5.0).abs() < 1e-15); // corner (2, 2.5): 3-4-5
        assert!((t.signed_distance(0.1, 2.0) + 0.1).abs() < 1e-15); // inside, near the left edge
    }

    /// Overlapping footprints are refused, naming both trees.
    #[test]
    fn overlapping_trees_are_refused() {
        // Tree 0 (W_s1 = 0.75 along x) at x = 3, tree 2 (W_s1) at x = 3.5: they overlap; tree 1 is
        // far away.
        let text = scene_with("", "positions = [[3.0, 0.0], [10.0, 0.0], [3.5, 0.3]]");
        let err = measure_text(&text).unwrap_err();
        match &err {
            SceneError::Overlap { first, second, .. } => assert_eq!((*first, *second), (0, 2)),
            other => panic!("{other}"),
        }
        let message = err.to_string();
        assert!(message.contains("trees 0 and 2"), "{message}");
        // Touching edges are not an overlap: 3.0 + 0.375 + 0.375 = 3.75 (tree 2 again W_s1).
        measure_text(&scene_with(
            "",
            "positions = [[3.0, 0.0], [10.0, 0.0], [3.75, 0.0]]",
        ))
        .unwrap();
    }

    /// Zero or negative extents, focal length and range, and non-finite values are refused with
    /// the field's name and its allowed range.
    #[test]
    fn bad_values_are_refused_with_field_and_range() {
        let paper = PAPER_SCENE_TOML;
        for (from, to, field) in [
            (
                "tree_width_px = 212.5",
                "tree_width_px = -212.5",
                "frontal.tree_width_px",
            ),
            (
                "tree1_width_px = 187.5",
                "tree1_width_px = 0.0",
                "lateral.tree1_width_px",
            ),
            (
                "tree2_width_px = 130.5",
                "tree2_width_px = -1.0",
                "lateral.tree2_width_px",
            ),
            ("gap_px = 680.0", "gap_px = nan", "lateral.gap_px"),
            (
                "focal_length_px = 1500.0",
                "focal_length_px = 0.0",
                "focal_length_px",
            ),
            ("focal_length_px = 1500.0", "", "focal_length_px"),
            (
                "range_m = 6.0",
                "range_m = -6.0",
                "frontal.scale.range.range_m",
            ),
            (
                "range_sigma_m = 0.05",
                "range_sigma_m = -0.05",
                "frontal.scale.range.range_sigma_m",
            ),
            (
                "size_m = 2.0",
                "size_m = inf",
                "lateral.scale.reference.size_m",
            ),
            (
                "pixels = 500.0",
                "pixels = 0.0",
                "lateral.scale.reference.pixels",
            ),
            (
                "pixel_sigma_px = 0.5",
                "pixel_sigma_px = -0.5",
                "pixel_sigma_px",
            ),
        ] {
            // Replace the key's own line (comments mention some of the keys too).
            let (from, to) = (format!("\n{from}\n"), format!("\n{to}\n"));
            assert!(paper.contains(&from), "{from}");
            let text = paper.replacen(&from, &to, 1);
            let err = measure_text(&text).unwrap_err();
            let SceneError::Invalid { source, .. } = &err else {
                panic!("{to}: {err}")
            };
            assert_eq!(source.field, field, "{to}");
            assert!(err.to_string().contains("must") || err.to_string().contains("required"));
        }
        let err = measure_text(&scene_with("", "positions = [[3.0, nan]]")).unwrap_err();
        assert!(err.to_string().contains("layout.positions[0][1]"), "{err}");
    }

    /// The schema is closed: an unknown key is refused with its name and position.
    #[test]
    fn unknown_keys_are_refused_with_their_name() {
        let text = PAPER_SCENE_TOML.replacen(
            "\ngap_px = 680.0\n",
            "\ngap_px = 680.0\ngap_pixels = 1.0\n",
            1,
        );
        let err = Scene::from_toml_str(&text, "test.toml").unwrap_err();
        assert!(matches!(err, SceneError::Parse { .. }), "{err}");
        let message = err.to_string();
        assert!(
            message.contains("gap_pixels") && message.contains("line "),
            "{message}"
        );
        for (text, key) in [
            (scene_with("camera = 1", ""), "camera"),
            (scene_with("", "spacing = 3.0"), "spacing"),
        ] {
            let message = Scene::from_toml_str(&text, "t").unwrap_err().to_string();
            assert!(message.contains(key), "{message}");
        }
        let text = PAPER_SCENE_TOML.replacen("[frontal.scale.range]", "[frontal.scale.lidar]", 1);
        let message = Scene::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(message.contains("lidar"), "{message}");
    }
}
