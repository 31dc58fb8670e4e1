//! The filter-vs-QP scenes: fixed-seed pools of random chain states, nominal commands and
//! sphere obstacles, and the nearest-obstacle selection that the filter and the QP side share.
//!
//! A pool holds [`POOL`] scenes per (r, N): position ±6 m; z_j for j ≥ 2 within ±3·2^(j−2)
//! (velocity ±3 m/s, acceleration ±6 m/s², jerk ±12 m/s³); u* ±60; the nearest obstacle
//! 0.9–1.9 m from the vehicle at a random index in the slice, the others 0.5–8 m farther, all
//! in random directions, with Example 1's δ = 0.5 m², δ₁ = 3 m². The generator is a small
//! xorshift64* seeded from (r, N), so the pools are the same in every run.

use cbfly_core::barrier::{BarrierGains, BarrierTerms, Chain, ChainSums, Obstacle};
use nalgebra::Vector3;

/// Scenes per (r, N); a power of two, so that the cycling index is a mask.
pub const POOL: usize = 256;
/// Example 1's certified and working levels \[m²\].
pub const DELTA_M2: f64 = 0.5;
/// Example 1's working level δ₁ \[m²\].
pub const DELTA1_M2: f64 = 3.0;
/// Distance from the vehicle to the nearest obstacle's centre \[m\].
const NEAREST_M: (f64, f64) = (0.9, 1.9);
/// How much farther the other obstacles are than the nearest \[m\].
const OTHERS_EXTRA_M: (f64, f64) = (0.5, 8.0);

/// xorshift64* (Vigna): small, deterministic, good enough for scene generation.
struct XorShift(u64);

impl XorShift {
    fn new(seed: u64) -> Self {
        // Avoid the all-zero state and decorrelate small seeds.
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    fn range(&mut self, (lo, hi): (f64, f64)) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Components uniform in ±`scale`.
    fn cube(&mut self, scale: f64) -> Vector3<f64> {
        Vector3::new(
            self.range((-scale, scale)),
            self.range((-scale, scale)),
            self.range((-scale, scale)),
        )
    }

    /// Uniform on the unit sphere (rejection from the cube).
    fn direction(&mut self) -> Vector3<f64> {
        loop {
            let v = self.cube(1.0);
            let n2 = v.norm_squared();
            if n2 > 1e-4 && n2 <= 1.0 {
                return v / n2.sqrt();
            }
        }
    }
}

/// One input: chain state, nominal command and obstacles.
pub struct Scene<const R: usize> {
    /// The chain (p, v, …).
    pub z: Chain<f64, R>,
    /// The nominal command u*.
    pub u_star: Vector3<f64>,
    /// The obstacles.
    pub obstacles: Vec<Obstacle<f64>>,
}

/// The pool of order `R` with `n` obstacles per scene (module header).
pub fn pool<const R: usize>(n: usize) -> Vec<Scene<R>> {
    let mut rng = XorShift::new(0xCBF1_0000 + (R as u64) * 1000 + n as u64);
    (0..POOL)
        .map(|_| {
            let z: Chain<f64, R> = core::array::from_fn(|j| {
                if j == 0 {
                    rng.cube(6.0)
                } else {
                    rng.cube(3.0 * f64::from(1u32 << (j - 1)))
                }
            });
            let u_star = rng.cube(60.0);
            let nearest_index = (rng.next_u64() % n as u64) as usize;
            let d_near = rng.range(NEAREST_M);
            let obstacles = (0..n)
                .map(|i| {
                    let d = if i == nearest_index {
                        d_near
                    } else {
                        d_near + rng.range(OTHERS_EXTRA_M)
                    };
                    let center = z[0] - rng.direction() * d;
                    Obstacle::sphere(center, DELTA_M2, DELTA1_M2).expect("0 < delta < delta1")
                })
                .collect();
            Scene {
                z,
                u_star,
                obstacles,
            }
        })
        .collect()
}

/// The filter's nearest selection (smallest ‖e‖ − √δ) and the active obstacle's terms: what a
/// QP controller must compute before it can build the QP the filter solves in closed form.
#[inline]
pub fn nearest_terms<const R: usize>(
    gains: &BarrierGains<f64, R>,
    z: &Chain<f64, R>,
    obstacles: &[Obstacle<f64>],
) -> BarrierTerms<f64> {
    let sums = ChainSums::new(gains, z);
    let mut nearest: Option<(f64, BarrierTerms<f64>)> = None;
    for obstacle in obstacles {
        let terms = BarrierTerms::evaluate(gains, &sums, obstacle, z);
        let gap = terms.offset_m.norm() - obstacle.clearance_m();
        if nearest.is_none_or(|(best, _)| gap < best) {
            nearest = Some((gap, terms));
        }
    }
    nearest.expect("at least one obstacle").1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pools_are_deterministic_and_place_the_nearest_obstacle() {
        let a = pool::<2>(8);
        let b = pool::<2>(8);
        assert_eq!(a.len(), POOL);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.u_star, y.u_star);
            assert_eq!(x.obstacles, y.obstacles);
            let d: Vec<f64> = x
                .obstacles
                .iter()
                .map(|o| (x.z[0] - o.center_ned_m()).norm())
                .collect();
            let nearest = d.iter().copied().fold(f64::INFINITY, f64::min);
            assert!((NEAREST_M.0..NEAREST_M.1 + 1e-12).contains(&nearest));
            // Exactly one obstacle at the nearest distance; the others at least 0.5 m farther.
            assert_eq!(d.iter().filter(|&&v| v < nearest + 0.5 - 1e-9).count(), 1);
        }
        // Different (r, N) give different pools.
        assert_ne!(pool::<4>(8)[0].u_star, a[0].u_star);
    }

    #[test]
    fn nearest_terms_pick_the_closest_surface() {
        let gains = BarrierGains::order2(0.05).unwrap();
        let z = [Vector3::zeros(), Vector3::zeros()];
        let far = Obstacle::sphere(Vector3::new(5.0, 0.0, 0.0), DELTA_M2, DELTA1_M2).unwrap();
        let near = Obstacle::sphere(Vector3::new(0.0, 2.0, 0.0), DELTA_M2, DELTA1_M2).unwrap();
        let t = nearest_terms(&gains, &z, &[far, near]);
        assert!((t.offset_m.norm() - 2.0).abs() < 1e-12);
    }
}
