//! A latency histogram in 1 µs bins, as cyclictest keeps one: bin `k` counts the samples in
//! `[k, k + 1)` µs for `k < range_us`, one overflow bin counts the rest, and the exact maximum
//! is kept beside. The bins are allocated once ([`LatencyHistogram::new`]); recording a sample
//! is an index and two compares, so the real-time loop records every tick without allocating.
//!
//! Quantiles are by nearest rank over the bins and reported as the bin's lower edge in whole
//! microseconds: the same truncation cyclictest applies to every sample, so the two
//! distributions compare bin for bin. A quantile whose rank falls in the overflow bin is
//! reported as the maximum (an upper bound).

/// Nanoseconds per microsecond.
const NS_PER_US: u64 = 1_000;

/// A histogram of durations in 1 µs bins with an overflow bin and the exact maximum.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LatencyHistogram {
    counts: Box<[u64]>,
    overflow: u64,
    n: u64,
    max_ns: u64,
}

impl LatencyHistogram {
    /// An empty histogram with bins for 0 to `range_us` µs (allocated here, once).
    pub fn new(range_us: usize) -> Self {
        Self {
            counts: vec![0; range_us].into_boxed_slice(),
            overflow: 0,
            n: 0,
            max_ns: 0,
        }
    }

    /// A histogram from another tool's counts: `(bin µs, count)` pairs (bins at or past
    /// `range_us` go to the overflow bin), `overflow` samples past the range, and the largest
    /// sample `max_ns`.
    pub fn from_counts(
        range_us: usize,
        bins: impl IntoIterator<Item = (usize, u64)>,
        overflow: u64,
        max_ns: u64,
    ) -> Self {
        let mut h = Self::new(range_us);
        for (k, c) in bins {
            match h.counts.get_mut(k) {
                Some(slot) => *slot += c,
                None => h.overflow += c,
            }
            h.n += c;
        }
        h.overflow += overflow;
        h.n += overflow;
        h.max_ns = max_ns;
        h
    }

    /// Records one sample of `ns` nanoseconds. Never allocates.
    pub fn record(&mut self, ns: u64) {
        let k = (ns / NS_PER_US) as usize;
        match self.counts.get_mut(k) {
            Some(slot) => *slot += 1,
            None => self.overflow += 1,
        }
        self.n += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Forgets every sample (keeps the bins).
    pub fn clear(&mut self) {
        self.counts.iter_mut().for_each(|c| *c = 0);
        self.overflow = 0;
        self.n = 0;
        self.max_ns = 0;
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// Samples at or past [`Self::range_us`].
    pub fn overflow(&self) -> u64 {
        self.overflow
    }

    /// The upper end of the binned range \[µs\].
    pub fn range_us(&self) -> usize {
        self.counts.len()
    }

    /// The largest sample \[ns\] (0 when empty).
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The largest sample in whole microseconds (truncated, as the bins are); `None` when
    /// empty.
    pub fn max_us(&self) -> Option<u64> {
        (self.n > 0).then_some(self.max_ns / NS_PER_US)
    }

    /// The `q`-quantile (0..=1) by nearest rank, as its bin's lower edge \[µs\]; the maximum if
    /// the rank falls in the overflow bin; `None` when empty.
    pub fn quantile_us(&self, q: f64) -> Option<u64> {
        if self.n == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut seen = 0u64;
        for (k, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(k as u64);
            }
        }
        self.max_us()
    }

    /// The non-empty bins: `(bin µs, count)`, in order.
    pub fn bins(&self) -> impl Iterator<Item = (usize, u64)> + '_ {
        self.counts
            .iter()
            .enumerate()
            .filter(|(_, &c)| c > 0)
            .map(|(k, &c)| (k, c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_land_in_their_microsecond_bin_and_past_the_range_in_overflow() {
        let mut h = LatencyHistogram::new(10);
        for ns in [0, 999, 1_000, 9_999, 10_000, 25_000_000] {
            h.record(ns);
        }
        assert_eq!(h.bins().collect::<Vec<_>>(), [(0, 2), (1, 1), (9, 1)]);
        assert_eq!((h.count(), h.overflow()), (6, 2));
        assert_eq!((h.max_ns(), h.max_us()), (25_000_000, Some(25_000)));
        h.clear();
        assert_eq!((h.count(), h.max_us(), h.quantile_us(0.5)), (0, None, None));
    }

    #[test]
    fn quantiles_are_by_nearest_rank_on_bin_lower_edges() {
        // 1..=100 µs, one sample each (at k µs + 500 ns).
        let mut h = LatencyHistogram::new(1000);
        for k in 1..=100u64 {
            h.record(k * 1_000 + 500);
        }
        assert_eq!(h.quantile_us(0.5), Some(50));
        assert_eq!(h.quantile_us(0.99), Some(99));
        assert_eq!(h.quantile_us(1.0), Some(100));
        assert_eq!(h.quantile_us(0.0), Some(1));
        assert_eq!(h.max_us(), Some(100));
    }

    #[test]
    fn a_quantile_in_the_overflow_bin_is_the_maximum() {
        let mut h = LatencyHistogram::new(5);
        h.record(1_000);
        for _ in 0..9 {
            h.record(7_000);
        }
        h.record(42_123);
        assert_eq!(h.quantile_us(0.05), Some(1));
        assert_eq!(h.quantile_us(0.5), Some(42));
        assert_eq!(h.quantile_us(0.99), Some(42));
    }

    #[test]
    fn another_tools_counts_rebuild_the_same_histogram() {
        let mut mine = LatencyHistogram::new(8);
        for ns in [2_100, 2_900, 3_000, 7_999, 8_000, 12_000] {
            mine.record(ns);
        }
        // Bin 9 is past this range: it joins the overflow.
        let theirs = LatencyHistogram::from_counts(8, [(2, 2), (3, 1), (7, 1), (9, 1)], 1, 12_000);
        assert_eq!(theirs, mine);
        assert_eq!(theirs.quantile_us(0.5), Some(3));
    }
}
