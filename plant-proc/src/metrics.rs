//! Tracking metrics computed as the run goes (no allocation): settle times in a band and RMS
//! errors, for x, y, z and psi; the 3-D position error after [`TRACK_FROM`]; the time the
//! commanded rotor forces sit at (or beyond) the actuator limits; the closest approach to the
//! trees (when given with [`Metrics::with_trees`]).

use crate::dynamics::inputs_to_forces;
use serde::Serialize;
use shared_types::config::Scenario;
use shared_types::report::plant as report;
use shared_types::trajectory::Row;

/// Settle band of the paper's comparison, m (and rad for psi).
pub const SETTLE_BAND: f64 = 0.05;
/// Start of the steady-state window for the RMS figures, s.
pub const STEADY_FROM: f64 = 10.0;
/// Start of the window of the 3-D position error figures, s (the realistic preset's take-off
/// has blended into the slalom by then).
pub const TRACK_FROM: f64 = 5.0;
/// A commanded rotor force within this of a limit counts as saturated, N.
pub const SATURATION_TOLERANCE: f64 = 1e-6;
/// Trees the metrics can hold (more are ignored and counted in `trees_ignored`).
pub const MAX_TREES: usize = 32;

/// Metrics of one tracked signal.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Channel {
    /// First time after which |error| stays inside the band until the end, s (None: never).
    pub settle_time: Option<f64>,
    /// RMS error over the whole run.
    pub rms: f64,
    /// RMS error over t >= `steady_from` (None when the run ends before).
    pub rms_steady: Option<f64>,
    /// Largest |error| over t >= `steady_from`.
    pub max_steady: Option<f64>,
    #[serde(skip)]
    last_outside: Option<f64>,
    #[serde(skip)]
    sum_sq: f64,
    #[serde(skip)]
    sum_sq_steady: f64,
}

impl Channel {
    /// Its entry in the report.
    pub fn report(&self) -> report::Axis {
        report::Axis {
            settle_time: self.settle_time,
            rms: self.rms,
            rms_steady: self.rms_steady,
            max_steady: self.max_steady,
        }
    }
}

/// Settle times (band), RMS errors, peaks of the command.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Metrics {
    pub band: f64,
    pub steady_from: f64,
    pub rows: u64,
    pub x: Channel,
    pub y: Channel,
    pub z: Channel,
    pub psi: Channel,
    /// Largest collective thrust u1, N, and the time it was asked.
    pub peak_u1: f64,
    pub peak_u1_time: f64,
    /// Largest |phi| and |theta|, rad.
    pub peak_tilt: f64,
    /// m g, N (to express u1 in weights).
    pub weight: f64,
    /// Lowest and highest rotor force F_i asked by the commands (inverse of eq. (3)), N.
    pub min_rotor_force: f64,
    pub max_rotor_force: f64,
    /// Time during which some rotor was asked a negative force, s.
    pub negative_rotor_time: f64,
    /// The actuators' force box [F_lo, F_hi], N (None where unlimited).
    pub rotor_force_limits: [Option<f64>; 2],
    /// Time during which some commanded rotor force was at or beyond [F_lo, F_hi] (within
    /// [`SATURATION_TOLERANCE`]), s: the plant clips it, or the allocator put it on the limit.
    pub rotor_saturation_time: f64,
    /// Start of the 3-D position error window, s.
    pub track_from: f64,
    /// RMS and largest |p - p_ref| over t >= `track_from`, m (None when the run ends before).
    pub position_rms_tracking: Option<f64>,
    pub position_max_tracking: Option<f64>,
    /// Largest |p - p_ref| over the whole run, m.
    pub position_max: f64,
    /// Smallest distance from (x, y) to a tree footprint over the run, m (None without trees);
    /// the vehicle (a disc of radius l) touches a tree when this is below l.
    pub min_tree_distance: Option<f64>,
    /// Index of that tree and the time.
    pub closest_tree: Option<(usize, f64)>,
    /// Trees beyond [`MAX_TREES`] that were not checked.
    pub trees_ignored: usize,
    #[serde(skip)]
    trees: [[f64; 4]; MAX_TREES],
    #[serde(skip)]
    tree_index: [usize; MAX_TREES],
    #[serde(skip)]
    tree_count: usize,
    #[serde(skip)]
    sum_sq_tracking: f64,
    #[serde(skip)]
    tracking_rows: u64,
    #[serde(skip)]
    yaw_moment_ratio: f64,
    #[serde(skip)]
    steady_rows: u64,
    #[serde(skip)]
    dt: f64,
}

impl Metrics {
    /// Its entry in the report (`plant.json`'s `metrics`).
    pub fn report(&self) -> report::Tracking {
        report::Tracking {
            band: self.band,
            steady_from: self.steady_from,
            rows: self.rows,
            x: self.x.report(),
            y: self.y.report(),
            z: self.z.report(),
            psi: self.psi.report(),
            peak_u1: self.peak_u1,
            peak_u1_time: self.peak_u1_time,
            peak_tilt: self.peak_tilt,
            weight: self.weight,
            min_rotor_force: self.min_rotor_force,
            max_rotor_force: self.max_rotor_force,
            negative_rotor_time: self.negative_rotor_time,
            rotor_force_limits: self.rotor_force_limits,
            rotor_saturation_time: self.rotor_saturation_time,
            track_from: self.track_from,
            position_rms_tracking: self.position_rms_tracking,
            position_max_tracking: self.position_max_tracking,
            position_max: self.position_max,
            min_tree_distance: self.min_tree_distance,
            closest_tree: self.closest_tree.map(|(i, t)| (i as u64, t)),
            trees_ignored: self.trees_ignored as u64,
        }
    }

    /// Metrics of a run of `scenario` ([`SETTLE_BAND`], [`STEADY_FROM`]).
    pub fn new(scenario: &Scenario) -> Self {
        let v = &scenario.vehicle;
        let mut m = Self::with_window(
            SETTLE_BAND,
            STEADY_FROM,
            scenario.plant.dt,
            v.mass * v.gravity,
            v.yaw_moment_ratio(),
        );
        let (lo, hi) = scenario.plant.rotor_force_range(v);
        m.rotor_force_limits = [lo.is_finite().then_some(lo), hi.is_finite().then_some(hi)];
        m
    }

    /// Also measures the closest approach to these trees' footprints.
    pub fn with_trees(mut self, trees: &[planner::Tree]) -> Self {
        self.tree_count = trees.len().min(MAX_TREES);
        self.trees_ignored = trees.len() - self.tree_count;
        for (i, t) in trees.iter().take(MAX_TREES).enumerate() {
            self.trees[i] = [t.centre[0], t.centre[1], 0.5 * t.size[0], 0.5 * t.size[1]];
            self.tree_index[i] = t.index;
        }
        self.min_tree_distance = (self.tree_count > 0).then_some(f64::INFINITY);
        self
    }

    /// `band`: settle band (m, and rad for psi); `steady_from`: start of the steady window, s.
    pub fn with_window(
        band: f64,
        steady_from: f64,
        dt: f64,
        weight: f64,
        yaw_moment_ratio: f64,
    ) -> Self {
        Self {
            band,
            steady_from,
            rows: 0,
            x: Channel::default(),
            y: Channel::default(),
            z: Channel::default(),
            psi: Channel::default(),
            peak_u1: f64::NEG_INFINITY,
            peak_u1_time: 0.0,
            peak_tilt: 0.0,
            weight,
            min_rotor_force: f64::INFINITY,
            max_rotor_force: f64::NEG_INFINITY,
            negative_rotor_time: 0.0,
            rotor_force_limits: [None, None],
            rotor_saturation_time: 0.0,
            track_from: TRACK_FROM,
            position_rms_tracking: None,
            position_max_tracking: None,
            position_max: 0.0,
            min_tree_distance: None,
            closest_tree: None,
            trees_ignored: 0,
            trees: [[0.0; 4]; MAX_TREES],
            tree_index: [0; MAX_TREES],
            tree_count: 0,
            sum_sq_tracking: 0.0,
            tracking_rows: 0,
            yaw_moment_ratio,
            steady_rows: 0,
            dt,
        }
    }

    pub fn add(&mut self, row: &Row) {
        let steady = row.t >= self.steady_from - 1e-12;
        let band = self.band;
        let errors = [
            row.position[0] - row.reference[0],
            row.position[1] - row.reference[1],
            row.position[2] - row.reference[2],
            row.euler[2] - row.reference[3],
        ];
        for (ch, e) in [&mut self.x, &mut self.y, &mut self.z, &mut self.psi]
            .into_iter()
            .zip(errors)
        {
            ch.sum_sq += e * e;
            if e.abs() >= band {
                ch.last_outside = Some(row.t);
            }
            if steady {
                ch.sum_sq_steady += e * e;
                ch.max_steady = Some(ch.max_steady.unwrap_or(0.0).max(e.abs()));
            }
        }
        if row.u[0] > self.peak_u1 {
            self.peak_u1 = row.u[0];
            self.peak_u1_time = row.t;
        }
        self.peak_tilt = self
            .peak_tilt
            .max(row.euler[0].abs())
            .max(row.euler[1].abs());
        let forces = inputs_to_forces(&row.u, self.yaw_moment_ratio);
        for f in forces {
            self.min_rotor_force = self.min_rotor_force.min(f);
            self.max_rotor_force = self.max_rotor_force.max(f);
        }
        if forces.iter().any(|f| *f < 0.0) {
            self.negative_rotor_time += self.dt;
        }
        let [lo, hi] = self.rotor_force_limits;
        let lo = lo.unwrap_or(f64::NEG_INFINITY) + SATURATION_TOLERANCE;
        let hi = hi.unwrap_or(f64::INFINITY) - SATURATION_TOLERANCE;
        if forces.iter().any(|f| *f <= lo || *f >= hi) {
            self.rotor_saturation_time += self.dt;
        }
        let e2 = errors[0] * errors[0] + errors[1] * errors[1] + errors[2] * errors[2];
        let e = e2.sqrt();
        self.position_max = self.position_max.max(e);
        if row.t >= self.track_from - 1e-12 {
            self.sum_sq_tracking += e2;
            self.tracking_rows += 1;
            self.position_max_tracking = Some(self.position_max_tracking.unwrap_or(0.0).max(e));
        }
        for i in 0..self.tree_count {
            let [cx, cy, hx, hy] = self.trees[i];
            // Signed distance to the footprint (as planner::Tree::signed_distance).
            let dx = (row.position[0] - cx).abs() - hx;
            let dy = (row.position[1] - cy).abs() - hy;
            // The distance is at least max(dx, dy): a tree no closer than the closest so far by
            // that bound needs no hypot (the same minimum, a fraction of the work for a fleet).
            if self.min_tree_distance.is_some_and(|m| dx.max(dy) >= m) {
                continue;
            }
            let d = dx.max(0.0).hypot(dy.max(0.0)) + dx.max(dy).min(0.0);
            if self.min_tree_distance.is_some_and(|m| d < m) {
                self.min_tree_distance = Some(d);
                self.closest_tree = Some((self.tree_index[i], row.t));
            }
        }
        self.rows += 1;
        if steady {
            self.steady_rows += 1;
        }
    }

    /// Completes the derived numbers.
    pub fn finish(mut self) -> Self {
        let n = self.rows.max(1) as f64;
        let ns = self.steady_rows as f64;
        let end = self.rows as f64 * self.dt;
        let dt = self.dt;
        for ch in [&mut self.x, &mut self.y, &mut self.z, &mut self.psi] {
            ch.rms = (ch.sum_sq / n).sqrt();
            ch.rms_steady = (ns > 0.0).then(|| (ch.sum_sq_steady / ns).sqrt());
            ch.settle_time = match ch.last_outside {
                None => Some(0.0),
                Some(t) if t + dt < end - 1e-9 => Some(t + dt),
                Some(_) => None,
            };
        }
        self.position_rms_tracking = (self.tracking_rows > 0)
            .then(|| (self.sum_sq_tracking / self.tracking_rows as f64).sqrt());
        self
    }
}

/// A short human-readable table of the metrics.
pub fn report(m: &Metrics) -> String {
    let opt = |v: Option<f64>| v.map_or_else(|| "    -    ".to_string(), |x| format!("{x:.3e}"));
    let fmt_settle = |c: &Channel| match c.settle_time {
        Some(t) => format!("{t:8.3} s"),
        None => "   never  ".to_string(),
    };
    let mut s = format!(
        "{} steps; settle band {} m (rad for psi); steady window t >= {} s\n",
        m.rows, m.band, m.steady_from
    );
    s.push_str("signal  settle       RMS(all)     RMS(steady)  max(steady)\n");
    for (name, c) in [("x", &m.x), ("y", &m.y), ("z", &m.z), ("psi", &m.psi)] {
        s.push_str(&format!(
            "{name:<6}  {}   {:.3e}    {}    {}\n",
            fmt_settle(c),
            c.rms,
            opt(c.rms_steady),
            opt(c.max_steady)
        ));
    }
    s.push_str(&format!(
        "peak u1 {:.1} N ({:.1} x weight) at t = {:.3} s; peak tilt {:.1} deg\n",
        m.peak_u1,
        m.peak_u1 / m.weight,
        m.peak_u1_time,
        m.peak_tilt.to_degrees()
    ));
    s.push_str(&format!(
        "rotor forces asked: {:.1} .. {:.1} N (hover {:.2} N); negative for {:.3} s\n",
        m.min_rotor_force,
        m.max_rotor_force,
        m.weight / 4.0,
        m.negative_rotor_time
    ));
    s.push_str(&extended_report(m));
    s
}

/// The lines of [`report`] beyond the paper's: the actuator box and the time at its limits, the
/// 3-D position error after [`TRACK_FROM`], the closest tree.
pub fn extended_report(m: &Metrics) -> String {
    let limit = |v: Option<f64>| v.map_or_else(|| "unlimited".to_string(), |f| format!("{f:.3} N"));
    let len = |x: f64| {
        if x < 1e-3 {
            format!("{x:.2e} m")
        } else {
            format!("{:.2} cm", 100.0 * x)
        }
    };
    let opt_m = |v: Option<f64>| v.map_or_else(|| "-".to_string(), len);
    let mut s = format!(
        "rotor limits {} .. {}; commanded at a limit for {:.3} s\n",
        limit(m.rotor_force_limits[0]),
        limit(m.rotor_force_limits[1]),
        m.rotor_saturation_time
    );
    s.push_str(&format!(
        "|p - p_ref| after {} s: RMS {}, max {}; max over the run {}\n",
        m.track_from,
        opt_m(m.position_rms_tracking),
        opt_m(m.position_max_tracking),
        len(m.position_max)
    ));
    if let (Some(d), Some((tree, t))) = (m.min_tree_distance, m.closest_tree) {
        s.push_str(&format!(
            "closest tree footprint: {d:.3} m (tree {tree}, t = {t:.3} s)\n"
        ));
    }
    if m.trees_ignored > 0 {
        s.push_str(&format!(
            "({} trees beyond {MAX_TREES} not checked)\n",
            m.trees_ignored
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::config::Scenario;

    fn row(t: f64, p: [f64; 3], r: [f64; 3], u: [f64; 4]) -> Row {
        Row {
            t,
            position: p,
            euler: [0.0; 3],
            reference: [r[0], r[1], r[2], 0.0],
            u,
        }
    }

    #[test]
    fn saturation_time_tracking_error_and_tree_distance() {
        let mut s = Scenario::paper();
        s.plant.rotor_force_min = Some(0.0);
        s.plant.rotor_force_max = Some(5.0);
        let tree = planner::Tree {
            index: 3,
            centre: [2.0, 0.0],
            size: [0.5, 1.0],
        };
        let mut m = Metrics::new(&s).with_trees(&[tree]);
        // 1 ms at a limit (F1 = 0), 1 ms inside, 1 ms beyond (F = 6 N).
        m.add(&row(0.0, [0.0; 3], [0.0; 3], [10.0, 5.0, 0.0, 0.0]));
        m.add(&row(0.001, [0.0; 3], [0.0; 3], [10.0, 0.0, 0.0, 0.0]));
        m.add(&row(
            5.0,
            [1.5, 0.0, 0.0],
            [1.5, 0.03, 0.04],
            [24.0, 0.0, 0.0, 0.0],
        ));
        let m = m.finish();
        assert!((m.rotor_saturation_time - 0.002).abs() < 1e-12);
        assert!((m.position_rms_tracking.unwrap() - 0.05).abs() < 1e-15);
        assert!((m.position_max_tracking.unwrap() - 0.05).abs() < 1e-15);
        // (1.5, 0) is 0.25 m from the footprint's edge x = 1.75.
        assert!((m.min_tree_distance.unwrap() - 0.25).abs() < 1e-12);
        assert_eq!(m.closest_tree, Some((3, 5.0)));
        assert_eq!(m.rotor_force_limits, [Some(0.0), Some(5.0)]);
        assert!(
            report(&m).contains("commanded at a limit for 0.002 s"),
            "{}",
            report(&m)
        );
    }
}
