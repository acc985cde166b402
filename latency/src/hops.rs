//! The hops a camera frame takes to the radio link, and one bounded HDR histogram per hop.
//! The histograms are allocated once; recording a sample never allocates.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Hops from capture to wire, then end to end.
pub const HOPS: [&str; 6] = [
    "capture -> bridge publish",
    "bridge publish -> tracker receive",
    "tracker receive -> tracker publish",
    "tracker publish -> driver receive",
    "driver receive -> wire write",
    "end to end (capture -> wire)",
];

/// Index of the end-to-end entry in [`HOPS`].
pub const END_TO_END: usize = 5;

/// Largest latency a histogram holds (1 minute); larger ones are clamped to it.
const MAX_NS: u64 = 60_000_000_000;

/// Per-hop histograms (nanoseconds, 3 significant digits).
pub struct HopHistograms {
    hist: Vec<Histogram<u64>>,
    /// Samples with a stamp missing or out of order (clock trouble), per hop.
    invalid: [u64; HOPS.len()],
}

impl Default for HopHistograms {
    fn default() -> Self {
        HopHistograms {
            hist: HOPS
                .iter()
                .map(|_| Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid bounds"))
                .collect(),
            invalid: [0; HOPS.len()],
        }
    }
}

/// One hop's figures, in microseconds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct HopSummary {
    /// Hop name.
    pub hop: String,
    /// Samples.
    pub count: u64,
    /// Smallest (µs).
    #[serde(deserialize_with = "nan_if_null")]
    pub min_us: f64,
    /// Median (µs).
    #[serde(deserialize_with = "nan_if_null")]
    pub p50_us: f64,
    /// 90th percentile (µs).
    #[serde(deserialize_with = "nan_if_null")]
    pub p90_us: f64,
    /// 99th percentile (µs).
    #[serde(deserialize_with = "nan_if_null")]
    pub p99_us: f64,
    /// 99.9th percentile (µs).
    #[serde(deserialize_with = "nan_if_null")]
    pub p999_us: f64,
    /// Largest (µs).
    #[serde(deserialize_with = "nan_if_null")]
    pub max_us: f64,
    /// Mean (µs).
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_us: f64,
    /// Standard deviation, the jitter (µs).
    #[serde(deserialize_with = "nan_if_null")]
    pub std_us: f64,
    /// Frames lost before this hop (never published).
    pub dropped: u64,
    /// Samples overtaken by a newer one before this hop took them (latest value wins).
    pub superseded: u64,
    /// Samples with missing or out-of-order stamps (not in the figures).
    pub invalid: u64,
}

/// JSON has no NaN (serde_json writes null): read null back as NaN, "no samples".
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl HopHistograms {
    /// Records `to − from` for hop `hop`; a missing (0) or reversed pair is counted as invalid.
    pub fn record(&mut self, hop: usize, from: u64, to: u64) {
        if from == 0 || to == 0 || to < from {
            self.invalid[hop] += 1;
            return;
        }
        self.hist[hop].saturating_record((to - from).max(1));
    }

    /// The histogram of hop `hop` (ns).
    pub fn histogram(&self, hop: usize) -> &Histogram<u64> {
        &self.hist[hop]
    }

    /// Figures of hop `hop`, with the loss counts the caller knows.
    pub fn summary(&self, hop: usize, dropped: u64, superseded: u64) -> HopSummary {
        let h = &self.hist[hop];
        let us = |ns: u64| ns as f64 * 1e-3;
        let empty = h.is_empty();
        let q = |p: f64| {
            if empty {
                f64::NAN
            } else {
                us(h.value_at_quantile(p))
            }
        };
        HopSummary {
            hop: HOPS[hop].to_string(),
            count: h.len(),
            min_us: if empty { f64::NAN } else { us(h.min()) },
            p50_us: q(0.5),
            p90_us: q(0.9),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: if empty { f64::NAN } else { us(h.max()) },
            mean_us: if empty { f64::NAN } else { h.mean() * 1e-3 },
            std_us: if empty { f64::NAN } else { h.stdev() * 1e-3 },
            dropped,
            superseded,
            invalid: self.invalid[hop],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn percentiles_agree_with_sorting_the_raw_samples() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut h = HopHistograms::default();
        let mut raw = Vec::new();
        for _ in 0..20_000 {
            // Log-uniform between 1 µs and 100 ms: every bucket size is exercised.
            let ns = 10f64.powf(rng.random_range(3.0..8.0)) as u64;
            raw.push(ns);
            h.record(1, 1_000, 1_000 + ns);
        }
        raw.sort_unstable();
        let s = h.summary(1, 0, 0);
        assert_eq!(s.count, raw.len() as u64);
        let exact = |p: f64| raw[((raw.len() as f64 * p).ceil() as usize).max(1) - 1] as f64 * 1e-3;
        for (got, p) in [
            (s.p50_us, 0.5),
            (s.p90_us, 0.9),
            (s.p99_us, 0.99),
            (s.p999_us, 0.999),
        ] {
            // 3 significant digits: within 0.1 % of the exact order statistic.
            assert!(
                (got - exact(p)).abs() <= exact(p) * 1e-3,
                "p{p}: {got} vs {}",
                exact(p)
            );
        }
        let mean = raw.iter().map(|&x| x as f64).sum::<f64>() / raw.len() as f64 * 1e-3;
        assert!((s.mean_us - mean).abs() < mean * 1e-3);
        let var = raw
            .iter()
            .map(|&x| (x as f64 * 1e-3 - mean).powi(2))
            .sum::<f64>()
            / raw.len() as f64;
        assert!((s.std_us - var.sqrt()).abs() < var.sqrt() * 2e-3);
        assert!((s.min_us - raw[0] as f64 * 1e-3).abs() <= raw[0] as f64 * 1e-6 + 1e-3);
    }

    #[test]
    fn missing_or_reversed_stamps_are_invalid_not_recorded() {
        let mut h = HopHistograms::default();
        h.record(0, 0, 5);
        h.record(0, 10, 5);
        h.record(0, 5, 10);
        let s = h.summary(0, 2, 3);
        assert_eq!((s.count, s.invalid, s.dropped, s.superseded), (1, 2, 2, 3));
        assert!((s.p50_us - 0.005).abs() < 1e-9);
        assert!(h.summary(2, 0, 0).p50_us.is_nan());
    }
}
