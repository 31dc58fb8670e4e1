//! Plants: the physical systems the firmware controls, integrated on the host in `f64`.
//!
//! - [`double_integrator::DoubleIntegrator`]: the point mass of the paper's (1) and Example 1.

pub mod double_integrator;
