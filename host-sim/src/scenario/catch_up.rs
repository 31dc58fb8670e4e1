//! The tracking law's catch-up, against the certified approach speed (docs/campaign.md §6).
//!
//! A barrier without the braking-distance term is safe at speed only while the vehicle
//! approaches an obstacle no faster than the certified approach speed v_c (docs/math.md §18.2);
//! the governor keeps the *reference* at or below it. But the second-order tracking law turns
//! a tracking error into speed of its own: with e = p − r, while the filter is idle,
//! ë = −k_p e − k_d ė, and Theorem 1's Lyapunov function V = ½k_p‖e‖² + ½‖ė‖² has
//! V̇ = −k_d‖ė‖² ≤ 0, so a vehicle starting at (e₀, ė₀) moves relative to the reference at up to
//! w = √(k_p‖e₀‖² + ‖ė₀‖²) and stays within ρ = √(‖e₀‖² + ‖ė₀‖²/k_p) of it. A campaign found
//! the hierarchical quadrotor (which has no braking term) hitting obstacles at 5–7 m/s against
//! a certified 2.2–2.6 m/s, in two ways, each refused here:
//!
//! - **the start**: a held point far from the start (a step) or a large initial error, closed at
//!   up to w > v_c while an obstacle's basin lies within ρ of the path the reference flies
//!   during the transient (5 time constants of the slowest mode of s² + k_d s + k_p);
//! - **the governor's lag**: the governor lets the vehicle fall behind by up to
//!   `governor.stop_error_m` before it holds the reference (a vehicle the filter holds back at
//!   an obstacle), and a vehicle released from such a lag catches up at up to √k_p·stop_error;
//!   this must not exceed v_c;
//! - **the lag after a stall**: the governor slows the reference gently (at its deceleration,
//!   through its own filter), so a vehicle stalled at an obstacle can lag by its braking
//!   distance beyond the stop error; the catch-up after release must not reach another
//!   obstacle's basin (the spacing (16) extended by that lag, for designs whose catch-up can
//!   outrun v_c).
//!
//! Airframes with the braking term (the DFL quadrotor, the point mass as recommended) are not
//! concerned: their barrier acts as early as the vehicle's own speed requires.

use cbfly_core::barrier::CertLimit;
use cbfly_core::reference::Reference;
use nalgebra::Vector3;

use super::{FieldError, Scenario};

/// The certified approach speed the check holds the catch-up to \[m/s\], when it applies: a
/// second-order tracking law, no braking term, a finite certified speed.
fn certified_speed(s: &Scenario) -> Option<(f64, f64)> {
    let kp = s.file.tracking.kp?;
    if s.safety.options.braking.is_on() || s.obstacles.is_empty() {
        return None;
    }
    let c = s.safety.certificate?;
    (c.limit != CertLimit::SearchBound && c.speed_m_s.is_finite()).then_some((c.speed_m_s, kp))
}

/// The decay rate of the slowest mode of s² + k_d s + k_p \[rad/s\]: the real part of the
/// slower root.
fn slowest_rate_rad_s(kp: f64, kd: f64) -> f64 {
    let disc = kd * kd - 4.0 * kp;
    if disc < 0.0 {
        kd / 2.0
    } else {
        (kd - disc.sqrt()) / 2.0
    }
}

/// Refuses a scenario whose tracking law can outrun the certified approach speed (module
/// header).
pub fn check(s: &Scenario) -> Result<(), FieldError> {
    let Some((v_c, kp)) = certified_speed(s) else {
        return Ok(());
    };
    let start = s.reference.sample(0.0);
    let e0 = Vector3::from(s.file.initial.pos_ned_m) - start.pos_ned_m;
    let de0 = Vector3::from(s.file.initial.vel_ned_m_s) - start.vel_ned_m_s;
    let w = (kp * e0.norm_squared() + de0.norm_squared()).sqrt();
    let rho = (e0.norm_squared() + de0.norm_squared() / kp).sqrt();
    let band = s.file.barrier.blend_band_m2.max(0.0);
    if w > v_c {
        // The reference moves on while the vehicle closes the error: the transient lasts
        // until the slowest mode of ë = −k_p e − k_d ė has decayed, so check the path the
        // reference flies in 5 of its time constants (below 1 % of the start; the governor,
        // which slows the reference for a large error, only shortens that path).
        let kd = s.file.tracking.kd.unwrap_or(0.0);
        let horizon_s = 5.0 / slowest_rate_rad_s(kp, kd).max(1e-3);
        let steps = ((horizon_s / 0.01).ceil() as usize).clamp(1, 100_000);
        for (i, o) in s.obstacles.iter().enumerate() {
            let reach = (o.obstacle.delta1_m2() + band).sqrt();
            let gap = (0..=steps)
                .map(|n| {
                    let t = horizon_s * n as f64 / steps as f64;
                    o.obstacle.offset(&s.reference.sample(t).pos_ned_m).norm()
                })
                .fold(f64::INFINITY, f64::min);
            if gap <= rho + reach {
                return Err(FieldError::new(
                    "initial.pos_ned_m",
                    format!(
                        "the vehicle starts {:.2} m from the reference (a held point far away is \
                         a step), which the tracking law closes at up to sqrt(kp e^2 + e'^2) = \
                         {w:.2} m/s, faster than the certified approach speed {v_c:.2} m/s, and \
                         obstacles[{i}]'s basin is within reach of that transient (along the \
                         reference's path for {horizon_s:.2} s); the barrier \
                         has no braking term to slow it: start closer, or fly a line to the \
                         point (docs/campaign.md)",
                        e0.norm()
                    ),
                ));
            }
        }
    }
    if let Some(g) = &s.safety.governor {
        let stop = s.file.governor.stop_error_m;
        let catch_up = kp.sqrt() * stop;
        if catch_up > v_c {
            let bound = v_c / kp.sqrt();
            return Err(FieldError::new(
                "governor.stop_error_m",
                format!(
                    "the governor lets the vehicle lag by up to {stop} m before it holds the \
                     reference, and the tracking law closes such a lag at up to sqrt(kp) e = \
                     {catch_up:.2} m/s, faster than the certified approach speed {v_c:.2} m/s, \
                     with no braking term to slow it: give governor.stop_error_m <= {bound:.3} \
                     (and governor.slow_error_m below it; docs/campaign.md)"
                ),
            ));
        }
        // A vehicle the filter holds back at one obstacle falls behind the reference until the
        // governor has slowed it: by the stop error, plus the reference's braking distance at
        // the governor's deceleration, plus what it flies while the filter on s catches up
        // (3/λ), from the speed the approach limit allows near an obstacle. Released, it
        // closes that lag at up to √k_p·L: another obstacle whose basin is within L of this
        // one's is within reach of that catch-up.
        let v = if s.safety.approach_limit {
            s.safety.reference_speed_m_s.min(v_c)
        } else {
            s.safety.reference_speed_m_s
        };
        let lag_m = g.stop_error_m + v * v / (2.0 * g.decel_m_s2) + 3.0 * v / g.lambda_rad_s;
        if kp.sqrt() * lag_m > v_c {
            for (i, a) in s.obstacles.iter().enumerate() {
                for (j, b) in s.obstacles.iter().enumerate().skip(i + 1) {
                    let mut gap = a.obstacle.center_ned_m() - b.obstacle.center_ned_m();
                    if a.obstacle.shape() != cbfly_core::barrier::Shape::Sphere
                        || b.obstacle.shape() != cbfly_core::barrier::Shape::Sphere
                    {
                        gap.z = 0.0;
                    }
                    let reach_a = (a.obstacle.delta1_m2() + band).sqrt();
                    let reach_b = (b.obstacle.delta1_m2() + band).sqrt();
                    let between = gap.norm() - reach_a - reach_b;
                    if between < lag_m {
                        return Err(FieldError::new(
                            format!("obstacles[{j}].center_ned_m"),
                            format!(
                                "obstacles[{i}] and obstacles[{j}]: their basins are {between:.2} \
                                 m apart, but a vehicle held back at one can lag the reference by \
                                 up to {lag_m:.2} m (the governor's stop error, its braking \
                                 distance and its filter's lag at {v:.2} m/s) and closes that lag \
                                 at up to sqrt(kp) L = {:.2} m/s, faster than the certified \
                                 approach speed {v_c:.2} m/s, with no braking term to slow it: \
                                 space them by more than {lag_m:.2} m beyond their basins \
                                 (docs/campaign.md)",
                                kp.sqrt() * lag_m
                            ),
                        ));
                    }
                }
            }
        }
    }
    Ok(())
}
