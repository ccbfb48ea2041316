//! Stacked time-series panels (the paper's Fig. 5 and Fig. 6 layout).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::font::FAMILY;
use super::range::{finite_segments, x_range, y_range};
use super::{draw_error, prepare, Panel, PlotError};

/// Line colours, in series order (matplotlib's tab10, readable on white and in greyscale print).
pub(super) const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Threshold line colours, distinct from the series'.
const HLINE_COLOURS: [RGBColor; 3] = [RGBColor(0, 0, 0), RGBColor(90, 90, 90), RGBColor(160, 0, 0)];

/// The failure-window shade.
const SPAN_COLOUR: RGBColor = RGBColor(255, 160, 160);

pub(super) const TITLE_FONT_PX: u32 = 22;
const PANEL_TITLE_FONT_PX: u32 = 16;
const LEGEND_FONT_PX: u32 = 12;

/// Draws `panels` stacked top to bottom under `title` (empty: no figure title) and writes a PNG.
pub fn save_panels_png(
    path: &Path,
    title: &str,
    panels: &[Panel],
    width: u32,
    height: u32,
) -> Result<(), PlotError> {
    prepare(path, width, height)?;
    let err = draw_error(path);
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let body = if title.is_empty() {
        root.clone()
    } else {
        root.titled(title, (FAMILY, TITLE_FONT_PX)).map_err(&err)?
    };
    if !panels.is_empty() {
        for (panel, cell) in panels.iter().zip(body.split_evenly((panels.len(), 1))) {
            draw_panel(&cell, panel).map_err(&err)?;
        }
    }
    root.present().map_err(&err)?;
    Ok(())
}

type AreaResult =
    Result<(), DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>>;

fn draw_panel(cell: &DrawingArea<BitMapBackend<'_>, Shift>, panel: &Panel) -> AreaResult {
    let (x_lo, x_hi) = x_range(panel);
    let (y_lo, y_hi) = y_range(panel);
    let mut chart = ChartBuilder::on(cell)
        .margin(8)
        .caption(&panel.title, (FAMILY, PANEL_TITLE_FONT_PX))
        .x_label_area_size(34)
        .y_label_area_size(64)
        .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)?;
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .label_style((FAMILY, LEGEND_FONT_PX))
        .draw()?;

    let spans = panel
        .vspans
        .iter()
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|&(a, b)| {
            let (a, b) = (a.min(b).max(x_lo), a.max(b).min(x_hi));
            Rectangle::new([(a, y_lo), (b, y_hi)], SPAN_COLOUR.mix(0.35).filled())
        });
    chart.draw_series(spans)?;

    let mut labelled = false;
    for (k, (y, label)) in panel.hlines.iter().enumerate() {
        if !y.is_finite() {
            continue;
        }
        let style = HLINE_COLOURS[k % HLINE_COLOURS.len()].stroke_width(1);
        let line = DashedLineSeries::new([(x_lo, *y), (x_hi, *y)], 8, 5, style);
        let drawn = chart.draw_series(line)?;
        if !label.is_empty() {
            labelled = true;
            drawn
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], style));
        }
    }

    for (k, series) in panel.series.iter().enumerate() {
        let style = PALETTE[k % PALETTE.len()].stroke_width(2);
        let segments = finite_segments(&series.points, y_lo, y_hi);
        // An all-NaN or empty series still gets its legend entry, so a missing line is visible
        // as missing rather than silently absent.
        let mut first = true;
        for segment in segments
            .iter()
            .map(Vec::as_slice)
            .chain(std::iter::once(&[][..]).filter(|_| segments.is_empty()))
        {
            let drawn = chart.draw_series(LineSeries::new(segment.iter().copied(), style))?;
            if first && !series.label.is_empty() {
                labelled = true;
                drawn
                    .label(series.label.as_str())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], style));
            }
            first = false;
        }
    }

    if labelled {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font((FAMILY, LEGEND_FONT_PX))
            .draw()?;
    }
    Ok(())
}
