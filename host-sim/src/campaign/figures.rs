//! The campaign's picture (histograms.svg / .png): for each figure of results.json, a
//! histogram per airframe over the flown flights, as step lines on shared bins. The tracking
//! error spans orders of magnitude and is binned by its decimal logarithm. The bins end at the
//! 99th percentile; the last holds everything beyond.

use super::results::{FlightsFile, Results, FIGURES};
use crate::svg::{Figure, Panel};

const COLORS: [&str; 4] = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"];
const BINS: usize = 30;

fn title(figure: &str) -> (&'static str, &'static str) {
    match figure {
        "min_clearance_m" => ("min true clearance to a surface", "m"),
        "min_true_h_minus_delta_m2" => ("min true h - delta", "m^2"),
        "clear_tracking_error_max_m" => ("max tracking error where clear", "log10 m"),
        "stall_s" => ("longest stall", "s"),
        _ => ("time with the filter acting", "s"),
    }
}

/// The SVG document.
pub fn histograms(results: &Results, file: &FlightsFile) -> String {
    let airframes: Vec<&String> = results.airframes.keys().collect();
    let mut panels = Vec::new();
    for (name, get) in FIGURES {
        let log = name == "clear_tracking_error_max_m";
        let value = |x: f64| if log { x.max(1e-12).log10() } else { x };
        let per_airframe: Vec<Vec<f64>> = airframes
            .iter()
            .map(|a| {
                file.flights
                    .iter()
                    .filter(|f| &&f.airframe == a)
                    .filter_map(|f| f.flight.as_ref().and_then(get))
                    .map(value)
                    .filter(|x| x.is_finite())
                    .collect()
            })
            .collect();
        // Bins from the smallest value to the 99th percentile of all: the few beyond go into
        // the last bin, so that outliers do not squash the rest into one bar.
        let mut all: Vec<f64> = per_airframe.iter().flatten().copied().collect();
        all.sort_by(f64::total_cmp);
        let lo = all.first().copied().unwrap_or(f64::NAN);
        let hi = all
            .get((all.len() * 99 / 100).min(all.len().saturating_sub(1)))
            .copied()
            .unwrap_or(f64::NAN);
        let (t, unit) = title(name);
        let mut panel = Panel::new(t, unit, "flights", false);
        if lo.is_finite() && hi.is_finite() {
            let width = if hi > lo {
                (hi - lo) / BINS as f64
            } else {
                1.0
            };
            for (i, values) in per_airframe.iter().enumerate() {
                let mut counts = [0usize; BINS];
                for x in values {
                    let b = (((x - lo) / width) as usize).min(BINS - 1);
                    counts[b] += 1;
                }
                let mut points = vec![(lo, 0.0)];
                for (b, c) in counts.iter().enumerate() {
                    let x0 = lo + b as f64 * width;
                    points.push((x0, *c as f64));
                    points.push((x0 + width, *c as f64));
                }
                points.push((lo + BINS as f64 * width, 0.0));
                panel.line(
                    &points,
                    COLORS[i % COLORS.len()],
                    false,
                    Some(airframes[i].as_str()),
                );
            }
        }
        panels.push(panel);
    }
    let rows: Vec<Figure> = panels
        .chunks(3)
        .map(|p| Figure {
            panels: p.to_vec(),
            height: 300.0,
            panel_width: 420.0,
        })
        .collect();
    Figure::stack_to_svg(&rows)
}
