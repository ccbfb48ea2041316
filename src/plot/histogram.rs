//! Histograms (e.g. isolation times over a batch of seeds).

use std::path::Path;

use plotters::prelude::*;

use super::font::FAMILY;
use super::panels::{PALETTE, TITLE_FONT_PX};
use super::range::{finite_bounds, widened};
use super::{draw_error, prepare, PlotError};

/// Width and height of a histogram image, in pixels.
pub const HISTOGRAM_SIZE_PX: (u32, u32) = (900, 600);

/// Most bins drawn: more would be thinner than a pixel.
const MAX_BINS: usize = 400;

/// Bin counts of the finite `values` over `lo..=hi` (the last bin is closed).
fn bin_counts(values: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<u64> {
    let mut counts = vec![0u64; bins];
    let width = (hi - lo) / bins as f64;
    for v in values.iter().filter(|v| v.is_finite()) {
        let k = (((v - lo) / width).floor().max(0.0) as usize).min(bins - 1);
        counts[k] += 1;
    }
    counts
}

/// Writes a histogram of the finite `values` in `bins` bins (clamped to 1..=400). The caption
/// says how many values were drawn and how many non-finite ones were skipped.
pub fn save_histogram_png(
    path: &Path,
    title: &str,
    x_label: &str,
    values: &[f64],
    bins: usize,
) -> Result<(), PlotError> {
    let (width, height) = HISTOGRAM_SIZE_PX;
    prepare(path, width, height)?;
    let err = draw_error(path);
    let bins = bins.clamp(1, MAX_BINS);
    let finite = values.iter().filter(|v| v.is_finite()).count();
    let skipped = values.len() - finite;
    let (lo, hi) = finite_bounds(values.iter().copied()).unwrap_or((0.0, 1.0));
    let (lo, hi) = widened(lo, hi);
    let counts = bin_counts(values, lo, hi, bins);
    let top = counts.iter().copied().max().unwrap_or(0).max(1) as f64 * 1.1;

    let caption = match skipped {
        0 => format!("{title} (n = {finite})"),
        s => format!("{title} (n = {finite}, {s} non-finite skipped)"),
    };
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .caption(caption, (FAMILY, TITLE_FONT_PX))
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(lo..hi, 0.0..top)
        .map_err(&err)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc("count")
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .draw()
        .map_err(&err)?;
    let bin_width = (hi - lo) / bins as f64;
    let bars = counts
        .iter()
        .enumerate()
        .filter(|(_, &c)| c > 0)
        .map(|(k, &c)| {
            let x0 = lo + k as f64 * bin_width;
            Rectangle::new(
                [(x0, 0.0), (x0 + bin_width, c as f64)],
                PALETTE[0].mix(0.8).filled(),
            )
        });
    chart.draw_series(bars).map_err(&err)?;
    root.present().map_err(&err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_cover_every_finite_value_once() {
        let values = [0.0, 0.1, 0.5, 0.99, 1.0, f64::NAN, f64::INFINITY];
        let counts = bin_counts(&values, 0.0, 1.0, 2);
        assert_eq!(counts, vec![2, 3]);
    }
}
