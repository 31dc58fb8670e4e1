//! A small SVG plotter for the pictures of a run: panels side by side, each with axes, ticks,
//! lines, circles and a legend. Pure: it builds a string; the caller writes it.

use std::fmt::Write;

/// Something drawn in a panel, in data coordinates.
#[derive(Debug, Clone)]
pub enum Item {
    /// A polyline.
    Line {
        /// The points (x, y).
        points: Vec<(f64, f64)>,
        /// Stroke colour, e.g. `"#1f77b4"`.
        color: &'static str,
        /// Stroke width in pixels.
        width: f64,
        /// Dashed stroke.
        dashed: bool,
        /// Legend entry.
        label: Option<String>,
    },
    /// A circle of radius `r` (data units; panels with circles should use equal aspect).
    Circle {
        /// Centre (x, y).
        center: (f64, f64),
        /// Radius.
        r: f64,
        /// Fill colour (`"none"` for none).
        fill: &'static str,
        /// Stroke colour.
        stroke: &'static str,
        /// Dashed stroke.
        dashed: bool,
    },
}

/// One plot: a title, axis labels, ranges and items.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Title above the plot.
    pub title: String,
    /// Label of the horizontal axis.
    pub x_label: String,
    /// Label of the vertical axis.
    pub y_label: String,
    /// Items, drawn in order.
    pub items: Vec<Item>,
    /// Same scale on both axes (for maps).
    pub equal_aspect: bool,
    /// A fixed vertical range instead of the data's.
    pub y_range: Option<(f64, f64)>,
    /// The legend right of the plot, in a margin as wide as its labels (instead of inside
    /// the plot's top right corner).
    pub legend_outside: bool,
}

impl Panel {
    /// An empty panel.
    pub fn new(title: &str, x_label: &str, y_label: &str, equal_aspect: bool) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            items: Vec::new(),
            equal_aspect,
            y_range: None,
            legend_outside: false,
        }
    }

    /// Adds a polyline, keeping at most `max_points` of `points` (evenly strided).
    pub fn line(
        &mut self,
        points: &[(f64, f64)],
        color: &'static str,
        dashed: bool,
        label: Option<&str>,
    ) {
        const MAX_POINTS: usize = 2000;
        let stride = points.len().div_ceil(MAX_POINTS).max(1);
        let mut kept: Vec<(f64, f64)> = points.iter().step_by(stride).copied().collect();
        if let Some(&last) = points.last() {
            if kept.last() != Some(&last) {
                kept.push(last);
            }
        }
        self.items.push(Item::Line {
            points: kept,
            color,
            width: 1.8,
            dashed,
            label: label.map(str::to_string),
        });
    }

    /// Adds a circle.
    pub fn circle(
        &mut self,
        center: (f64, f64),
        r: f64,
        fill: &'static str,
        stroke: &'static str,
        dashed: bool,
    ) {
        self.items.push(Item::Circle {
            center,
            r,
            fill,
            stroke,
            dashed,
        });
    }

    fn bounds(&self) -> (f64, f64, f64, f64) {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let mut take = |x: f64, y: f64| {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        };
        for item in &self.items {
            match item {
                Item::Line { points, .. } => points.iter().for_each(|&(x, y)| take(x, y)),
                Item::Circle { center, r, .. } => {
                    take(center.0 - r, center.1 - r);
                    take(center.0 + r, center.1 + r);
                }
            }
        }
        if !x0.is_finite() {
            return (0.0, 1.0, 0.0, 1.0);
        }
        // A constant (e.g. a vehicle standing on the ground) gets a unit span about its value.
        if x1 - x0 < 1e-9 {
            (x0, x1) = (x0 - 0.5, x1 + 0.5);
        }
        if y1 - y0 < 1e-9 {
            (y0, y1) = (y0 - 0.5, y1 + 0.5);
        }
        let pad_x = 0.04 * (x1 - x0).max(1e-9);
        let pad_y = 0.06 * (y1 - y0).max(1e-9);
        match self.y_range {
            Some((lo, hi)) => (x0 - pad_x, x1 + pad_x, lo, hi),
            None => (x0 - pad_x, x1 + pad_x, y0 - pad_y, y1 + pad_y),
        }
    }

    /// The width of the legend outside the plot \[px\] (0 when it is inside): a line
    /// sample, a gap and the longest label at about 6.5 px a character.
    fn legend_width(&self) -> f64 {
        if !self.legend_outside {
            return 0.0;
        }
        let longest = self
            .items
            .iter()
            .filter_map(|i| match i {
                Item::Line { label, .. } => label.as_ref().map(|l| l.chars().count()),
                Item::Circle { .. } => None,
            })
            .max();
        longest.map_or(0.0, |n| 44.0 + 6.5 * n as f64)
    }
}

/// Panels side by side.
#[derive(Debug, Clone)]
pub struct Figure {
    /// The panels, left to right.
    pub panels: Vec<Panel>,
    /// Height of the figure in pixels; each panel is `panel_width` wide.
    pub height: f64,
    /// Width of one panel in pixels.
    pub panel_width: f64,
}

/// A "nice" tick step (1, 2 or 5 × 10ᵏ) giving about `target` ticks over `span`.
fn tick_step(span: f64, target: f64) -> f64 {
    let raw = span / target;
    let magnitude = 10f64.powf(raw.log10().floor());
    let norm = raw / magnitude;
    let nice = if norm < 1.5 {
        1.0
    } else if norm < 3.5 {
        2.0
    } else if norm < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * magnitude
}

fn format_tick(v: f64, step: f64) -> String {
    // Ticks are multiples of the step: snap rounding residue (and −0) to zero.
    let v = if v.abs() < 1e-9 * step { 0.0 } else { v };
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    format!("{v:.decimals$}")
}

impl Figure {
    /// The SVG document.
    pub fn to_svg(&self) -> String {
        let width = self.width();
        let mut out = String::new();
        let _ = writeln!(
            out,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{h}" viewBox="0 0 {width} {h}" font-family="sans-serif" font-size="12">"#,
            h = self.height
        );
        let _ = writeln!(out, r#"<rect width="100%" height="100%" fill="white"/>"#);
        self.draw_panels(&mut out, "clip");
        out.push_str("</svg>\n");
        out
    }

    /// Width of the figure in pixels.
    pub fn width(&self) -> f64 {
        self.panel_width * self.panels.len() as f64
    }

    /// Figures stacked top to bottom in one SVG document, as wide as the widest.
    pub fn stack_to_svg(rows: &[Figure]) -> String {
        let width = rows.iter().map(Figure::width).fold(0.0, f64::max);
        let height: f64 = rows.iter().map(|f| f.height).sum();
        let mut out = String::new();
        let _ = writeln!(
            out,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(out, r#"<rect width="100%" height="100%" fill="white"/>"#);
        let mut top = 0.0;
        for (k, row) in rows.iter().enumerate() {
            let _ = writeln!(out, r#"<g transform="translate(0 {top})">"#);
            row.draw_panels(&mut out, &format!("clip-row{k}-"));
            let _ = writeln!(out, "</g>");
            top += row.height;
        }
        out.push_str("</svg>\n");
        out
    }

    /// Every panel, left to right; `clip_prefix` makes the clip paths' ids unique in the
    /// document.
    fn draw_panels(&self, out: &mut String, clip_prefix: &str) {
        for (i, panel) in self.panels.iter().enumerate() {
            self.draw_panel(out, panel, i as f64 * self.panel_width, clip_prefix);
        }
    }

    fn draw_panel(&self, out: &mut String, panel: &Panel, left: f64, clip_prefix: &str) {
        let legend_w = panel.legend_width();
        let (ml, mr, mt, mb) = (58.0, 16.0 + legend_w, 30.0, 44.0);
        let (pw, ph) = (self.panel_width - ml - mr, self.height - mt - mb);
        let (mut x0, mut x1, mut y0, mut y1) = panel.bounds();
        if panel.equal_aspect {
            // Widen the range that is too narrow for the pixel aspect.
            let (sx, sy) = ((x1 - x0) / pw, (y1 - y0) / ph);
            if sx > sy {
                let grow = (sx * ph - (y1 - y0)) / 2.0;
                y0 -= grow;
                y1 += grow;
            } else {
                let grow = (sy * pw - (x1 - x0)) / 2.0;
                x0 -= grow;
                x1 += grow;
            }
        }
        let px = |x: f64| left + ml + (x - x0) / (x1 - x0) * pw;
        let py = |y: f64| mt + ph - (y - y0) / (y1 - y0) * ph;
        let scale = pw / (x1 - x0);

        let _ = writeln!(
            out,
            r#"<text x="{}" y="18" text-anchor="middle" font-size="14" font-weight="bold">{}</text>"#,
            left + ml + pw / 2.0,
            panel.title
        );
        // Ticks and grid.
        let xs = tick_step(x1 - x0, 6.0);
        let mut t = (x0 / xs).ceil() * xs;
        while t <= x1 {
            let x = px(t);
            let _ = writeln!(
                out,
                r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#e6e6e6"/>"##,
                mt,
                mt + ph
            );
            let _ = writeln!(
                out,
                r#"<text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
                mt + ph + 16.0,
                format_tick(t, xs)
            );
            t += xs;
        }
        let ys = tick_step(y1 - y0, 6.0);
        let mut t = (y0 / ys).ceil() * ys;
        while t <= y1 {
            let y = py(t);
            let _ = writeln!(
                out,
                r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#e6e6e6"/>"##,
                left + ml,
                left + ml + pw
            );
            let _ = writeln!(
                out,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#,
                left + ml - 6.0,
                y + 4.0,
                format_tick(t, ys)
            );
            t += ys;
        }
        let _ = writeln!(
            out,
            r##"<rect x="{:.1}" y="{mt}" width="{pw:.1}" height="{ph:.1}" fill="none" stroke="#444"/>"##,
            left + ml
        );
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            left + ml + pw / 2.0,
            self.height - 8.0,
            panel.x_label
        );
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" transform="rotate(-90 {:.1} {:.1})">{}</text>"#,
            left + 14.0,
            mt + ph / 2.0,
            left + 14.0,
            mt + ph / 2.0,
            panel.y_label
        );

        // Items, clipped to the plot area.
        let clip = format!("{clip_prefix}{}", left as i64);
        let _ = writeln!(
            out,
            r#"<clipPath id="{clip}"><rect x="{:.1}" y="{mt}" width="{pw:.1}" height="{ph:.1}"/></clipPath>"#,
            left + ml
        );
        let _ = writeln!(out, r#"<g clip-path="url(#{clip})">"#);
        let mut legend = Vec::new();
        for item in &panel.items {
            match item {
                Item::Line {
                    points,
                    color,
                    width,
                    dashed,
                    label,
                } => {
                    // A point that is not finite (not measured) breaks the line: the next
                    // finite one starts a new subpath.
                    let mut d = String::new();
                    let mut pen_down = false;
                    for &(x, y) in points {
                        if x.is_finite() && y.is_finite() {
                            let _ = write!(
                                d,
                                "{}{:.1},{:.1} ",
                                if pen_down { "L" } else { "M" },
                                px(x),
                                py(y)
                            );
                            pen_down = true;
                        } else {
                            pen_down = false;
                        }
                    }
                    let dash = if *dashed {
                        r#" stroke-dasharray="6 4""#
                    } else {
                        ""
                    };
                    let _ = writeln!(
                        out,
                        r#"<path d="{d}" fill="none" stroke="{color}" stroke-width="{width}"{dash}/>"#
                    );
                    if let Some(l) = label {
                        legend.push((l.clone(), *color, *dashed));
                    }
                }
                Item::Circle {
                    center,
                    r,
                    fill,
                    stroke,
                    dashed,
                } => {
                    let dash = if *dashed {
                        r#" stroke-dasharray="4 3""#
                    } else {
                        ""
                    };
                    let _ = writeln!(
                        out,
                        r#"<circle cx="{:.1}" cy="{:.1}" r="{:.1}" fill="{fill}" fill-opacity="0.55" stroke="{stroke}"{dash}/>"#,
                        px(center.0),
                        py(center.1),
                        r * scale
                    );
                }
            }
        }
        let _ = writeln!(out, "</g>");
        // Legend, top right inside the plot (or right of it).
        for (k, (label, color, dashed)) in legend.iter().enumerate() {
            let y = mt + 16.0 + 16.0 * k as f64;
            let x = if panel.legend_outside {
                left + ml + pw + 16.0
            } else {
                left + ml + pw - 150.0
            };
            let dash = if *dashed {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            };
            let _ = writeln!(
                out,
                r#"<line x1="{x:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="{color}" stroke-width="2"{dash}/>"#,
                x + 22.0
            );
            let _ = writeln!(
                out,
                r#"<text x="{:.1}" y="{:.1}">{label}</text>"#,
                x + 28.0,
                y + 4.0
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_steps_are_nice() {
        assert_eq!(tick_step(10.0, 5.0), 2.0);
        assert_eq!(tick_step(40.0, 6.0), 5.0);
        assert!((tick_step(1.2, 6.0) - 0.2).abs() < 1e-12);
    }

    #[test]
    fn a_figure_is_well_formed_svg_with_every_item() {
        let mut p = Panel::new("map", "east [m]", "north [m]", true);
        p.line(
            &[(0.0, 0.0), (1.0, 2.0), (2.0, 1.0)],
            "#d62728",
            false,
            Some("reference"),
        );
        p.circle((1.0, 1.0), 0.5, "#888", "#444", false);
        let f = Figure {
            panels: vec![p.clone(), p],
            height: 300.0,
            panel_width: 400.0,
        };
        let svg = f.to_svg();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<path").count(), 2);
        assert_eq!(svg.matches("<circle").count(), 2);
        assert_eq!(svg.matches(">reference<").count(), 2);
    }

    #[test]
    fn stacked_figures_are_one_document_with_unique_clip_ids() {
        let mut p = Panel::new("row", "x", "y", false);
        p.line(&[(0.0, 0.0), (1.0, 1.0)], "#000", false, None);
        let row = Figure {
            panels: vec![p.clone(), p],
            height: 300.0,
            panel_width: 400.0,
        };
        let svg = Figure::stack_to_svg(&[row.clone(), row]);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<svg").count(), 1);
        assert!(svg.contains(r#"width="800" height="600""#));
        assert!(svg.contains(r#"translate(0 300)"#));
        let ids: Vec<&str> = svg
            .split(r#"<clipPath id=""#)
            .skip(1)
            .map(|s| &s[..s.find('"').unwrap()])
            .collect();
        assert_eq!(ids.len(), 4);
        let mut unique = ids.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), 4, "{ids:?}");
    }

    #[test]
    fn a_legend_outside_sits_right_of_the_plot() {
        let mut p = Panel::new("", "", "", false);
        p.line(
            &[(0.0, 0.0), (1.0, 1.0)],
            "#000",
            false,
            Some("a long label"),
        );
        p.legend_outside = true;
        let f = Figure {
            panels: vec![p],
            height: 300.0,
            panel_width: 400.0,
        };
        let svg = f.to_svg();
        // Plot 58 px from the left, 16 px margin plus 44 + 6.5·12 px of legend on the right.
        let plot_w = 400.0 - 58.0 - 16.0 - 122.0;
        assert!(svg.contains(&format!(r#"width="{plot_w:.1}""#)), "{svg}");
        let legend_x = 58.0 + plot_w + 16.0;
        assert!(
            svg.contains(&format!(r#"<line x1="{legend_x:.1}""#)),
            "{svg}"
        );
    }

    #[test]
    fn long_lines_are_thinned_but_keep_their_end() {
        let points: Vec<(f64, f64)> = (0..10_001).map(|i| (i as f64, 0.0)).collect();
        let mut p = Panel::new("", "", "", false);
        p.line(&points, "#000", false, None);
        let Item::Line { points: kept, .. } = &p.items[0] else {
            unreachable!()
        };
        assert!(kept.len() <= 2001);
        assert_eq!(kept.last(), Some(&(10_000.0, 0.0)));
    }
}
