//! PNG plots for the demo, replay and evaluation: stacked time-series panels, histograms and
//! grouped bars, with one shared look.
//!
//! Headless by construction (STACK.md): plotters without its default features, so no fontconfig
//! or freetype, and the one font it uses (DejaVu Sans, `font/LICENSE-DejaVu.txt`) is compiled
//! into the binary. Non-finite points are skipped (a NaN splits a line), empty series are drawn
//! as legend entries only, and degenerate ranges are widened, so no input makes these panic.

mod bars;
mod font;
mod histogram;
mod panels;
mod range;

use std::path::{Path, PathBuf};

pub use bars::{save_bars_png, BARS_SIZE_PX};
pub use histogram::{save_histogram_png, HISTOGRAM_SIZE_PX};
pub use panels::save_panels_png;

/// One line of a panel, with its legend label (an empty label has no legend entry).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// One chart of a stacked figure.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Fixed y axis; points outside it are clamped to its edges. `None`: fitted to the data.
    pub y_range: Option<(f64, f64)>,
    /// Dashed horizontal lines with their legend labels, e.g. the ζ and ξ thresholds.
    pub hlines: Vec<(f64, String)>,
    /// Shaded x spans, e.g. the failure window.
    pub vspans: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
        }
    }
}

impl Panel {
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Self::default()
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{path}: image size {width}x{height} px is out of range (expected {min}..={max} px per side)", path = .path.display())]
    Size {
        path: PathBuf,
        width: u32,
        height: u32,
        min: u32,
        max: u32,
    },
    #[error("{path}: the embedded font (DejaVu Sans) could not be registered", path = .path.display())]
    Font { path: PathBuf },
    #[error("{path}: cannot draw or write the PNG: {message}", path = .path.display())]
    Draw { path: PathBuf, message: String },
}

/// Smallest and largest image side accepted, in pixels: below the minimum the labels overlap
/// the chart, above the maximum one image would take gigabytes.
pub const MIN_SIDE_PX: u32 = 120;
pub const MAX_SIDE_PX: u32 = 16_384;

fn check_size(path: &Path, width: u32, height: u32) -> Result<(), PlotError> {
    let ok = |side: u32| (MIN_SIDE_PX..=MAX_SIDE_PX).contains(&side);
    if ok(width) && ok(height) {
        Ok(())
    } else {
        Err(PlotError::Size {
            path: path.to_path_buf(),
            width,
            height,
            min: MIN_SIDE_PX,
            max: MAX_SIDE_PX,
        })
    }
}

/// Maps a plotters error (generic over the backend) to this module's, naming the file.
fn draw_error<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Font registration plus the size check every entry point starts with.
fn prepare(path: &Path, width: u32, height: u32) -> Result<(), PlotError> {
    check_size(path, width, height)?;
    font::register().map_err(|()| PlotError::Font {
        path: path.to_path_buf(),
    })
}
