//! The closest approach of two vehicles of a fleet over a run.
//!
//! Exact, without allocation once built, and cheap per tick for a fleet in lanes: a list of
//! the candidate pairs (a Verlet list) is rebuilt only when some vehicle has moved far enough
//! to make a pair outside it matter.
//!
//! Only a pair closer than `D = max(threshold, closest so far)` changes anything (the closest
//! so far, the ticks below the threshold). The list holds every pair closer than `R = D + skin`
//! when it is built (a sweep: the positions sorted along the axis over which they are spread
//! widest, each vehicle compared only with the ones after it closer than R along that axis). A
//! pair outside the list is then at least `R - 2 max_displacement` apart, so while every
//! vehicle has moved less than `skin / 2` since the build (and D only decreases) the pairs of
//! the list are the only ones to look at. Ties between pairs at the same distance go to the
//! smallest `(i, j)`, whichever way the tick was computed.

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

/// Candidate pairs kept per vehicle at most (beyond it a tick is computed by a full sweep).
const PAIRS_PER_VEHICLE: usize = 8;

/// Tracks the minimum distance between any two vehicles, and the time spent below a threshold.
#[derive(Debug, Clone)]
pub struct Separation {
    threshold: f64,
    order: Vec<u32>,
    closest: Option<Closest>,
    ticks_below: u64,
    ticks: u64,
    first_below: Option<Closest>,
    /// The candidate pairs (i < j), closer than `cutoff` at the build.
    pairs: Vec<(u32, u32)>,
    /// Every vehicle's position at the build.
    anchor: Vec<[f64; 3]>,
    /// The list is valid (built, and not overflowed).
    listed: bool,
    /// R of the build, m.
    cutoff: f64,
    /// Builds of the list.
    builds: u64,
}

/// The closest pair of a tick: (distance, (i, j)).
type Pair = (f64, (u32, u32));

/// `a` comes before `b`: closer, or as close with the smaller pair.
#[inline]
fn better(a: Pair, b: Pair) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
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
            pairs: Vec::with_capacity(if vehicles > 1 {
                vehicles * PAIRS_PER_VEHICLE
            } else {
                0
            }),
            anchor: vec![[0.0; 3]; if vehicles > 1 { vehicles } else { 0 }],
            listed: false,
            cutoff: 0.0,
            builds: 0,
        }
    }

    /// The positions of every vehicle at time `t` (s), in index order.
    pub fn add(&mut self, t: f64, positions: &[[f64; 3]]) {
        if positions.len() < 2 || positions.len() != self.order.len() {
            return;
        }
        self.ticks += 1;
        let (best, pair) = match self.closest {
            // No bound yet: the whole fleet.
            None => self.sweep(positions, f64::INFINITY, false),
            Some(c) => {
                let bound = self.threshold.max(c.distance);
                if !self.list_holds(positions, bound) {
                    self.build(positions, bound);
                }
                if self.listed {
                    self.scan(positions)
                } else {
                    self.sweep(positions, f64::INFINITY, false)
                }
            }
        };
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

    /// The list still holds every pair closer than `bound`: built, and no vehicle has moved
    /// more than half the skin `cutoff - bound` since.
    fn list_holds(&self, positions: &[[f64; 3]], bound: f64) -> bool {
        if !self.listed {
            return false;
        }
        let mut max_squared = 0.0f64;
        for (p, a) in positions.iter().zip(&self.anchor) {
            let d = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
            max_squared = max_squared.max(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        }
        let room = (self.cutoff - bound) / 2.0;
        // Written so that a NaN rebuilds.
        room > 0.0 && max_squared <= room * room
    }

    /// Builds the list for pairs closer than `bound` (R = bound + skin); a list that would
    /// outgrow its capacity is not kept (the ticks are then swept whole).
    fn build(&mut self, positions: &[[f64; 3]], bound: f64) {
        let skin = (0.1 * bound).max(0.05);
        self.cutoff = bound + skin;
        self.anchor.copy_from_slice(positions);
        self.builds += 1;
        self.pairs.clear();
        let cutoff = self.cutoff;
        self.sweep(positions, cutoff, true);
    }

    /// The closest pair of the list's pairs (infinitely far when the list is empty).
    fn scan(&self, positions: &[[f64; 3]]) -> Pair {
        let mut best: Pair = (f64::INFINITY, (0, 0));
        for &(i, j) in &self.pairs {
            let d = distance(&positions[i as usize], &positions[j as usize]);
            if better((d, (i, j)), best) {
                best = (d, (i, j));
            }
        }
        best
    }

    /// The closest pair of the whole fleet by a sweep; with `list`, every pair closer than
    /// `cutoff` goes into the list as well (the sweep then looks that far along the axis).
    fn sweep(&mut self, positions: &[[f64; 3]], cutoff: f64, list: bool) -> Pair {
        let axis = widest_axis(positions);
        // Nearly sorted from the last time; in place (an unstable sort allocates nothing).
        self.order.sort_unstable_by(|a, b| {
            positions[*a as usize][axis].total_cmp(&positions[*b as usize][axis])
        });
        let mut best: Pair = (f64::INFINITY, (0, 0));
        let mut overflow = false;
        for (n, &i) in self.order.iter().enumerate() {
            let p = positions[i as usize];
            for &j in &self.order[n + 1..] {
                let q = positions[j as usize];
                let reach = if list { cutoff } else { best.0 };
                // Strictly beyond: a pair as close as the best may still win the tie.
                if q[axis] - p[axis] > reach {
                    break;
                }
                let d = distance(&p, &q);
                let pair = (i.min(j), i.max(j));
                if better((d, pair), best) {
                    best = (d, pair);
                }
                if list && d < cutoff {
                    if self.pairs.len() < self.pairs.capacity() {
                        self.pairs.push(pair);
                    } else {
                        overflow = true;
                    }
                }
            }
        }
        if list {
            self.listed = !overflow;
        }
        best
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

    /// Times the candidate list was built.
    pub fn builds(&self) -> u64 {
        self.builds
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

    /// The closest pair by brute force, ties to the smallest (i, j).
    fn brute_pair(positions: &[[f64; 3]]) -> Pair {
        let mut best: Pair = (f64::INFINITY, (0, 0));
        for i in 0..positions.len() {
            for j in i + 1..positions.len() {
                let c = (distance(&positions[i], &positions[j]), (i as u32, j as u32));
                if better(c, best) {
                    best = c;
                }
            }
        }
        best
    }

    /// What the tracker must report after `ticks`, by brute force at every tick.
    struct Reference {
        closest: Option<Closest>,
        ticks_below: u64,
        first_below: Option<Closest>,
    }

    impl Reference {
        fn add(&mut self, t: f64, positions: &[[f64; 3]], threshold: f64) {
            let (d, pair) = brute_pair(positions);
            let now = Closest {
                distance: d,
                vehicles: pair,
                t,
            };
            if d < threshold {
                self.ticks_below += 1;
                self.first_below.get_or_insert(now);
            }
            if self.closest.is_none_or(|c| d < c.distance) {
                self.closest = Some(now);
            }
        }
    }

    #[test]
    fn the_list_gives_the_brute_force_answer_at_every_tick() {
        // Lanes of a 8 x 8 grid (1.5 m apart) drifting at their own speeds, two of them
        // converging, some of them exactly alike (ties); a tiny LCG for the drift.
        let n = 64;
        let mut seed = 12345u64;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let mut positions: Vec<[f64; 3]> = (0..n)
            .map(|i| [0.0, (i % 8) as f64 * 1.5, (i / 8) as f64 * 1.5])
            .collect();
        let velocity: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                if i % 5 == 0 {
                    [1.0, 0.0, 0.0] // moving alike: ties at 1.5 m between them
                } else {
                    [1.0 + next(), next() * 0.4, next() * 0.4]
                }
            })
            .collect();
        for threshold in [0.5, 1.2] {
            let mut s = Separation::new(n, threshold);
            let mut r = Reference {
                closest: None,
                ticks_below: 0,
                first_below: None,
            };
            let mut p = positions.clone();
            for k in 0..3000 {
                let t = k as f64 * 0.001;
                for (i, x) in p.iter_mut().enumerate() {
                    for a in 0..3 {
                        x[a] += velocity[i][a] * 0.001;
                    }
                    // Vehicles 9 and 10 close in on each other.
                    if i == 9 {
                        x[1] += 0.0004;
                    }
                }
                s.add(t, &p);
                r.add(t, &p, threshold);
                assert_eq!(s.closest(), r.closest, "tick {k}");
                assert_eq!(s.ticks_below(), r.ticks_below, "tick {k}");
                assert_eq!(s.first_below(), r.first_below, "tick {k}");
            }
            assert!(
                s.builds() < 300,
                "the list is rebuilt only when vehicles have moved: {} builds",
                s.builds()
            );
            assert!(r.ticks_below > 0 || threshold < 1.0);
            positions = p;
        }
    }

    #[test]
    fn a_list_that_would_overflow_falls_back_to_the_sweep() {
        // Everyone within a few cm: far more candidate pairs than the list holds.
        let n = 40;
        let positions: Vec<[f64; 3]> = (0..n)
            .map(|i| [i as f64 * 0.001, (i % 3) as f64 * 0.001, 0.0])
            .collect();
        let mut s = Separation::new(n, 0.5);
        s.add(0.0, &positions);
        s.add(0.001, &positions);
        assert!(!s.listed);
        let (d, pair) = brute_pair(&positions);
        assert_eq!(
            s.closest().map(|c| (c.distance, c.vehicles)),
            Some((d, pair))
        );
        assert_eq!(s.ticks_below(), 2);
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
