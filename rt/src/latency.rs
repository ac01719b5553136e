//! Fixed-size latency histogram: log-linear buckets (64 per power of two, ≤ 1.6 % relative
//! error), no allocation after construction, so it can be fed in a control cycle.

const SUB_BITS: u32 = 6;
const SUB: usize = 1 << SUB_BITS;
const BUCKETS: usize = SUB * 40;

#[derive(Clone)]
pub struct LatencyHistogram {
    counts: Box<[u64; BUCKETS]>,
    total: u64,
    max: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl core::fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "LatencyHistogram(n={}, max={})", self.total, self.max)
    }
}

fn bucket_of(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let msb = 63 - v.leading_zeros();
    let shift = msb - SUB_BITS;
    let sub = (v >> shift) as usize & (SUB - 1);
    (((shift + 1) as usize) * SUB + sub).min(BUCKETS - 1)
}

fn bucket_upper(b: usize) -> u64 {
    if b < SUB {
        return b as u64;
    }
    let shift = (b / SUB - 1) as u32;
    let sub = (b % SUB) as u64;
    ((SUB as u64 + sub + 1) << shift) - 1
}

/// Percentiles of a histogram, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatencySummary {
    pub count: u64,
    pub p50_ns: u64,
    /// Absent from reports written before it was recorded.
    #[serde(default)]
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

impl LatencyHistogram {
    pub fn new() -> Self {
        LatencyHistogram {
            counts: Box::new([0; BUCKETS]),
            total: 0,
            max: 0,
        }
    }

    pub fn record(&mut self, ns: u64) {
        self.counts[bucket_of(ns)] += 1;
        self.total += 1;
        self.max = self.max.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.total
    }

    pub fn clear(&mut self) {
        self.counts.fill(0);
        self.total = 0;
        self.max = 0;
    }

    pub fn merge(&mut self, other: &LatencyHistogram) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a += b;
        }
        self.total += other.total;
        self.max = self.max.max(other.max);
    }

    /// Value at quantile q in [0, 1] (upper edge of its bucket, capped at the maximum).
    pub fn quantile(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q * self.total as f64).ceil() as u64).clamp(1, self.total);
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return bucket_upper(b).min(self.max);
            }
        }
        self.max
    }

    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.total,
            p50_ns: self.quantile(0.5),
            p90_ns: self.quantile(0.9),
            p99_ns: self.quantile(0.99),
            p999_ns: self.quantile(0.999),
            max_ns: self.max,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The largest value the buckets resolve (2⁴⁵ − 1 ns, about 9.8 h); above it every value lands
    /// in the last bucket and only the maximum stays exact.
    const RESOLVED: u64 = (1 << (BUCKETS / SUB + SUB_BITS as usize - 1)) - 1;

    proptest! {
        // A fixed seed: the same cases on every run and machine (tests are deterministic).
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(2026),
            ..ProptestConfig::default()
        })]

        /// Every value within the range lies in its bucket: above the bucket before, at most
        /// the bucket's upper edge, which is within 1/64 (1.6 %) of it. A quantile read back
        /// from a single value is that value to the same bound.
        #[test]
        fn a_bucket_holds_its_value_within_the_resolution(v in prop_oneof![0..1000u64, 0..=RESOLVED]) {
            let b = bucket_of(v);
            prop_assert!(b < BUCKETS);
            let upper = bucket_upper(b);
            prop_assert!(upper >= v, "{v} above its bucket's edge {upper}");
            if b > 0 {
                prop_assert!(bucket_upper(b - 1) < v, "{v} belongs to an earlier bucket");
            }
            prop_assert!((upper - v) as f64 <= v as f64 / SUB as f64, "{v}: edge {upper}");
            let mut h = LatencyHistogram::new();
            h.record(v);
            h.record(v);
            prop_assert_eq!(h.quantile(0.5), v, "capped at the maximum");
        }

        /// Beyond the range the last bucket takes everything and the maximum stays exact.
        #[test]
        fn values_beyond_the_range_clamp_to_the_last_bucket(v in RESOLVED + 1..=u64::MAX) {
            prop_assert_eq!(bucket_of(v), BUCKETS - 1);
            let mut h = LatencyHistogram::new();
            h.record(v);
            prop_assert_eq!(h.summary().max_ns, v);
        }
    }

    #[test]
    fn percentiles_are_within_bucket_resolution() {
        let mut h = LatencyHistogram::new();
        for v in 1..=100_000u64 {
            h.record(v * 10);
        }
        let s = h.summary();
        assert_eq!(s.count, 100_000);
        for (got, want) in [
            (s.p50_ns, 500_000.0),
            (s.p99_ns, 990_000.0),
            (s.p999_ns, 999_000.0),
        ] {
            let err = (got as f64 - want).abs() / want;
            assert!(err < 0.02, "{got} vs {want}");
        }
        assert_eq!(s.max_ns, 1_000_000);
        assert_eq!(LatencyHistogram::new().summary().p50_ns, 0);
    }

    #[test]
    fn buckets_are_monotonic() {
        let mut last = 0;
        for v in [
            0u64,
            1,
            63,
            64,
            65,
            127,
            128,
            1000,
            1 << 20,
            1 << 40,
            u64::MAX / 2,
        ] {
            let b = bucket_of(v);
            assert!(b >= last, "{v}");
            last = b;
        }
    }
}
