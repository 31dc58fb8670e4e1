//! The paper's Example 1 in process: a point mass (the double integrator (1)) tracks an ellipse
//! past five static obstacles with the PD law and the filter (9).
//!
//! Parameters from the paper: δ = 0.5, δ₁ = 3, μ = 0.05, k_p = 100, k_d = 30, five obstacles not
//! considered when the path was planned, the mass starting off the trajectory. The paper gives
//! no geometry; this scenario uses an 8 m × 5 m ellipse at 0.25 rad/s (a 25 s lap), two
//! obstacles on the path and three 0.5–0.8 m off it, spaced so that their basins do not overlap
//! (docs/math.md §7), and a start at rest 4.5 m from the reference. The loop is pure: it returns
//! every sample; writing files is the caller's business.

use cbfly_core::barrier::{
    validate_theorem1, BarrierFilter, BarrierGains, Obstacle, ObstacleTable, ParamError,
};
use cbfly_core::reference::ellipse::Ellipse;
use cbfly_core::reference::yaw::YawMode;
use cbfly_core::reference::Reference;
use cbfly_core::tracking::ChainTracking;
use nalgebra::Vector3;

use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

use crate::plant::double_integrator::{DoubleIntegrator, PointMassState};
use crate::svg::{Figure, Panel};

/// Certified clearance δ \[m²\].
pub const DELTA_M2: f64 = 0.5;
/// Working level δ₁ \[m²\].
pub const DELTA1_M2: f64 = 3.0;
/// Barrier coefficient μ of (2).
pub const MU: f64 = 0.05;
/// PD gains (k_p, k_d).
pub const GAINS: (f64, f64) = (100.0, 30.0);

/// How to run the example.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    /// Control and integration step \[s\].
    pub dt_s: f64,
    /// Duration \[s\].
    pub duration_s: f64,
    /// Smooth-junction band b \[m²\] (0 is the paper's hard switch).
    pub blend_band_m2: f64,
}

impl Default for Config {
    /// 1 kHz for 40 s with a 0.5 m² smooth junction.
    fn default() -> Self {
        Self {
            dt_s: 1e-3,
            duration_s: 40.0,
            blend_band_m2: 0.5,
        }
    }
}

/// One sample of the run, at the start of a control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time \[s\].
    pub t_s: f64,
    /// Vehicle position, world NED \[m\].
    pub pos_ned_m: Vector3<f64>,
    /// Vehicle velocity, world NED \[m/s\].
    pub vel_ned_m_s: Vector3<f64>,
    /// Reference position, world NED \[m\].
    pub ref_pos_ned_m: Vector3<f64>,
    /// The applied acceleration \[m/s²\].
    pub command_m_s2: Vector3<f64>,
    /// Distance to the nearest obstacle centre \[m\].
    pub min_distance_m: f64,
    /// min over obstacles of h \[m²\].
    pub min_h_m2: f64,
    /// h of the active obstacle \[m²\].
    pub active_h_m2: f64,
    /// c(u) of the active obstacle.
    pub active_c_applied: f64,
    /// ‖e‖ of the active obstacle \[m\].
    pub active_distance_m: f64,
    /// Whether the command differs from u*.
    pub filter_active: bool,
}

/// The reference: an 8 m × 5 m ellipse centred at the origin at 0.25 rad/s.
pub fn reference() -> Result<Ellipse<f64>, ParamError> {
    Ellipse::new(Vector3::zeros(), 8.0, 5.0, 0.25, 0.0, YawMode::Fixed(0.0))
}

/// The five obstacles: at angles θ on the ellipse, moved radially by an offset.
pub fn obstacles() -> Result<ObstacleTable<f64, 8>, ParamError> {
    let mut table = ObstacleTable::new();
    for (theta, offset) in [
        (0.5f64, 0.0),
        (1.7, 0.5),
        (2.9, -0.5),
        (4.2, 0.0),
        (5.4, 0.8),
    ] {
        let p = Vector3::new(
            (8.0 + offset) * theta.cos(),
            (5.0 + offset) * theta.sin(),
            0.0,
        );
        table.push(Obstacle::sphere(p, DELTA_M2, DELTA1_M2)?)?;
    }
    Ok(table)
}

/// The initial state: at rest 4.5 m from the reference's start.
pub fn initial_state() -> PointMassState {
    PointMassState::at_rest(Vector3::new(4.0, -2.0, 0.0))
}

/// Runs the closed loop and returns every sample (one per step, t = 0 … duration).
pub fn run(config: &Config) -> Result<Vec<Sample>, ParamError> {
    let reference = reference()?;
    let table = obstacles()?;
    let filter = BarrierFilter::new(BarrierGains::order2(MU)?, config.blend_band_m2)?;
    let tracking = ChainTracking::second_order(GAINS.0, GAINS.1)?;
    validate_theorem1(MU, tracking.kp(), tracking.kd())?;

    let steps = (config.duration_s / config.dt_s).round() as usize;
    let mut samples = Vec::with_capacity(steps + 1);
    let mut state = initial_state();
    for k in 0..=steps {
        let t_s = k as f64 * config.dt_s;
        let r = reference.sample(t_s);
        let z = state.chain();
        let out = filter.apply(&z, tracking.command(&r, &z), table.as_slice());
        let d = out.diagnostics;
        // The table is never empty; with a non-finite state there is no active obstacle.
        let (active_h_m2, active_c_applied, active_distance_m) =
            d.active.map_or((f64::NAN, f64::NAN, f64::NAN), |a| {
                (a.h_m2, a.c_applied, a.distance_m)
            });
        let min_distance_m = table
            .as_slice()
            .iter()
            .map(|o| o.offset(&z[0]).norm())
            .fold(f64::INFINITY, f64::min);
        samples.push(Sample {
            t_s,
            pos_ned_m: z[0],
            vel_ned_m_s: z[1],
            ref_pos_ned_m: r.pos_ned_m,
            command_m_s2: out.command,
            min_distance_m,
            min_h_m2: d.min_h_m2.unwrap_or(f64::INFINITY),
            active_h_m2,
            active_c_applied,
            active_distance_m,
            filter_active: d.filter_active,
        });
        state = DoubleIntegrator.step(&state, &out.command, config.dt_s);
    }
    Ok(samples)
}

/// Writes `dir/trajectory.csv` (one row per 10 ms; columns in the header) and `dir/example1.svg`
/// (the trajectory against the reference with the obstacles' clearance and working-level
/// circles, and the distance to the nearest obstacle over time with √δ and √δ₁ marked, as in
/// the paper's Fig. 1). Returns the two paths.
pub fn write_outputs(
    samples: &[Sample],
    config: &Config,
    dir: &Path,
) -> io::Result<(PathBuf, PathBuf)> {
    std::fs::create_dir_all(dir)?;
    // trajectory.csv: one row per 10 ms.
    let every = ((0.01 / config.dt_s).round() as usize).max(1);
    let mut csv = String::from(
        "t_s,north_m,east_m,ref_north_m,ref_east_m,vel_north_m_s,vel_east_m_s,acc_north_m_s2,acc_east_m_s2,min_distance_m,min_h_m2,filter_active\n",
    );
    for s in samples.iter().step_by(every) {
        let _ = writeln!(
            csv,
            "{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4},{:.4},{:.6},{:.6},{}",
            s.t_s,
            s.pos_ned_m.x,
            s.pos_ned_m.y,
            s.ref_pos_ned_m.x,
            s.ref_pos_ned_m.y,
            s.vel_ned_m_s.x,
            s.vel_ned_m_s.y,
            s.command_m_s2.x,
            s.command_m_s2.y,
            s.min_distance_m,
            s.min_h_m2,
            u8::from(s.filter_active)
        );
    }
    let csv_path = dir.join("trajectory.csv");
    std::fs::write(&csv_path, csv)?;

    // The picture: map (east right, north up) and distance over time.
    let mut map = Panel::new(
        "Example 1: trajectory vs reference",
        "east [m]",
        "north [m]",
        true,
    );
    let obstacles =
        obstacles().map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e.to_string()))?;
    for o in obstacles.as_slice() {
        let c = o.center_ned_m();
        map.circle((c.y, c.x), o.delta1_m2().sqrt(), "none", "#999999", true);
        map.circle((c.y, c.x), o.clearance_m(), "#bbbbbb", "#555555", false);
    }
    let reference: Vec<(f64, f64)> = samples
        .iter()
        .map(|s| (s.ref_pos_ned_m.y, s.ref_pos_ned_m.x))
        .collect();
    let trajectory: Vec<(f64, f64)> = samples
        .iter()
        .map(|s| (s.pos_ned_m.y, s.pos_ned_m.x))
        .collect();
    map.line(&reference, "#d62728", false, Some("reference"));
    map.line(&trajectory, "#1f77b4", false, Some("point mass"));

    let mut distance = Panel::new(
        "distance to the nearest obstacle",
        "time [s]",
        "distance [m]",
        false,
    );
    let d: Vec<(f64, f64)> = samples.iter().map(|s| (s.t_s, s.min_distance_m)).collect();
    let t_end = samples.last().map_or(0.0, |s| s.t_s);
    distance.line(&d, "#1f77b4", false, Some("distance"));
    distance.line(
        &[(0.0, DELTA_M2.sqrt()), (t_end, DELTA_M2.sqrt())],
        "#d62728",
        true,
        Some("clearance √δ"),
    );
    distance.line(
        &[(0.0, DELTA1_M2.sqrt()), (t_end, DELTA1_M2.sqrt())],
        "#7f7f7f",
        true,
        Some("working level √δ₁"),
    );
    let d_max = samples.iter().map(|s| s.min_distance_m).fold(0.0, f64::max);
    distance.y_range = Some((0.0, 1.08 * d_max));

    let figure = Figure {
        panels: vec![map, distance],
        height: 420.0,
        panel_width: 520.0,
    };
    let svg_path = dir.join("example1.svg");
    std::fs::write(&svg_path, figure.to_svg())?;

    Ok((csv_path, svg_path))
}
