//! The closest approach of two vehicles of a fleet over a run.
//!
//! Each tick the positions of all N vehicles are sorted along the axis over which they are
//! spread widest, and each vehicle is compared only with the ones after it that are closer than
//! the best distance so far along that axis (a sweep): exact, without allocation once built,
//! and near O(N) for a fleet spread in lanes. Not for a 1 kHz path at large N: the plant's
//! recorder thread and the in-process loop run it.

/// The closest approach seen so far.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Closest {
    /// Distance between the two vehicles' centres, m.
    pub distance: f64,
    pub vehicles: (u32, u32),
    /// Simulation time, s.
    pub t: f64,
}

impl Closest {
    /// Its entry in the report.
    pub fn report(&self) -> shared_types::report::plant::Approach {
        shared_types::report::plant::Approach {
            distance: self.distance,
            vehicles: self.vehicles,
            t: self.t,
        }
    }
}

/// Tracks the minimum distance between any two vehicles, and the time spent below a threshold.
#[derive(Debug, Clone)]
pub struct Separation {
    threshold: f64,
    order: Vec<u32>,
    closest: Option<Closest>,
    ticks_below: u64,
    ticks: u64,
    first_below: Option<Closest>,
}

impl Separation {
    /// A tracker for `vehicles` vehicles that counts the ticks at which two of them are closer
    /// than `threshold` m.
    pub fn new(vehicles: usize, threshold: f64) -> Self {
        Self {
            threshold,
            order: (0..vehicles as u32).collect(),
            closest: None,
            ticks_below: 0,
            ticks: 0,
            first_below: None,
        }
    }

    /// The positions of every vehicle at time `t` (s), in index order.
    pub fn add(&mut self, t: f64, positions: &[[f64; 3]]) {
        if positions.len() < 2 || positions.len() != self.order.len() {
            return;
        }
        self.ticks += 1;
        let axis = widest_axis(positions);
        // Nearly sorted from the last tick; in place (an unstable sort allocates nothing).
        self.order.sort_unstable_by(|a, b| {
            positions[*a as usize][axis].total_cmp(&positions[*b as usize][axis])
        });
        let mut best = f64::INFINITY;
        let mut pair = (0, 0);
        for (n, &i) in self.order.iter().enumerate() {
            let p = positions[i as usize];
            for &j in &self.order[n + 1..] {
                let q = positions[j as usize];
                if q[axis] - p[axis] >= best {
                    break;
                }
                let d = distance(&p, &q);
                if d < best {
                    best = d;
                    pair = (i.min(j), i.max(j));
                }
            }
        }
        let now = Closest {
            distance: best,
            vehicles: pair,
            t,
        };
        if best < self.threshold {
            self.ticks_below += 1;
            self.first_below.get_or_insert(now);
        }
        if self.closest.is_none_or(|c| best < c.distance) {
            self.closest = Some(now);
        }
    }

    /// The closest approach over the run (None for fewer than two vehicles).
    pub fn closest(&self) -> Option<Closest> {
        self.closest
    }

    /// The first time two vehicles came closer than the threshold.
    pub fn first_below(&self) -> Option<Closest> {
        self.first_below
    }

    /// Ticks at which two vehicles were closer than the threshold.
    pub fn ticks_below(&self) -> u64 {
        self.ticks_below
    }

    /// Ticks looked at.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    pub fn threshold(&self) -> f64 {
        self.threshold
    }
}

fn distance(p: &[f64; 3], q: &[f64; 3]) -> f64 {
    let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// The axis with the largest range of the positions.
fn widest_axis(positions: &[[f64; 3]]) -> usize {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in positions {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c]);
            hi[c] = hi[c].max(p[c]);
        }
    }
    (0..3)
        .max_by(|a, b| (hi[*a] - lo[*a]).total_cmp(&(hi[*b] - lo[*b])))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(positions: &[[f64; 3]]) -> f64 {
        let mut best = f64::INFINITY;
        for i in 0..positions.len() {
            for j in i + 1..positions.len() {
                best = best.min(distance(&positions[i], &positions[j]));
            }
        }
        best
    }

    #[test]
    fn the_sweep_finds_the_brute_force_minimum() {
        // A 32-column grid, jittered deterministically, with one pair pushed close.
        let n = 200;
        let mut positions: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let j = ((i * 7919) % 101) as f64 / 101.0;
                [
                    j * 0.3,
                    (i % 32) as f64 * 1.5 + j * 0.1,
                    (i / 32) as f64 * 1.5,
                ]
            })
            .collect();
        positions[77][1] = positions[78][1] - 0.2;
        positions[77][2] = positions[78][2];
        positions[77][0] = positions[78][0];
        let mut s = Separation::new(n, 0.5);
        s.add(1.0, &positions);
        let c = s.closest().unwrap();
        assert_eq!(c.distance, brute(&positions));
        assert_eq!(c.vehicles, (77, 78));
        assert_eq!(s.ticks_below(), 1);
        assert_eq!(s.first_below().unwrap().t, 1.0);
    }

    #[test]
    fn the_minimum_over_the_run_is_kept() {
        let mut s = Separation::new(2, 0.5);
        s.add(0.0, &[[0.0; 3], [0.0, 2.0, 0.0]]);
        s.add(0.1, &[[0.0; 3], [0.0, 1.0, 0.0]]);
        s.add(0.2, &[[0.0; 3], [0.0, 3.0, 0.0]]);
        let c = s.closest().unwrap();
        assert_eq!((c.distance, c.t), (1.0, 0.1));
        assert_eq!(s.ticks_below(), 0);
        assert_eq!(s.ticks(), 3);
        // One vehicle: nothing to compare.
        let mut one = Separation::new(1, 0.5);
        one.add(0.0, &[[0.0; 3]]);
        assert_eq!(one.closest(), None);
    }
}
