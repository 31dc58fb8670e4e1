//! The campaign's random numbers: SplitMix64 (Steele, Lea and Flood, "Fast splittable
//! pseudorandom number generators", OOPSLA 2014), one stream per scenario seeded from
//! (seed, k) alone, so that scenario k is the same whichever shard, thread or machine draws it.
//! Written out here (a few lines) rather than taken from a crate, so that no dependency's
//! version can change a campaign's scenarios.

use super::spec::Range;

/// The random stream of one scenario.
#[derive(Debug, Clone)]
pub struct Draw {
    state: u64,
}

const GOLDEN_GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Draw {
    /// The stream of scenario `k` of the campaign seeded `seed`.
    pub fn for_scenario(seed: u64, k: u64) -> Self {
        Self {
            state: mix(seed ^ mix(k.wrapping_add(1).wrapping_mul(GOLDEN_GAMMA))),
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        mix(self.state)
    }

    /// Uniform on \[0, 1) with 53 bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform on the range (its value, when fixed; one draw is used either way, so that a
    /// fixed range does not shift the draws after it).
    pub fn range(&mut self, r: Range) -> f64 {
        let (lo, hi) = r.bounds();
        let u = self.unit();
        if hi > lo {
            lo + (hi - lo) * u
        } else {
            lo
        }
    }

    /// A whole number uniform on \[lo, hi\] of a range of whole numbers.
    pub fn whole(&mut self, r: Range) -> u64 {
        let (lo, hi) = r.bounds();
        let (lo, hi) = (lo as u64, hi as u64);
        lo + self.next_u64() % (hi - lo + 1)
    }

    /// An angle uniform on \[−π, π).
    pub fn angle(&mut self) -> f64 {
        std::f64::consts::PI * (2.0 * self.unit() - 1.0)
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// ±1 with equal probability.
    pub fn sign(&mut self) -> f64 {
        if self.next_u64() & 1 == 0 {
            1.0
        } else {
            -1.0
        }
    }

    /// One of `n` indices, uniformly.
    pub fn index(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scenario_stream_depends_only_on_the_seed_and_its_index() {
        let a: Vec<u64> = (0..4)
            .map(|_| Draw::for_scenario(7, 3))
            .map(|mut d| d.next_u64())
            .collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(
            Draw::for_scenario(7, 3).next_u64(),
            Draw::for_scenario(7, 4).next_u64()
        );
        assert_ne!(
            Draw::for_scenario(7, 3).next_u64(),
            Draw::for_scenario(8, 3).next_u64()
        );
        // SplitMix64's published first output for state 0 after one gamma step.
        assert_eq!(Draw { state: 0 }.next_u64(), 0xe220_a839_7b1d_cdaf);
    }

    #[test]
    fn draws_stay_inside_their_ranges() {
        let mut d = Draw::for_scenario(1, 1);
        for _ in 0..10_000 {
            let x = d.range(Range::Between([-2.0, 3.0]));
            assert!((-2.0..3.0).contains(&x));
            let n = d.whole(Range::Between([1.0, 4.0]));
            assert!((1..=4).contains(&n));
            assert_eq!(d.range(Range::Fixed(0.5)), 0.5);
            assert!(d.index(3) < 3);
        }
    }
}
