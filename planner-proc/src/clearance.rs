//! Clearance of the reference path from the trees (Section 5, property (3): "the reference
//! trajectory avoids the collision between the quadrotor and the trees").
//!
//! The vehicle is a disc of radius r (the arm length l, or more with propellers) around p_ref; the
//! trees are prisms over their footprint rectangles, taller than the flight altitude, so the check
//! is planar: for every tree, the minimum over t in [0, duration] of the signed distance from
//! (x_ref(t), y_ref(t)) to the footprint must be at least r + clearance_margin.
//!
//! Method, per tree: (1) an upper bound U from the path point level with the tree's centre;
//! (2) only path points with x within U of the footprint can be closer, so that window of x is
//! sampled every [`SAMPLE_STEP_X`] (1 cm); (3) every sample within the Lipschitz slack
//! `max_planar_speed * dt_sample` of the best one is refined by golden-section search over
//! [t_(i-1), t_(i+1)] to about 1e-12 s.

use crate::photogrammetry::Tree;
use crate::reference::Slalom;
use shared_types::config::{non_negative, positive, InvalidValue};

/// Sampling step of the path in x, m.
pub const SAMPLE_STEP_X: f64 = 0.01;

/// Clearances closer than this are a tie when choosing the closest tree, m.
pub const TIE_TOLERANCE: f64 = 1e-9;

/// Golden-section iterations of the refinement: the bracket shrinks by 0.618^80 ~ 2e-17.
const REFINE_ITERATIONS: usize = 80;

/// Closest approach of the path to one tree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TreeClearance {
    /// Tree index in the scene.
    pub tree: usize,
    /// Signed distance from the path to the footprint, m (negative: the path enters it, by that
    /// depth).
    pub distance: f64,
    /// Where: time, s, and (x_ref, y_ref), m.
    pub t: f64,
    pub x: f64,
    pub y: f64,
}

/// A collision-free path: its closest approach to each tree and overall.
#[derive(Debug, Clone, PartialEq)]
pub struct ClearanceReport {
    /// Required distance from the path to every footprint: vehicle radius + margin, m.
    pub required: f64,
    /// Checked time span [0, duration], s.
    pub duration: f64,
    /// The closest tree (None when the scene has no trees).
    pub closest: Option<TreeClearance>,
    /// One entry per tree, in scene order.
    pub per_tree: Vec<TreeClearance>,
}

impl ClearanceReport {
    /// Smallest path-to-footprint distance, m (infinite without trees).
    pub fn min_clearance(&self) -> f64 {
        self.closest.map_or(f64::INFINITY, |c| c.distance)
    }

    /// min_clearance - required, m (>= 0 for an accepted path).
    pub fn slack(&self) -> f64 {
        self.min_clearance() - self.required
    }
}

/// Why a path was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ClearanceError {
    #[error("clearance check: {0}")]
    Invalid(#[from] InvalidValue),
    /// The path comes closer to a tree than the required clearance. Names the first tree along the
    /// path (earliest closest approach) and the place of that closest approach.
    #[error(
        "the reference path collides with tree {tree} at t = {t:.3} s, \
         (x, y) = ({x:.3}, {y:.3}) m: distance to its footprint {distance:.4} m < required \
         clearance {required:.4} m (vehicle radius {vehicle_radius} m + margin {margin} m); \
         {colliding_trees} tree(s) too close"
    )]
    Collision {
        tree: usize,
        t: f64,
        x: f64,
        y: f64,
        distance: f64,
        required: f64,
        vehicle_radius: f64,
        margin: f64,
        colliding_trees: usize,
    },
}

/// Checks the path over t in [0, duration] against every tree: refused when any tree is closer than
/// `vehicle_radius + margin`.
pub fn check(
    slalom: &Slalom,
    trees: &[Tree],
    vehicle_radius: f64,
    margin: f64,
    duration: f64,
) -> Result<ClearanceReport, ClearanceError> {
    positive("vehicle_radius", vehicle_radius)?;
    non_negative("planner.clearance_margin", margin)?;
    positive("duration", duration)?;
    let required = vehicle_radius + margin;
    let per_tree: Vec<TreeClearance> = trees
        .iter()
        .map(|tree| closest_approach(slalom, tree, duration))
        .collect();
    let colliding = per_tree.iter().filter(|c| c.distance < required);
    let colliding_trees = colliding.clone().count();
    if let Some(first) = colliding.min_by(|a, b| a.t.total_cmp(&b.t).then(a.tree.cmp(&b.tree))) {
        return Err(ClearanceError::Collision {
            tree: first.tree,
            t: first.t,
            x: first.x,
            y: first.y,
            distance: first.distance,
            required,
            vehicle_radius,
            margin,
            colliding_trees,
        });
    }
    // Closest tree; distances within TIE_TOLERANCE count as equal (the periodic row gives exact
    // ties up to rounding) and the earlier tree in scene order wins.
    let mut closest: Option<TreeClearance> = None;
    for c in &per_tree {
        if closest.is_none_or(|best| c.distance < best.distance - TIE_TOLERANCE) {
            closest = Some(*c);
        }
    }
    Ok(ClearanceReport {
        required,
        duration,
        closest,
        per_tree,
    })
}

/// Closest approach of the path over t in [0, duration] to one tree's footprint (signed distance).
/// `duration` must be > 0.
pub fn closest_approach(slalom: &Slalom, tree: &Tree, duration: f64) -> TreeClearance {
    let v = slalom.speed();
    let distance = |t: f64| {
        let [x, y] = slalom.planar_position(t);
        tree.signed_distance(x, y)
    };
    // (1) Upper bound from the path point level with the tree's centre (clamped to the run).
    let t_level = (tree.centre[0] / v).clamp(0.0, duration);
    let bound = distance(t_level).max(0.0);
    // (2) Any point farther than `bound` in x from the footprint is farther than `bound`.
    let t_lo = ((tree.x_min() - bound) / v).clamp(0.0, duration);
    let t_hi = ((tree.x_max() + bound) / v).clamp(0.0, duration);
    let steps = (((t_hi - t_lo) * v / SAMPLE_STEP_X).ceil() as usize).max(1);
    let step = (t_hi - t_lo) / steps as f64;
    let time = |i: usize| {
        if i == steps {
            t_hi
        } else {
            t_lo + step * i as f64
        }
    };
    let mut best_t = t_level;
    let mut best = distance(t_level);
    for i in 0..=steps {
        let d = distance(time(i));
        if d < best {
            best = d;
            best_t = time(i);
        }
    }
    // (3) Refine every sample that could hide a lower minimum next to it: between samples the
    // distance changes at most by max_planar_speed * step.
    let slack = slalom.max_planar_speed() * step;
    let threshold = best + slack;
    for i in 0..=steps {
        let ti = time(i);
        if distance(ti) > threshold {
            continue;
        }
        let a = time(i.saturating_sub(1));
        let b = time((i + 1).min(steps));
        let (t, d) = golden_section(&distance, a, b);
        if d < best {
            best = d;
            best_t = t;
        }
    }
    let [x, y] = slalom.planar_position(best_t);
    TreeClearance {
        tree: tree.index,
        distance: best,
        t: best_t,
        x,
        y,
    }
}

/// Minimum of `f` on [a, b] by golden-section search (a local minimum for a non-unimodal f).
fn golden_section(f: &dyn Fn(f64) -> f64, mut a: f64, mut b: f64) -> (f64, f64) {
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - ratio * (b - a);
    let mut d = a + ratio * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..REFINE_ITERATIONS {
        if fc <= fd {
            b = d;
            d = c;
            fd = fc;
            c = b - ratio * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + ratio * (b - a);
            fd = f(d);
        }
    }
    // The ends were sampled already; return the better interior point.
    if fc <= fd {
        (c, fc)
    } else {
        (d, fd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::photogrammetry::{Scene, SceneGeometry};
    use shared_types::config::PlannerConfig;

    const ARM_LENGTH: f64 = 0.223;

    fn geometry() -> SceneGeometry {
        Scene::paper().unwrap().measure().unwrap()
    }

    fn slalom(cfg: &PlannerConfig) -> Slalom {
        Slalom::new(cfg, &geometry()).unwrap()
    }

    /// Brute force: the minimum over samples every `step` seconds of [0, duration].
    fn brute_force(s: &Slalom, tree: &Tree, duration: f64, step: f64) -> f64 {
        let n = (duration / step).ceil() as usize;
        (0..=n)
            .map(|i| {
                let [x, y] = s.planar_position((i as f64 * step).min(duration));
                tree.signed_distance(x, y)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Section 5, property (3): the paper's slalom (eq. (45), A_ref = 4.25 m) clears the apex trees
    /// with l = 0.223 m + 0.1 m margin. The closest approach is about 1.4 m, to a W_s1 tree
    /// (even index), on the steep part of the path between apexes.
    #[test]
    fn paper_path_is_accepted() {
        let g = geometry();
        let s = slalom(&PlannerConfig::default());
        let report = check(&s, &g.trees, ARM_LENGTH, 0.1, 40.0).unwrap();
        assert_eq!(report.per_tree.len(), 5);
        assert!((report.required - 0.323).abs() < 1e-15);
        let closest = report.closest.unwrap();
        // Trees 0, 2 and 4 (W_s1) tie by periodicity; the first one is named.
        assert_eq!(closest.tree, 0, "{closest:?}");
        for c in &report.per_tree {
            let expected = if c.tree.is_multiple_of(2) {
                1.42974
            } else {
                1.53877
            };
            assert!((c.distance - expected).abs() < 1e-5, "{c:?}");
        }
        assert!(
            report.min_clearance() > 1.3 && report.min_clearance() < 1.5,
            "{report:?}"
        );
        assert!(report.slack() > 1.0);
        // The closest point is not at an apex (|y| = A there) but on the flank.
        assert!(closest.y.abs() < 4.0, "{closest:?}");
    }

    /// The refined minimum agrees with a brute-force search 100 times denser (0.1 mm in x):
    /// never above it, and below it by at most that search's own Lipschitz slack.
    #[test]
    fn refined_minimum_matches_dense_brute_force() {
        let g = geometry();
        let s = slalom(&PlannerConfig::default());
        for tree in &g.trees[..3] {
            let refined = closest_approach(&s, tree, 40.0);
            let step = 1e-4 / s.speed();
            let brute = brute_force(&s, tree, 40.0, step);
            assert!(refined.distance <= brute + 1e-12, "{refined:?} vs {brute}");
            assert!(
                refined.distance >= brute - s.max_planar_speed() * step,
                "{refined:?} vs {brute}"
            );
            // The reported place is on the path and has the reported distance.
            let [x, y] = s.planar_position(refined.t);
            assert_eq!([x, y], [refined.x, refined.y]);
            assert_eq!(tree.signed_distance(x, y), refined.distance);
        }
    }

    /// A footprint just beyond an apex of eq. (45) (y_ref = +A_ref, the path concave towards it):
    /// the closest point is the apex itself, which falls between the 1 cm samples; the refinement
    /// finds y_bottom - A_ref exactly, and a clearance 1 mm above it is refused.
    #[test]
    fn apex_gap_is_found_between_samples() {
        let s = slalom(&PlannerConfig::default());
        let x_apex = s.period() / 4.0 + 2.0 * s.period(); // y_ref = +A there
        let gap = 0.3005;
        let tree = Tree {
            index: 0,
            // Off-centre, so that the sampling window is not symmetric about the apex.
            centre: [x_apex + 0.3047, 4.25 + gap + 0.5],
            size: [2.0, 1.0],
        };
        let c = closest_approach(&s, &tree, 40.0);
        assert!((c.distance - gap).abs() < 1e-9, "{c:?}");
        assert!((c.x - x_apex).abs() < 1e-4, "{c:?}");
        check(&s, &[tree], gap - 0.001, 0.0, 40.0).unwrap();
        let err = check(&s, &[tree], gap + 0.001, 0.0, 40.0).unwrap_err();
        assert!(
            matches!(err, ClearanceError::Collision { tree: 0, .. }),
            "{err}"
        );
    }

    /// A_ref = 0 makes eq. (45) a straight line on y = 0 through the apex trees: refused, naming
    /// tree 0 (the first along the path), a place inside its footprint and the distance (negative:
    /// penetration) against the required clearance.
    #[test]
    fn path_through_the_trees_is_refused() {
        let g = geometry();
        let s = slalom(&PlannerConfig {
            amplitude: 0.0,
            ..PlannerConfig::default()
        });
        let err = check(&s, &g.trees, ARM_LENGTH, 0.1, 40.0).unwrap_err();
        let ClearanceError::Collision {
            tree,
            t,
            x,
            y,
            distance,
            required,
            colliding_trees,
            ..
        } = err
        else {
            panic!("{err}")
        };
        assert_eq!(tree, 0);
        assert_eq!(colliding_trees, 5);
        let t0 = &g.trees[0];
        assert!(x >= t0.x_min() && x <= t0.x_max() && y == 0.0, "({x}, {y})");
        assert!((t - x / 0.5).abs() < 1e-12);
        // Deepest point: the centre, depth W_s1/2 = 0.375 m.
        assert!((distance + 0.375).abs() < 1e-9, "{distance}");
        assert!((required - 0.323).abs() < 1e-15);
        let message = err.to_string();
        assert!(
            message.contains("tree 0") && message.contains("t = "),
            "{message}"
        );
    }

    /// The check covers only [0, duration]: a tree past the end of the run does not count, and a
    /// tree the run reaches does.
    #[test]
    fn only_the_run_duration_is_checked() {
        let g = geometry();
        let s = slalom(&PlannerConfig {
            amplitude: 0.0,
            ..PlannerConfig::default()
        });
        // The first tree starts at x = 1.621 m, t = 3.242 s; with 0.323 m clearance the path may
        // reach x = 1.298 m (t = 2.596 s).
        check(&s, &g.trees, ARM_LENGTH, 0.1, 2.5).unwrap();
        let err = check(&s, &g.trees, ARM_LENGTH, 0.1, 2.7).unwrap_err();
        assert!(matches!(
            err,
            ClearanceError::Collision {
                tree: 0,
                colliding_trees: 1,
                ..
            }
        ));
    }

    #[test]
    fn bad_inputs_are_refused() {
        let s = slalom(&PlannerConfig::default());
        for (r, m, d, field) in [
            (0.0, 0.1, 40.0, "vehicle_radius"),
            (0.2, -0.1, 40.0, "planner.clearance_margin"),
            (0.2, 0.1, f64::NAN, "duration"),
        ] {
            let err = check(&s, &[], r, m, d).unwrap_err();
            let ClearanceError::Invalid(e) = err else {
                panic!("{err}")
            };
            assert_eq!(e.field, field);
        }
        let report = check(&s, &[], 0.2, 0.1, 40.0).unwrap();
        assert!(report.closest.is_none() && report.min_clearance().is_infinite());
    }
}
