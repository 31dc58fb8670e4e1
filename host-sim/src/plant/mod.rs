//! Plants: the physical systems the firmware controls, integrated on the host in `f64`.
//!
//! - [`double_integrator::DoubleIntegrator`]: the point mass of the paper's (1) and Example 1.
//! - [`unicycle::Unicycle`]: the differential-drive robot of Example 2, (v, ω) held per step.
//! - [`quadrotor::Quadrotor`]: the 6-DoF rigid-body quadrotor with PX4 quad-X rotors and
//!   first-order motors, for Examples 3 and 4; input the four normalised motor commands.
//! - [`rk4`]: the fixed-step classical Runge–Kutta step the last two use.

pub mod double_integrator;
pub mod quadrotor;
pub mod rk4;
pub mod unicycle;
