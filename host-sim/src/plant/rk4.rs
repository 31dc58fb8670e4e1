//! The classical fourth-order Runge–Kutta step, fixed step, shared by the plants.
//!
//! For ẋ = f(x) (autonomous: the plants hold their input over a step, so time does not enter)
//!
//! ```text
//! k₁ = f(x),  k₂ = f(x + h/2·k₁),  k₃ = f(x + h/2·k₂),  k₄ = f(x + h·k₃)
//! x ← x + h/6·(k₁ + 2k₂ + 2k₃ + k₄)
//! ```
//!
//! The local error is O(h⁵), the global error O(h⁴); the step is exact when the solution is a
//! polynomial of degree ≤ 4 in t (constant acceleration, for example). On a linear mode
//! ẋ = λx it is stable for real λ·h ∈ (−2.785, 0), so a stiff mode (a fast motor) needs h below
//! its time constant. [`rk4_step_t`] is the non-autonomous form.
//!
//! The state is anything that implements [`Rk4State`] (x + h·k): `f64`, `[f64; N]` and nalgebra's
//! `SVector<f64, N>` do. Nothing allocates: four derivative values and a few temporaries live on
//! the stack.

use nalgebra::SVector;

/// A state the RK4 step can advance: a copyable value with x + h·k, where the derivative k is
/// of the same type.
pub trait Rk4State: Copy {
    /// x + h·k.
    fn add_scaled(&self, k: &Self, h: f64) -> Self;
}

impl Rk4State for f64 {
    fn add_scaled(&self, k: &Self, h: f64) -> Self {
        self + h * k
    }
}

impl<const N: usize> Rk4State for [f64; N] {
    fn add_scaled(&self, k: &Self, h: f64) -> Self {
        core::array::from_fn(|i| self[i] + h * k[i])
    }
}

impl<const N: usize> Rk4State for SVector<f64, N> {
    fn add_scaled(&self, k: &Self, h: f64) -> Self {
        self + k * h
    }
}

/// One classical RK4 step of length `h` (the unit of `f`'s time) for the autonomous ẋ = f(x).
pub fn rk4_step<S: Rk4State>(mut f: impl FnMut(&S) -> S, x: &S, h: f64) -> S {
    rk4_step_t(|_, x| f(x), 0.0, x, h)
}

/// One classical RK4 step of length `h` from time `t` for ẋ = f(t, x).
pub fn rk4_step_t<S: Rk4State>(mut f: impl FnMut(f64, &S) -> S, t: f64, x: &S, h: f64) -> S {
    let half = 0.5 * h;
    let k1 = f(t, x);
    let k2 = f(t + half, &x.add_scaled(&k1, half));
    let k3 = f(t + half, &x.add_scaled(&k2, half));
    let k4 = f(t + h, &x.add_scaled(&k3, h));
    let sixth = h / 6.0;
    x.add_scaled(&k1, sixth)
        .add_scaled(&k2, 2.0 * sixth)
        .add_scaled(&k3, 2.0 * sixth)
        .add_scaled(&k4, sixth)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    /// ẋ = −x from 1 over 1 s in `n` steps; the error against e⁻¹.
    fn decay_error(n: usize) -> f64 {
        let h = 1.0 / n as f64;
        let mut x = 1.0f64;
        for _ in 0..n {
            x = rk4_step(|x: &f64| -x, &x, h);
        }
        (x - (-1.0f64).exp()).abs()
    }

    #[test]
    fn decay_converges_at_fourth_order() {
        // Global error ≈ C·h⁴: halving h divides it by ≈ 16.
        let e10 = decay_error(10);
        let e20 = decay_error(20);
        let e40 = decay_error(40);
        assert!(e10 < 1e-6, "e10 = {e10:e}");
        let (r1, r2) = (e10 / e20, e20 / e40);
        assert!((14.0..18.0).contains(&r1), "ratio {r1}");
        assert!((14.0..18.0).contains(&r2), "ratio {r2}");
    }

    #[test]
    fn quartic_solution_is_exact() {
        // ẋ = 4t³ from 0: x(t) = t⁴, integrated exactly (up to rounding) by the non-autonomous
        // form even with a coarse step.
        let mut x = 0.0f64;
        let h = 0.25;
        for i in 0..8 {
            x = rk4_step_t(|t, _x: &f64| 4.0 * t * t * t, i as f64 * h, &x, h);
        }
        assert!((x - 16.0).abs() < 1e-12, "x = {x}");
    }

    #[test]
    fn oscillator_on_vectors_and_arrays_agree() {
        // ẍ = −x as (x, v); one period 2π in 1000 steps returns to (1, 0) to ≈ (h⁴/120)·2π.
        let n = 1000;
        let h = std::f64::consts::TAU / n as f64;
        let mut s = Vector2::new(1.0, 0.0);
        let mut a = [1.0, 0.0];
        for _ in 0..n {
            s = rk4_step(|s: &Vector2<f64>| Vector2::new(s[1], -s[0]), &s, h);
            a = rk4_step(|a: &[f64; 2]| [a[1], -a[0]], &a, h);
        }
        assert!((s - Vector2::new(1.0, 0.0)).norm() < 1e-10, "s = {s}");
        assert_eq!([s[0], s[1]], a);
    }
}
