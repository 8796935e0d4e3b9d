//! How far an estimate is from the truth, accumulated tick by tick without allocation: RMS and
//! largest errors, the mean NEES and how often the errors were within 3 sigma.

use crate::eskf::Eskf;
use shared_types::report::estimator::Estimation;
use shared_types::VehicleState;

/// One tick of the estimate against the truth, with the filter's own standard deviations
/// (the estimation-error figure's data).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ErrorRow {
    /// Simulation time, s.
    pub t: f64,
    /// Truth minus estimate, earth frame, m.
    pub position_error: [f64; 3],
    /// The filter's position standard deviations, m.
    pub position_sigma: [f64; 3],
    /// The local rotation from the estimate to the truth, rad.
    pub attitude_error: [f64; 3],
    /// The filter's attitude standard deviations, rad.
    pub attitude_sigma: [f64; 3],
}

impl ErrorRow {
    /// The row of `truth` and `filter`'s estimate of it.
    pub fn of(truth: &VehicleState, filter: &Eskf) -> Self {
        let e = filter.errors(truth.position, truth.velocity, truth.euler);
        let sigma = |at: usize| {
            let b = filter.block(at);
            [0, 1, 2].map(|i| b[(i, i)].max(0.0).sqrt())
        };
        Self {
            t: truth.header.sim_time_ns as f64 * 1e-9,
            position_error: e[0].into(),
            position_sigma: sigma(0),
            attitude_error: e[2].into(),
            attitude_sigma: sigma(6),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimationMetrics {
    from_s: f64,
    rows: u64,
    sum_position: f64,
    max_position: f64,
    sum_velocity: f64,
    sum_attitude: f64,
    max_attitude: f64,
    nees: [f64; 3],
    within: [u64; 3],
}

impl EstimationMetrics {
    /// Metrics of the ticks at or after `from_s` seconds.
    pub fn new(from_s: f64) -> Self {
        Self {
            from_s,
            rows: 0,
            sum_position: 0.0,
            max_position: 0.0,
            sum_velocity: 0.0,
            sum_attitude: 0.0,
            max_attitude: 0.0,
            nees: [0.0; 3],
            within: [0; 3],
        }
    }

    /// Adds the tick of `truth` with `filter`'s estimate of it.
    pub fn add(&mut self, truth: &VehicleState, filter: &Eskf) {
        let t = truth.header.sim_time_ns as f64 * 1e-9;
        if t < self.from_s {
            return;
        }
        let errors = filter.errors(truth.position, truth.velocity, truth.euler);
        self.rows += 1;
        let p = errors[0].norm();
        let a = errors[2].norm();
        self.sum_position += p * p;
        self.max_position = self.max_position.max(p);
        self.sum_velocity += errors[1].norm_squared();
        self.sum_attitude += a * a;
        self.max_attitude = self.max_attitude.max(a);
        for (b, e) in errors.iter().enumerate() {
            self.nees[b] += filter.nees(3 * b, e);
            let cov = filter.block(3 * b);
            let inside = (0..3).all(|i| e[i].abs() <= 3.0 * cov[(i, i)].sqrt());
            self.within[b] += u64::from(inside);
        }
    }

    pub fn report(&self) -> Estimation {
        let n = self.rows as f64;
        let some = |x: f64| (self.rows > 0).then_some(x);
        Estimation {
            from_s: self.from_s,
            rows: self.rows,
            position_rms_m: some((self.sum_position / n).sqrt()),
            position_max_m: some(self.max_position),
            velocity_rms_mps: some((self.sum_velocity / n).sqrt()),
            attitude_rms_deg: some((self.sum_attitude / n).sqrt().to_degrees()),
            attitude_max_deg: some(self.max_attitude.to_degrees()),
            nees: (self.rows > 0).then(|| self.nees.map(|x| x / n)),
            within_3_sigma: (self.rows > 0).then(|| self.within.map(|x| x as f64 / n)),
        }
    }
}
