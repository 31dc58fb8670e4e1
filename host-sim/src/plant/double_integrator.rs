//! The point mass p̈ = u of the paper's (1) (Example 1), in world NED.
//!
//! The input is held constant over each step (zero-order hold, as a digital controller applies
//! it), and the step is exact for that input: p ← p + v·dt + u·dt²/2, v ← v + u·dt. There is no
//! integration error; the only discretisation effect in a closed loop is the hold itself.

use nalgebra::Vector3;

/// Position and velocity of a point mass, world NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMassState {
    /// Position \[m\].
    pub pos_ned_m: Vector3<f64>,
    /// Velocity \[m/s\].
    pub vel_ned_m_s: Vector3<f64>,
}

impl PointMassState {
    /// At rest at `pos_ned_m`.
    pub fn at_rest(pos_ned_m: Vector3<f64>) -> Self {
        Self {
            pos_ned_m,
            vel_ned_m_s: Vector3::zeros(),
        }
    }

    /// The state as the chain (z₁, z₂) = (p, ṗ) of the paper's (10).
    pub fn chain(&self) -> [Vector3<f64>; 2] {
        [self.pos_ned_m, self.vel_ned_m_s]
    }
}

/// The double integrator p̈ = u with exact zero-order-hold steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DoubleIntegrator;

impl DoubleIntegrator {
    /// The state after `dt_s` seconds with the acceleration `acc_ned_m_s2` held constant.
    pub fn step(
        &self,
        state: &PointMassState,
        acc_ned_m_s2: &Vector3<f64>,
        dt_s: f64,
    ) -> PointMassState {
        PointMassState {
            pos_ned_m: state.pos_ned_m
                + state.vel_ned_m_s * dt_s
                + acc_ned_m_s2 * (0.5 * dt_s * dt_s),
            vel_ned_m_s: state.vel_ned_m_s + acc_ned_m_s2 * dt_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_acceleration_is_integrated_exactly() {
        let plant = DoubleIntegrator;
        let u = Vector3::new(1.0, -2.0, 0.5);
        let mut s = PointMassState {
            pos_ned_m: Vector3::new(1.0, 2.0, 3.0),
            vel_ned_m_s: Vector3::new(0.0, 1.0, -1.0),
        };
        let start = s;
        for _ in 0..1000 {
            s = plant.step(&s, &u, 1e-3);
        }
        // After 1 s: p = p₀ + v₀ + u/2, v = v₀ + u.
        let p = start.pos_ned_m + start.vel_ned_m_s + u * 0.5;
        assert!((s.pos_ned_m - p).norm() < 1e-12);
        assert!((s.vel_ned_m_s - (start.vel_ned_m_s + u)).norm() < 1e-12);
    }
}
