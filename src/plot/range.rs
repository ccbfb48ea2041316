//! Axis ranges and line segments that survive NaN, infinities, empty data and flat data.

use super::Panel;

/// Finite, increasing `(lo, hi)`: a flat or empty range is widened so plotters can map it.
pub(super) fn widened(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) || lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    // The widening is relative to the magnitude so that 1e6 ± tiny noise still shows an axis.
    let min_span = 1e-9_f64.max(hi.abs().max(lo.abs()) * 1e-6);
    if span < min_span {
        let half = (lo.abs() * 0.1).max(0.5);
        return (lo - half, hi + half);
    }
    (lo, hi)
}

/// `(lo, hi)` of the finite values, `None` if there are none.
pub(super) fn finite_bounds(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

fn with_margin((lo, hi): (f64, f64), fraction: f64) -> (f64, f64) {
    let pad = (hi - lo) * fraction;
    (lo - pad, hi + pad)
}

/// The x axis: every finite x of the series (a gap in y still spans its time), and the
/// shaded spans.
pub(super) fn x_range(panel: &Panel) -> (f64, f64) {
    let xs = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .chain(panel.vspans.iter().flat_map(|&(a, b)| [a, b]));
    let (lo, hi) = finite_bounds(xs).unwrap_or((0.0, 1.0));
    widened(lo, hi)
}

/// The y axis: the panel's fixed range if it has a usable one, else the data and the
/// threshold lines with a 5 % margin.
pub(super) fn y_range(panel: &Panel) -> (f64, f64) {
    if let Some((lo, hi)) = panel.y_range {
        if lo.is_finite() && hi.is_finite() && lo < hi {
            return (lo, hi);
        }
    }
    let ys = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().filter(|p| p.0.is_finite()).map(|p| p.1))
        .chain(panel.hlines.iter().map(|h| h.0));
    let (lo, hi) = finite_bounds(ys).unwrap_or((0.0, 1.0));
    with_margin(widened(lo, hi), 0.05)
}

/// Splits a polyline at every non-finite point (a gap in the data stays a gap in the plot) and
/// clamps y into `y_lo..=y_hi` so a fixed axis never draws over the labels.
pub(super) fn finite_segments(points: &[(f64, f64)], y_lo: f64, y_hi: f64) -> Vec<Vec<(f64, f64)>> {
    let mut segments = Vec::new();
    let mut current = Vec::new();
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
            current.push((x, y.clamp(y_lo, y_hi)));
        } else if !current.is_empty() {
            segments.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        segments.push(current);
    }
    segments
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_and_empty_ranges_are_widened() {
        assert_eq!(widened(3.0, 3.0), (2.5, 3.5));
        assert_eq!(widened(f64::NAN, 1.0), (0.0, 1.0));
        assert_eq!(widened(2.0, 1.0), (0.0, 1.0));
        let (lo, hi) = widened(1e6, 1e6);
        assert!(lo < 1e6 && hi > 1e6);
        assert_eq!(widened(0.0, 2.0), (0.0, 2.0));
    }

    #[test]
    fn nan_splits_a_line_and_infinities_are_skipped() {
        let pts = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (3.0, 5.0),
            (f64::INFINITY, 1.0),
        ];
        let segs = finite_segments(&pts, 0.0, 4.0);
        assert_eq!(segs, vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 4.0)]]);
        assert_eq!(
            finite_bounds([f64::NAN, 2.0, -1.0, f64::NEG_INFINITY]),
            Some((-1.0, 2.0))
        );
        assert_eq!(finite_bounds([f64::NAN]), None);
    }
}
