//! Plants: the physical systems the firmware controls, integrated on the host in `f64`.
//!
//! - [`double_integrator::DoubleIntegrator`]: the point mass of the paper's (1) and Example 1.
//! - [`unicycle::Unicycle`]: the differential-drive robot of Example 2, (v, ω) held per step.
//! - [`quadrotor::Quadrotor`]: the 6-DoF rigid-body quadrotor with PX4 quad-X rotors and
//!   first-order motors, for Examples 3 and 4; input the four normalised motor commands.
//! - [`rk4`]: the fixed-step classical Runge–Kutta step the last two use.
//! - [`ground`]: the quadrotor's optional ground contact (SITL's landed start).

use std::fmt;

pub mod double_integrator;
pub mod ground;
pub mod quadrotor;
pub mod rk4;
pub mod unicycle;

/// An invalid plant parameter: which field, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParamError {
    /// The parameter struct's field name.
    pub field: &'static str,
    /// What it must be.
    pub reason: &'static str,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.reason)
    }
}

impl std::error::Error for ParamError {}

pub(crate) fn invalid(field: &'static str, reason: &'static str) -> ParamError {
    ParamError { field, reason }
}

/// `x` must be finite and > 0.
pub(crate) fn positive(field: &'static str, x: f64) -> Result<(), ParamError> {
    if !(x > 0.0) || !x.is_finite() {
        return Err(invalid(field, "must be positive and finite"));
    }
    Ok(())
}

/// `x` must be finite and ≥ 0.
pub(crate) fn non_negative(field: &'static str, x: f64) -> Result<(), ParamError> {
    if !(x >= 0.0) || !x.is_finite() {
        return Err(invalid(field, "must be non-negative and finite"));
    }
    Ok(())
}
