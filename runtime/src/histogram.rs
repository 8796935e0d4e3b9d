//! Latency histograms with fixed bounds (no allocation when recording), written in
//! HdrHistogram's standard `.hgrm` percentile text format.

use hdrhistogram::Histogram;
use std::fmt::Write as _;

/// Highest value a latency histogram holds, ns (10 s); larger values are clamped and counted.
pub const MAX_NS: u64 = 10_000_000_000;

/// A latency histogram in ns.
#[derive(Debug, Clone)]
pub struct Latency {
    pub name: &'static str,
    /// u32 counts: one bucket overflows after 4.29e9 values (49 days at 1 kHz in a single
    /// bucket; `record` saturates there), and the counts take half the memory of u64 (98 KiB
    /// instead of 196 KiB per histogram, resident for the whole run).
    hist: Histogram<u32>,
    clamped: u64,
}

impl Latency {
    /// 1 ns .. 10 s, 3 significant digits; all memory is allocated here.
    pub fn new(name: &'static str) -> Self {
        let mut hist =
            Histogram::new_with_bounds(1, MAX_NS, 3).expect("static histogram bounds are valid");
        // Writes every count once, so that no page of the counts faults in later on a hot path
        // (under mlockall(MCL_ONFAULT) a zeroed allocation is only reserved until written).
        hist.reset();
        Self {
            name,
            hist,
            clamped: 0,
        }
    }

    /// Records one value, ns (values above 10 s are clamped and counted).
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let v = if ns > MAX_NS {
            self.clamped += 1;
            MAX_NS
        } else {
            ns.max(1)
        };
        // v is inside the fixed bounds; a full bucket saturates rather than fails.
        self.hist.saturating_record(v);
    }

    pub fn count(&self) -> u64 {
        self.hist.len()
    }

    pub fn histogram(&self) -> &Histogram<u32> {
        &self.hist
    }

    /// Value at quantile q, in microseconds.
    pub fn quantile_us(&self, q: f64) -> f64 {
        self.hist.value_at_quantile(q) as f64 / 1000.0
    }

    /// The `.hgrm` text, values in microseconds (HdrHistogram's outputPercentileDistribution
    /// with 5 ticks per half distance and a unit scaling ratio of 1000).
    pub fn to_hgrm(&self) -> String {
        let scale = 1000.0;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:>12} {:>14} {:>10} {:>14}\n",
            "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
        );
        if self.hist.is_empty() {
            let _ = writeln!(
                s,
                "#[Mean    = {:12.3}, StdDeviation   = {:12.3}]",
                0.0, 0.0
            );
            let _ = writeln!(s, "#[Max     = {:12.3}, Total count    = {:12}]", 0.0, 0);
            let _ = writeln!(
                s,
                "#[Buckets = {:12}, SubBuckets     = {:12}]",
                self.hist.buckets(),
                self.hist.distinct_values()
            );
            return s;
        }
        let mut total = 0u64;
        for v in self.hist.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let value = self.hist.highest_equivalent(v.value_iterated_to()) as f64 / scale;
            if q < 1.0 {
                let _ = writeln!(
                    s,
                    "{:12.3} {:2.12} {:10} {:14.2}",
                    value,
                    q,
                    total,
                    1.0 / (1.0 - q)
                );
            } else {
                let _ = writeln!(s, "{:12.3} {:2.12} {:10}", value, q, total);
            }
        }
        let _ = writeln!(
            s,
            "#[Mean    = {:12.3}, StdDeviation   = {:12.3}]",
            self.hist.mean() / scale,
            self.hist.stdev() / scale
        );
        let _ = writeln!(
            s,
            "#[Max     = {:12.3}, Total count    = {:12}]",
            self.hist.max() as f64 / scale,
            self.hist.len()
        );
        let _ = writeln!(
            s,
            "#[Buckets = {:12}, SubBuckets     = {:12}]",
            self.hist.buckets(),
            self.hist.distinct_values()
        );
        s
    }

    /// p50, p90, p99, p99.9, p99.99 and max in us, with the count (the reports' histograms).
    pub fn summary(&self) -> shared_types::report::Latency {
        shared_types::report::Latency {
            count: self.count(),
            p50_us: self.quantile_us(0.5),
            p90_us: self.quantile_us(0.9),
            p99_us: self.quantile_us(0.99),
            p99_9_us: self.quantile_us(0.999),
            p99_99_us: self.quantile_us(0.9999),
            max_us: self.hist.max() as f64 / 1000.0,
            mean_us: self.hist.mean() / 1000.0,
            clamped: self.clamped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hgrm_has_header_rows_and_footer() {
        let mut h = Latency::new("test");
        for v in 1..=1000u64 {
            h.record(v * 1000);
        }
        let text = h.to_hgrm();
        assert!(text.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)"));
        assert!(
            text.contains("#[Max     =     1000.447, Total count    =         1000]")
                || text.contains("Total count    =         1000]"),
            "{text}"
        );
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert!((s.p50_us - 500.0).abs() < 1.0);
    }
}
