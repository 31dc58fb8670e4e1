//! Draws the bench's [`Chart`]s as SVG (lines and histograms through [`crate::svg`], bars
//! here) and rasterises them with [`crate::png`]. Pure but for the caller's file writes.

use std::fmt::Write;

use super::Chart;
use crate::svg::{Figure, Panel};

const COLORS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
];

/// The chart as an SVG document.
pub fn to_svg(chart: &Chart) -> String {
    match chart {
        Chart::Bars {
            title,
            value_label,
            bars,
            log,
            ..
        } => bars_svg(title, value_label, bars, *log),
        Chart::Histogram {
            title,
            x_label,
            series,
            log_count,
            ..
        } => histogram_svg(title, x_label, series, *log_count),
        Chart::Lines {
            title,
            x_label,
            y_label,
            series,
            ..
        } => {
            let mut p = Panel::new(title, x_label, y_label, false);
            p.legend_outside = series.len() > 1;
            for (i, (name, pts)) in series.iter().enumerate() {
                p.line(pts, COLORS[i % COLORS.len()], false, Some(name));
            }
            let width = 640.0 + if p.legend_outside { 160.0 } else { 0.0 };
            Figure {
                panels: vec![p],
                height: 380.0,
                panel_width: width,
            }
            .to_svg()
        }
    }
}

/// The chart as PNG bytes.
pub fn to_png(chart: &Chart) -> Result<Vec<u8>, String> {
    crate::png::svg_to_png(&to_svg(chart), 1.5)
}

/// Step outlines of each series' histogram over common bins (40 between the 0.1th and
/// 99.9th percentile of all samples, the rest clamped into the end bins, so a few outliers do
/// not squash the plot; the title's series names carry their max).
fn histogram_svg(title: &str, x_label: &str, series: &[(String, Vec<f64>)], log: bool) -> String {
    const BINS: usize = 40;
    let mut all: Vec<f64> = series
        .iter()
        .flat_map(|(_, s)| s.iter().copied())
        .filter(|v| v.is_finite())
        .collect();
    all.sort_by(f64::total_cmp);
    let lo = super::stats::quantile_sorted(&all, 0.001).unwrap_or(0.0);
    let hi = super::stats::quantile_sorted(&all, 0.999).unwrap_or(1.0);
    let hi = if hi > lo { hi } else { lo + 1.0 };
    let width = (hi - lo) / BINS as f64;
    let y_label = if log { "log10(1 + count)" } else { "count" };
    let mut p = Panel::new(title, x_label, y_label, false);
    p.legend_outside = true;
    for (i, (name, samples)) in series.iter().enumerate() {
        let mut counts = [0usize; BINS];
        for &v in samples.iter().filter(|v| v.is_finite()) {
            let k = (((v - lo) / width).floor().max(0.0) as usize).min(BINS - 1);
            counts[k] += 1;
        }
        let mut pts = Vec::with_capacity(2 * BINS + 2);
        pts.push((lo, 0.0));
        for (k, &c) in counts.iter().enumerate() {
            let y = if log {
                (1.0 + c as f64).log10()
            } else {
                c as f64
            };
            pts.push((lo + k as f64 * width, y));
            pts.push((lo + (k + 1) as f64 * width, y));
        }
        pts.push((hi, 0.0));
        p.line(&pts, COLORS[i % COLORS.len()], false, Some(name));
    }
    Figure {
        panels: vec![p],
        height: 380.0,
        panel_width: 860.0,
    }
    .to_svg()
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Horizontal bars with their values written at the end; "not measured" for `None`.
fn bars_svg(title: &str, value_label: &str, bars: &[(String, Option<f64>)], log: bool) -> String {
    let label_w = 10.0 + 6.8 * bars.iter().map(|b| b.0.chars().count()).max().unwrap_or(4) as f64;
    let plot_w = 460.0;
    let value_w = 120.0;
    let row_h = 26.0;
    let top = 40.0;
    let width = label_w + plot_w + value_w;
    let height = top + row_h * bars.len() as f64 + 46.0;
    let vals: Vec<f64> = bars
        .iter()
        .filter_map(|b| b.1)
        .filter(|v| *v > 0.0)
        .collect();
    let max = vals.iter().copied().fold(0.0, f64::max).max(1e-12);
    let min = vals.iter().copied().fold(f64::INFINITY, f64::min).min(max);
    // Log axis: from a decade below the smallest value to the largest.
    let lo_log = (min.log10().floor() - 0.0).min(max.log10() - 1.0);
    let scale = |v: f64| -> f64 {
        if log {
            ((v.log10() - lo_log) / (max.log10() - lo_log)).clamp(0.0, 1.0) * plot_w
        } else {
            (v / max).clamp(0.0, 1.0) * plot_w
        }
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(out, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        out,
        r#"<text x="{}" y="22" font-size="14" text-anchor="middle">{}</text>"#,
        width / 2.0,
        escape(title)
    );
    for (i, (label, v)) in bars.iter().enumerate() {
        let y = top + row_h * i as f64;
        let _ = writeln!(
            out,
            r#"<text x="{}" y="{}" text-anchor="end">{}</text>"#,
            label_w - 6.0,
            y + row_h * 0.62,
            escape(label)
        );
        match v {
            Some(v) if *v > 0.0 => {
                let w = scale(*v).max(1.0);
                let _ = writeln!(
                    out,
                    r#"<rect x="{label_w}" y="{}" width="{w}" height="{}" fill="{}"/>"#,
                    y + 4.0,
                    row_h - 8.0,
                    COLORS[i % COLORS.len()]
                );
                let _ = writeln!(
                    out,
                    r#"<text x="{}" y="{}">{}</text>"#,
                    label_w + w + 6.0,
                    y + row_h * 0.62,
                    escape(&super::stats::fmt(
                        Some(*v),
                        if *v >= 100.0 { 0 } else { 2 }
                    ))
                );
            }
            _ => {
                let _ = writeln!(
                    out,
                    r##"<text x="{}" y="{}" fill="#888">not measured</text>"##,
                    label_w + 6.0,
                    y + row_h * 0.62
                );
            }
        }
    }
    let axis_y = top + row_h * bars.len() as f64 + 6.0;
    let _ = writeln!(
        out,
        r#"<line x1="{label_w}" y1="{axis_y}" x2="{}" y2="{axis_y}" stroke="black"/>"#,
        label_w + plot_w
    );
    let _ = writeln!(
        out,
        r#"<text x="{}" y="{}" text-anchor="middle">{}{}</text>"#,
        label_w + plot_w / 2.0,
        axis_y + 30.0,
        escape(value_label),
        if log { " (log scale)" } else { "" }
    );
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_chart_kind_renders_to_a_png() {
        let charts = [
            Chart::Bars {
                file: "a.png".into(),
                title: "t & <u>".into(),
                value_label: "ticks/s".into(),
                bars: vec![
                    ("x".into(), Some(10.0)),
                    ("y".into(), None),
                    ("z".into(), Some(1e5)),
                ],
                log: true,
            },
            Chart::Histogram {
                file: "b.png".into(),
                title: "h".into(),
                x_label: "µs".into(),
                series: vec![("a".into(), vec![1.0, 2.0, 2.5, 9.0]), ("b".into(), vec![])],
                log_count: true,
            },
            Chart::Lines {
                file: "c.png".into(),
                title: "l".into(),
                x_label: "n".into(),
                y_label: "ns".into(),
                series: vec![("s".into(), vec![(1.0, 2.0), (2.0, 3.0)])],
            },
        ];
        for c in &charts {
            let svg = to_svg(c);
            assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
            let png = to_png(c).unwrap();
            assert_eq!(&png[1..4], b"PNG");
        }
        // The bar chart says which bar was not measured, and escapes its title.
        let svg = to_svg(&charts[0]);
        assert!(svg.contains("not measured") && svg.contains("t &amp; &lt;u&gt;"));
    }
}
