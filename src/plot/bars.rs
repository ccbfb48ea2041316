//! Grouped bars (e.g. Table I: one group per axis, one bar per controller).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::font::FAMILY;
use super::panels::{PALETTE, TITLE_FONT_PX};
use super::range::{finite_bounds, widened};
use super::{draw_error, prepare, PlotError};

/// Width and height of a grouped-bar image, in pixels.
pub const BARS_SIZE_PX: (u32, u32) = (1000, 600);

/// Share of a group's slot the bars fill; the rest is the gap between groups.
const GROUP_FILL: f64 = 0.8;

/// Bar labels in order of first appearance: one colour and one legend entry each, shared by
/// every group.
fn bar_labels(groups: &[(String, Vec<(String, f64)>)]) -> Vec<&str> {
    let mut labels: Vec<&str> = Vec::new();
    for (_, bars) in groups {
        for (label, _) in bars {
            if !labels.contains(&label.as_str()) {
                labels.push(label);
            }
        }
    }
    labels
}

/// Writes grouped bars: group `g` sits at x in `[g, g + 1)`, its bars side by side, coloured by
/// bar label. Non-finite values are left out (their slot stays empty).
pub fn save_bars_png(
    path: &Path,
    title: &str,
    y_label: &str,
    groups: &[(String, Vec<(String, f64)>)],
) -> Result<(), PlotError> {
    let (width, height) = BARS_SIZE_PX;
    prepare(path, width, height)?;
    let err = draw_error(path);
    let labels = bar_labels(groups);
    // Bars start at 0, so 0 is always on the axis.
    let values = groups.iter().flat_map(|(_, b)| b.iter().map(|v| v.1));
    let (lo, hi) = finite_bounds(values.chain([0.0])).unwrap_or((0.0, 1.0));
    let (lo, hi) = widened(lo, hi);
    let pad = (hi - lo) * 0.08;
    let (y_lo, y_hi) = (if lo < 0.0 { lo - pad } else { lo }, hi + pad);
    let n_groups = groups.len().max(1) as f64;

    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .caption(title, (FAMILY, TITLE_FONT_PX))
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..n_groups, y_lo..y_hi)
        .map_err(&err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .x_label_formatter(&|_| String::new())
        .y_desc(y_label)
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .draw()
        .map_err(&err)?;

    for (colour_index, label) in labels.iter().enumerate() {
        let colour = PALETTE[colour_index % PALETTE.len()];
        let rects = groups.iter().enumerate().flat_map(|(g, (_, bars))| {
            let bar_width = GROUP_FILL / bars.len().max(1) as f64;
            let left = g as f64 + (1.0 - GROUP_FILL) / 2.0;
            bars.iter()
                .enumerate()
                .filter(|(_, (l, v))| l == label && v.is_finite())
                .map(move |(k, (_, v))| {
                    let x0 = left + k as f64 * bar_width;
                    let v = v.clamp(y_lo, y_hi);
                    Rectangle::new([(x0, 0.0), (x0 + bar_width * 0.92, v)], colour.filled())
                })
        });
        chart
            .draw_series(rects)
            .map_err(&err)?
            .label(*label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
    }
    if !labels.is_empty() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font((FAMILY, 13))
            .draw()
            .map_err(&err)?;
    }
    // Group names under the axis, centred on their group (plotters' own tick labels fall on
    // round numbers, not on group centres).
    let name_style =
        TextStyle::from((FAMILY, 14).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    for (g, (name, _)) in groups.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(g as f64 + 0.5, y_lo));
        root.draw(&Text::new(name.as_str(), (px, py + 8), name_style.clone()))
            .map_err(&err)?;
    }
    root.present().map_err(&err)?;
    Ok(())
}
