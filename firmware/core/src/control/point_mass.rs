//! The point-mass controller of the paper's Example 1: the second-order tracking law of
//! Sect. II, u* = p̈_d + k_d(ṗ_d − ṗ) + k_p(p_d − p), limited in norm, then the closed-form
//! filter (9) (the r = 2 case of (20)) over the obstacle table.
//!
//! The limit on ‖u*‖ is applied before the filter (docs/math.md §10), so the filter's
//! output is still exactly the CBF-QP solution for the limited nominal command; the filtered
//! command itself is not limited, because cutting it would void the barrier guarantee.

use crate::probe::{NoProbe, Stage, StageProbe};
use nalgebra::Vector3;

use crate::barrier::{BarrierFilter, Chain, FilterDiagnostics, Obstacle};
use crate::real::Real;
use crate::reference::ReferenceSample;
use crate::tracking::{clamp_norm, ChainTracking};

/// The point-mass controller: tracking gains, the order-2 filter and the nominal limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMassController<T: Real> {
    tracking: ChainTracking<T, 2>,
    filter: BarrierFilter<T, 2>,
    max_nominal_accel_m_s2: T,
}

/// One step's command and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMassOutput<T: Real> {
    /// The acceleration to apply, world NED \[m/s²\].
    pub accel_ned_m_s2: Vector3<T>,
    /// The nominal command u* after the limit, world NED \[m/s²\].
    pub nominal_ned_m_s2: Vector3<T>,
    /// True when ‖u*‖ was cut to the limit.
    pub nominal_limited: bool,
    /// What the filter saw.
    pub filter: FilterDiagnostics<T>,
}

impl<T: Real> PointMassController<T> {
    /// A controller from its tracking law, filter and the limit on ‖u*‖ \[m/s²\]
    /// (non-positive or infinite: no limit).
    pub fn new(
        tracking: ChainTracking<T, 2>,
        filter: BarrierFilter<T, 2>,
        max_nominal_accel_m_s2: T,
    ) -> Self {
        Self {
            tracking,
            filter,
            max_nominal_accel_m_s2,
        }
    }

    /// The tracking law.
    pub fn tracking(&self) -> &ChainTracking<T, 2> {
        &self.tracking
    }

    /// The filter.
    pub fn filter(&self) -> &BarrierFilter<T, 2> {
        &self.filter
    }

    /// One step for the chain state `z` = (p, ṗ) against `reference`.
    pub fn step(
        &self,
        z: &Chain<T, 2>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
    ) -> PointMassOutput<T> {
        self.step_probed(z, reference, obstacles, &mut NoProbe)
    }

    /// [`step`](Self::step) with stage marks: `probe` hears [`Stage::Filter`] just before the
    /// barrier filter and [`Stage::Law`] right after it. The same computation, bit for bit.
    pub fn step_probed<P: StageProbe>(
        &self,
        z: &Chain<T, 2>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
        probe: &mut P,
    ) -> PointMassOutput<T> {
        let (nominal, nominal_limited) = clamp_norm(
            self.tracking.command(reference, z),
            self.max_nominal_accel_m_s2,
        );
        probe.enter(Stage::Filter);
        let out = self.filter.apply(z, nominal, obstacles);
        probe.enter(Stage::Law);
        PointMassOutput {
            accel_ned_m_s2: out.command,
            nominal_ned_m_s2: nominal,
            nominal_limited,
            filter: out.diagnostics,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::barrier::BarrierGains;

    fn controller(limit: f64) -> PointMassController<f64> {
        PointMassController::new(
            ChainTracking::second_order(100.0, 30.0).unwrap(),
            BarrierFilter::new(BarrierGains::order2(0.05).unwrap(), 0.0).unwrap(),
            limit,
        )
    }

    #[test]
    fn far_from_obstacles_the_command_is_the_limited_pd_law() {
        let c = controller(20.0);
        let r = ReferenceSample::at_rest(Vector3::new(1.0, 0.0, 0.0), 0.0);
        let z = [Vector3::zeros(), Vector3::zeros()];
        let far = [Obstacle::sphere(Vector3::new(50.0, 50.0, 0.0), 0.5, 3.0).unwrap()];
        let out = c.step(&z, &r, &far);
        // u* = k_p · 1 m = 100 m/s², limited to 20 along +north.
        assert!(out.nominal_limited);
        assert!((out.accel_ned_m_s2 - Vector3::new(20.0, 0.0, 0.0)).norm() < 1e-12);
        assert!(!out.filter.filter_active);
        let unlimited = controller(f64::INFINITY).step(&z, &r, &far);
        assert!(!unlimited.nominal_limited);
        assert!((unlimited.accel_ned_m_s2.x - 100.0).abs() < 1e-12);
    }

    #[test]
    fn near_an_obstacle_the_filter_keeps_the_constraint() {
        let c = controller(50.0);
        // Heading straight at an obstacle 1.5 m ahead (h = 2.25 − 0.05·1.5·2 ≤ δ₁ = 3).
        let r = ReferenceSample::at_rest(Vector3::new(5.0, 0.0, 0.0), 0.0);
        let z = [Vector3::zeros(), Vector3::new(2.0, 0.0, 0.0)];
        let obs = [Obstacle::sphere(Vector3::new(1.5, 0.0, 0.0), 0.5, 3.0).unwrap()];
        let out = c.step(&z, &r, &obs);
        let a = out.filter.active.unwrap();
        assert!(out.filter.filter_active);
        assert!(a.c_nominal < 0.0);
        assert!(a.c_applied.abs() < 1e-9, "c(u) = {}", a.c_applied);
    }
}
