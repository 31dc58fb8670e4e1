//! Writes a run's directory: `summary.json`, `trajectory.csv` and the picture (`run.png`,
//! and the same as `run.svg`). The columns of trajectory.csv are documented in
//! docs/outputs.md; the header names them with their units.

use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

use crate::closed_loop::Record;
use crate::scenario::Scenario;
use crate::svg::{Figure, Panel};

/// The header of trajectory.csv.
pub const CSV_HEADER: &str = "t_s,north_m,east_m,down_m,vel_north_m_s,vel_east_m_s,vel_down_m_s,\
ref_north_m,ref_east_m,ref_down_m,yaw_rad,ref_yaw_rad,tracking_error_m,\
cmd_north,cmd_east,cmd_down,nominal_north,nominal_east,nominal_down,\
nearest_obstacle,obstacle_distance_m,surface_distance_m,min_h_minus_delta_m2,guaranteed_distance_m,\
filter_active,blend_weight,thrust_n,tilt_deg,motor_0,motor_1,motor_2,motor_3,\
speed_m_s,turn_rate_rad_s,nominal_limited,saturated,controller_flags,filter_flags,\
true_h_minus_delta_m2";

/// The files written.
#[derive(Debug, Clone)]
pub struct OutputFiles {
    /// summary.json.
    pub summary: PathBuf,
    /// trajectory.csv.
    pub trajectory: PathBuf,
    /// run.png.
    pub picture_png: PathBuf,
    /// run.svg.
    pub picture_svg: PathBuf,
}

/// trajectory.csv's text: one row per `every` records.
pub fn trajectory_csv(records: &[Record], every: usize) -> String {
    let mut csv = String::with_capacity(records.len() / every.max(1) * 320);
    csv.push_str(CSV_HEADER);
    csv.push('\n');
    for r in records.iter().step_by(every.max(1)) {
        let p = r.pos_ned_m;
        let v = r.vel_ned_m_s;
        let q = r.ref_pos_ned_m;
        let c = r.command_ned;
        let n = r.nominal_ned;
        let _ = writeln!(
            csv,
            "{:.4},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.7},\
             {:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{},{:.6},{:.6},{:.6},{:.6},{},{:.4},{:.5},{:.4},\
             {:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{},{},{},{},{:.6}",
            r.t_s,
            p[0],
            p[1],
            p[2],
            v[0],
            v[1],
            v[2],
            q[0],
            q[1],
            q[2],
            r.yaw_rad,
            r.ref_yaw_rad,
            r.tracking_error_m(),
            c[0],
            c[1],
            c[2],
            n[0],
            n[1],
            n[2],
            r.nearest_obstacle,
            r.obstacle_distance_m,
            r.surface_distance_m,
            r.min_h_minus_delta_m2,
            r.guaranteed_distance_m,
            u8::from(r.filter_active),
            r.blend_weight,
            r.thrust_n,
            r.tilt_deg,
            r.motors[0],
            r.motors[1],
            r.motors[2],
            r.motors[3],
            r.speed_m_s,
            r.turn_rate_rad_s,
            u8::from(r.nominal_limited),
            u8::from(r.saturated),
            r.controller_flags,
            r.filter_flags,
            r.true_min_h_minus_delta_m2
        );
    }
    csv
}

/// The picture of a run (the paper's Figs. 1–2): the trajectory against the reference seen
/// from above with each obstacle's radius, clearance √δ and working level √δ₁; for the
/// quadrotors the altitude over time; and the distance to the nearest obstacle over time
/// with the clearances marked.
pub fn figure(scenario: &Scenario, records: &[Record]) -> Figure {
    // At most ~4000 points per line keeps the SVG small.
    let every = (records.len() / 4000).max(1);
    let pick = || records.iter().step_by(every);
    let mut map = Panel::new(
        &format!("{}: trajectory vs reference", scenario.name()),
        "east [m]",
        "north [m]",
        true,
    );
    for o in &scenario.obstacles {
        let c = o.obstacle.center_ned_m();
        map.circle(
            (c.y, c.x),
            o.obstacle.delta1_m2().sqrt(),
            "none",
            "#999999",
            true,
        );
        map.circle(
            (c.y, c.x),
            o.obstacle.clearance_m(),
            "#dddddd",
            "#777777",
            false,
        );
        map.circle((c.y, c.x), o.radius_m, "#888888", "#333333", false);
    }
    let reference: Vec<(f64, f64)> = pick()
        .map(|r| (r.ref_pos_ned_m[1], r.ref_pos_ned_m[0]))
        .collect();
    let trajectory: Vec<(f64, f64)> = pick().map(|r| (r.pos_ned_m[1], r.pos_ned_m[0])).collect();
    map.line(&reference, "#d62728", false, Some("reference"));
    map.line(
        &trajectory,
        "#1f77b4",
        false,
        Some(scenario.airframe.name()),
    );
    let mut panels = vec![map];

    if scenario.airframe.is_quadrotor() {
        let mut alt = Panel::new("altitude", "time [s]", "altitude [m]", false);
        let r_alt: Vec<(f64, f64)> = pick().map(|r| (r.t_s, -r.ref_pos_ned_m[2])).collect();
        let v_alt: Vec<(f64, f64)> = pick().map(|r| (r.t_s, -r.pos_ned_m[2])).collect();
        alt.line(&r_alt, "#d62728", false, Some("reference"));
        alt.line(&v_alt, "#1f77b4", false, Some("vehicle"));
        panels.push(alt);
    }

    if !scenario.obstacles.is_empty() {
        let mut distance = Panel::new(
            "distance to the nearest obstacle",
            "time [s]",
            "distance [m]",
            false,
        );
        let d: Vec<(f64, f64)> = pick().map(|r| (r.t_s, r.obstacle_distance_m)).collect();
        let t_end = records.last().map_or(0.0, |r| r.t_s);
        distance.line(&d, "#1f77b4", false, Some("distance to centre"));
        // One line per distinct level (most scenarios share them).
        let mut levels: Vec<(f64, &str, &str)> = Vec::new();
        for o in &scenario.obstacles {
            for (value, color, label) in [
                (
                    o.obstacle.delta1_m2().sqrt(),
                    "#7f7f7f",
                    "working level √δ₁",
                ),
                (o.obstacle.clearance_m(), "#ff7f0e", "clearance √δ"),
                (o.radius_m, "#d62728", "obstacle radius"),
            ] {
                if !levels
                    .iter()
                    .any(|(v, _, l)| *l == label && (v - value).abs() < 1e-9)
                {
                    levels.push((value, color, label));
                }
            }
        }
        let mut labelled: Vec<&str> = Vec::new();
        for (value, color, label) in levels {
            let legend = (!labelled.contains(&label)).then_some(label);
            labelled.push(label);
            distance.line(&[(0.0, value), (t_end, value)], color, true, legend);
        }
        // Up to the farthest distance flown, but at most 4 working levels: far from every
        // obstacle the distance says nothing, and the clearances must stay readable.
        let d_max = d.iter().map(|p| p.1).fold(0.0, f64::max);
        let level_max = scenario
            .obstacles
            .iter()
            .map(|o| o.obstacle.delta1_m2().sqrt())
            .fold(0.0, f64::max);
        let top = d_max.min(4.0 * level_max).max(1e-3);
        distance.y_range = Some((0.0, 1.08 * top));
        panels.push(distance);
    }
    Figure {
        panels,
        height: 420.0,
        panel_width: 480.0,
    }
}

/// Writes the run's files into `dir` (created if needed). `summary` is a [`crate::summary::Summary`], or
/// what `cbfly-sim sitl` makes of one (its JSON with the figures it did not measure as null).
pub fn write_run<S: serde::Serialize + ?Sized>(
    dir: &Path,
    scenario: &Scenario,
    records: &[Record],
    summary: &S,
) -> io::Result<OutputFiles> {
    std::fs::create_dir_all(dir)?;
    let files = OutputFiles {
        summary: dir.join("summary.json"),
        trajectory: dir.join("trajectory.csv"),
        picture_png: dir.join("run.png"),
        picture_svg: dir.join("run.svg"),
    };
    let json = serde_json::to_string_pretty(summary).map_err(io::Error::other)?;
    std::fs::write(&files.summary, json + "\n")?;
    std::fs::write(
        &files.trajectory,
        trajectory_csv(records, scenario.csv_every),
    )?;
    let svg = figure(scenario, records).to_svg();
    std::fs::write(&files.picture_svg, &svg)?;
    let png = crate::png::svg_to_png(&svg, 1.5).map_err(io::Error::other)?;
    std::fs::write(&files.picture_png, png)?;
    Ok(files)
}
