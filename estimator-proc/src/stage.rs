//! The estimator process's logic between its ports: each sensor sample of the fleet in, the
//! estimate and its status out, the sequence and the readings checked. Time is an argument;
//! nothing here reads a clock or touches iceoryx2.

use estimator::EstimatorNode;
use runtime::inbox::{check_contract, FleetMismatch, Refusal};
use shared_types::report::estimator::Counts;
use shared_types::{EstimateStatus, Finite, SensorSample, VehicleState, FLAG_END_OF_RUN};

/// What a sensor sample gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Taken {
    /// The estimate of its tick is ready to publish; `end_of_run`: it is the run's last.
    Estimate { end_of_run: bool },
    /// The run is over (a sample marked so, of a tick already estimated): the last estimate
    /// is marked as the end of the run and ready to publish again.
    EndOfRun,
    /// A sample of a tick already estimated: ignored.
    Stale,
}

/// The estimator of a run between its ports.
pub struct Stage {
    node: EstimatorNode,
    statuses: Vec<EstimateStatus>,
    /// A copy of a sample with its non-finite entries' readings dropped.
    cleaned: Vec<SensorSample>,
    counts: Counts,
    next_seq: Option<u64>,
    vehicles: u32,
    version: u32,
}

impl Stage {
    /// The stage of `node`'s fleet of `vehicles`, stamping its samples with contract `version`.
    pub fn new(node: EstimatorNode, vehicles: u32, version: u32) -> Self {
        let n = vehicles as usize;
        Self {
            node,
            statuses: vec![EstimateStatus::default(); n],
            cleaned: vec![SensorSample::default(); n],
            counts: Counts::default(),
            next_seq: None,
            vehicles,
            version,
        }
    }

    /// The sensor sample of the fleet `batch` (one entry per vehicle), taken at `received_ns`.
    /// A sample of another contract or fleet is refused.
    pub fn take(&mut self, batch: &[SensorSample], received_ns: u64) -> Result<Taken, Refusal> {
        let Some(first) = batch.first() else {
            return Ok(Taken::Stale);
        };
        check_contract(first, self.vehicles, "the plant", "estimator")?;
        if batch.len() != self.vehicles as usize {
            return Err(FleetMismatch {
                peer: "the plant",
                me: "estimator",
                theirs: batch.len() as u32,
                ours: self.vehicles,
            }
            .into());
        }
        let seq = first.header.seq;
        let end = first.header.flags & FLAG_END_OF_RUN != 0;
        match self.next_seq {
            Some(next) if seq < next => {
                if end {
                    self.node.mark_end_of_run();
                    self.fill_statuses(received_ns);
                    return Ok(Taken::EndOfRun);
                }
                return Ok(Taken::Stale);
            }
            Some(next) => self.counts.sensor_gaps += seq - next,
            None => {}
        }
        self.next_seq = Some(seq + 1);
        self.counts.sensor_samples += 1;
        if batch.iter().all(Finite::is_finite) {
            self.node.step_samples(batch);
        } else {
            for (c, s) in self.cleaned.iter_mut().zip(batch) {
                *c = *s;
                if !s.is_finite() {
                    self.counts.non_finite_readings += 1;
                    c.present = 0;
                }
            }
            self.node.step_samples(&self.cleaned);
        }
        self.fill_statuses(received_ns);
        Ok(Taken::Estimate { end_of_run: end })
    }

    fn fill_statuses(&mut self, received_ns: u64) {
        for (i, s) in self.statuses.iter_mut().enumerate() {
            *s = self.node.status(i);
            s.header.version = self.version;
            s.sensors_received_ns = received_ns;
        }
    }

    /// Stamps the estimates and statuses of the last sample: published at `publish_ns`, after
    /// `compute_cpu_ns` of the thread's CPU time.
    pub fn stamp(&mut self, publish_ns: u64, compute_cpu_ns: u64) {
        self.node.stamp(publish_ns);
        for s in &mut self.statuses {
            s.header.publish_time_ns = publish_ns;
            s.compute_cpu_ns = compute_cpu_ns;
        }
        self.counts.estimates_published += 1;
    }

    /// The estimates of the last sample, one per vehicle.
    pub fn estimates(&self) -> &[VehicleState] {
        self.node.estimates()
    }

    /// The statuses of the last sample, one per vehicle.
    pub fn statuses(&self) -> &[EstimateStatus] {
        &self.statuses
    }

    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// The fleet's size.
    pub fn vehicles(&self) -> usize {
        self.vehicles as usize
    }

    pub fn node(&self) -> &EstimatorNode {
        &self.node
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::config::Scenario;
    use shared_types::sensors::{ImuReading, Readings};
    use shared_types::{Header, CONTRACT_VERSION};

    fn stage() -> Stage {
        let mut s = Scenario::paper();
        s.sensors.enabled = true;
        s.estimator.enabled = true;
        let initial = plant::node::initial_states(&s).unwrap();
        Stage::new(
            EstimatorNode::new(&s, &initial).unwrap(),
            1,
            CONTRACT_VERSION,
        )
    }

    /// The sensor sample of tick k at rest, level, on the pad (the paper's start: the origin).
    fn at_rest(k: u64) -> SensorSample {
        let r = Readings {
            imu: Some(ImuReading {
                t_ns: k * 1_000_000,
                gyro: [0.0; 3],
                accel: [0.0, 0.0, 9.81],
                saturated: false,
            }),
            ..Readings::default()
        };
        r.to_sample(Header::new(k, k * 1_000_000), [0.0; 4])
    }

    #[test]
    fn each_sample_gives_its_estimate_and_status_timed_as_told() {
        let mut st = stage();
        assert_eq!(
            st.take(&[at_rest(0)], 5_000).unwrap(),
            Taken::Estimate { end_of_run: false }
        );
        st.stamp(9_000, 3_000);
        let e = st.estimates()[0];
        assert_eq!(e.header.seq, 0);
        assert_eq!(e.header.publish_time_ns, 9_000);
        let s = st.statuses()[0];
        assert_eq!(s.header.seq, 0);
        assert_eq!(
            (
                s.sensors_received_ns,
                s.header.publish_time_ns,
                s.compute_cpu_ns
            ),
            (5_000, 9_000, 3_000)
        );
        assert!(s.position_sigma.iter().all(|&v| v > 0.0));
        assert_eq!(st.counts().estimates_published, 1);
    }

    #[test]
    fn gaps_are_counted_and_old_samples_ignored() {
        let mut st = stage();
        st.take(&[at_rest(0)], 0).unwrap();
        st.take(&[at_rest(3)], 0).unwrap();
        assert_eq!(st.counts().sensor_gaps, 2);
        assert_eq!(st.take(&[at_rest(2)], 0).unwrap(), Taken::Stale);
        assert_eq!(st.counts().sensor_samples, 2);
    }

    #[test]
    fn the_end_of_the_run_is_passed_on() {
        let mut st = stage();
        st.take(&[at_rest(0)], 0).unwrap();
        let mut end = at_rest(0);
        end.header.flags |= FLAG_END_OF_RUN;
        assert_eq!(st.take(&[end], 0).unwrap(), Taken::EndOfRun);
        assert_ne!(st.estimates()[0].header.flags & FLAG_END_OF_RUN, 0);
        let mut last = at_rest(1);
        last.header.flags |= FLAG_END_OF_RUN;
        assert_eq!(
            st.take(&[last], 0).unwrap(),
            Taken::Estimate { end_of_run: true }
        );
    }

    #[test]
    fn a_non_finite_reading_is_dropped_and_counted() {
        let mut st = stage();
        let mut s = at_rest(0);
        s.accel[2] = f64::NAN;
        st.take(&[s], 0).unwrap();
        assert_eq!(st.counts().non_finite_readings, 1);
        assert_eq!(st.node().fusions().imu_samples, 0);
        assert!(st.estimates()[0].position.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn peers_of_another_contract_or_fleet_are_refused() {
        let mut st = stage();
        let mut s = at_rest(0);
        s.header.version = CONTRACT_VERSION + 1;
        assert!(matches!(st.take(&[s], 0), Err(Refusal::Version(_))));
        assert!(matches!(
            st.take(&[at_rest(0), at_rest(0)], 0),
            Err(Refusal::Fleet(_))
        ));
    }
}
