//! Order statistics and a least-squares line for the bench's samples. Pure.

/// Summary of a sample set: count, median, p99, max, mean (all `None` when empty).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Number of samples.
    pub n: usize,
    /// Median.
    pub median: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
    /// Largest sample.
    pub max: Option<f64>,
    /// Mean.
    pub mean: Option<f64>,
}

/// The `q`-quantile (0..=1) of `sorted` by the nearest-rank method; `None` when empty.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = (q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// Sorts a copy of `samples` (NaNs dropped) and summarises it.
pub fn summarize(samples: &[f64]) -> Summary {
    let mut s: Vec<f64> = samples.iter().copied().filter(|v| !v.is_nan()).collect();
    s.sort_by(f64::total_cmp);
    let mean = (!s.is_empty()).then(|| s.iter().sum::<f64>() / s.len() as f64);
    Summary {
        n: s.len(),
        median: quantile_sorted(&s, 0.5),
        p99: quantile_sorted(&s, 0.99),
        max: s.last().copied(),
        mean,
    }
}

/// Least-squares line y = intercept + slope·x through `points`; `None` with fewer than two
/// distinct x.
pub fn fit_line(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| {
        let slope = sxy / sxx;
        (my - slope * mx, slope)
    })
}

/// `a / b` when both are measured and `b` is not zero.
pub fn ratio(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) if b != 0.0 => Some(a / b),
        _ => None,
    }
}

/// A figure for a table: `—` when not measured, else with `digits` significant-ish decimals.
pub fn fmt(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(v) if v.is_finite() => {
            let s = format!("{v:.decimals$}");
            group_thousands(&s)
        }
        _ => "—".into(),
    }
}

/// `1234567.5` as `1,234,567.5`.
fn group_thousands(s: &str) -> String {
    let (sign, rest) = s.strip_prefix('-').map_or(("", s), |r| ("-", r));
    let (int, frac) = rest
        .split_once('.')
        .map_or((rest, None), |(i, f)| (i, Some(f)));
    let mut out = String::new();
    for (i, c) in int.chars().enumerate() {
        if i > 0 && (int.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    match frac {
        Some(f) => format!("{sign}{out}.{f}"),
        None => format!("{sign}{out}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let s: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile_sorted(&s, 0.5), Some(50.0));
        assert_eq!(quantile_sorted(&s, 0.99), Some(99.0));
        assert_eq!(quantile_sorted(&s, 1.0), Some(100.0));
        assert_eq!(quantile_sorted(&[], 0.5), None);
        let sum = summarize(&[3.0, f64::NAN, 1.0, 2.0]);
        assert_eq!((sum.n, sum.median, sum.max), (3, Some(2.0), Some(3.0)));
    }

    #[test]
    fn line_fit_recovers_slope_and_intercept() {
        let pts: Vec<(f64, f64)> = (0..10)
            .map(|i| (f64::from(i), 2.5 + 0.75 * f64::from(i)))
            .collect();
        let (b, m) = fit_line(&pts).unwrap();
        assert!((b - 2.5).abs() < 1e-12 && (m - 0.75).abs() < 1e-12);
        assert_eq!(fit_line(&[(1.0, 1.0), (1.0, 2.0)]), None);
    }

    #[test]
    fn formatting_marks_missing_figures() {
        assert_eq!(fmt(None, 1), "—");
        assert_eq!(fmt(Some(f64::NAN), 1), "—");
        assert_eq!(fmt(Some(1234567.25), 1), "1,234,567.2");
        assert_eq!(fmt(Some(-1234.0), 0), "-1,234");
        assert_eq!(ratio(Some(4.0), Some(2.0)), Some(2.0));
        assert_eq!(ratio(Some(4.0), None), None);
    }
}
