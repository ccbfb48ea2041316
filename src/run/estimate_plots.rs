//! The estimate log as PNG figures (the paper's Fig. 5 panels): η̂ per motor with the ζ/ξ
//! thresholds, the allocation's factors per motor, and φâ per NED axis, optionally against a
//! simulator's true residual force. `nfft replay --out` and `nfft demo` both draw these.

use std::path::{Path, PathBuf};

use crate::plot::{save_panels_png, Panel, PlotError, Series};

use super::estimate_log::{EstimateLogRow, FACTOR_COLUMNS};

/// Figure width, pixels; each panel gets [`PANEL_HEIGHT_PX`].
pub const FIGURE_WIDTH_PX: u32 = 1400;
pub const PANEL_HEIGHT_PX: u32 = 380;

/// What the figures show besides the rows.
#[derive(Clone, Debug, Default)]
pub struct FigureContext<'a> {
    /// Motors to draw (the vehicle's count).
    pub motor_count: usize,
    /// ζ and ξ of eq. 24, drawn on the η̂ panels.
    pub zeta: Option<f64>,
    pub xi: Option<f64>,
    /// Shaded spans on every panel, seconds (e.g. the failure window).
    pub spans_s: Vec<(f64, f64)>,
    /// The true residual force, NED, N, at seconds `t`: drawn against φâ when present.
    pub true_force_ned_n: Option<&'a [(f64, [f64; 3])]>,
}

fn t_s(r: &EstimateLogRow) -> f64 {
    r.time_us as f64 * 1e-6
}

fn per_motor(
    rows: &[EstimateLogRow],
    m: usize,
    value: impl Fn(&EstimateLogRow, usize) -> Option<f64>,
) -> Vec<Series> {
    (0..m)
        .map(|i| {
            let points = rows
                .iter()
                .map(|r| (t_s(r), value(r, i).unwrap_or(f64::NAN)))
                .collect();
            Series::new(format!("motor {}", i + 1), points)
        })
        .collect()
}

fn time_panel(title: &str, y_label: &str, ctx: &FigureContext<'_>) -> Panel {
    Panel {
        vspans: ctx.spans_s.clone(),
        ..Panel::new(title, "vehicle time (s)", y_label)
    }
}

/// η̂ before and after eq. 24's shaping, per motor.
pub fn eta_panels(rows: &[EstimateLogRow], ctx: &FigureContext<'_>) -> Vec<Panel> {
    let m = ctx.motor_count;
    let thresholds: Vec<(f64, String)> = [
        (ctx.zeta, "ζ (healthy at or above)"),
        (ctx.xi, "ξ (failed at or below)"),
    ]
    .into_iter()
    .filter_map(|(v, name)| v.map(|v| (v, name.to_string())))
    .collect();
    vec![
        Panel {
            series: per_motor(rows, m, |r, i| Some(r.eta_raw[i])),
            hlines: thresholds,
            y_range: Some((-0.1, 1.2)),
            ..time_panel(
                "effectiveness estimate η̂ (raw, from the ℓ1 program)",
                "eta_raw",
                ctx,
            )
        },
        Panel {
            series: per_motor(rows, m, |r, i| Some(r.eta[i])),
            y_range: Some((-0.1, 1.2)),
            ..time_panel("η̂ shaped by eq. 24 (what the allocation uses)", "eta", ctx)
        },
    ]
}

/// The mixer in effect, one panel per factor (roll, pitch, yaw, throttle), per motor.
pub fn allocation_panels(rows: &[EstimateLogRow], ctx: &FigureContext<'_>) -> Vec<Panel> {
    let m = ctx.motor_count;
    FACTOR_COLUMNS
        .iter()
        .map(|(name, pick)| Panel {
            series: per_motor(rows, m, |r, i| {
                r.table
                    .as_ref()
                    .and_then(|t| t.rows().get(i))
                    .map(|f| f64::from(pick(f)))
            }),
            ..time_panel(&format!("{name} factor of the mixer in effect"), name, ctx)
        })
        .collect()
}

/// φâ per NED axis, with the true residual force when there is one.
pub fn force_panels(rows: &[EstimateLogRow], ctx: &FigureContext<'_>) -> Vec<Panel> {
    ["north", "east", "down"]
        .iter()
        .enumerate()
        .map(|(k, axis)| {
            let mut series = vec![Series::new(
                "φâ (estimate)",
                rows.iter()
                    .map(|r| (t_s(r), r.residual_force_ned_n[k]))
                    .collect(),
            )];
            if let Some(truth) = ctx.true_force_ned_n {
                series.push(Series::new(
                    "simulator's true residual force",
                    truth.iter().map(|(t, f)| (*t, f[k])).collect(),
                ));
            }
            Panel {
                series,
                ..time_panel(&format!("residual force, {axis}"), "force (N)", ctx)
            }
        })
        .collect()
}

fn save(path: PathBuf, title: &str, panels: &[Panel]) -> Result<PathBuf, PlotError> {
    let height = PANEL_HEIGHT_PX * panels.len().max(1) as u32 + 40;
    save_panels_png(&path, title, panels, FIGURE_WIDTH_PX, height)?;
    Ok(path)
}

/// Writes `{prefix}eta.png`, `{prefix}allocation.png` and `{prefix}residual_force.png` into
/// `dir`; returns their paths.
pub fn save_estimate_pngs(
    dir: &Path,
    prefix: &str,
    title: &str,
    rows: &[EstimateLogRow],
    ctx: &FigureContext<'_>,
) -> Result<Vec<PathBuf>, PlotError> {
    Ok(vec![
        save(
            dir.join(format!("{prefix}eta.png")),
            &format!("{title}: motor effectiveness η̂"),
            &eta_panels(rows, ctx),
        )?,
        save(
            dir.join(format!("{prefix}allocation.png")),
            &format!("{title}: allocation factors"),
            &allocation_panels(rows, ctx),
        )?,
        save(
            dir.join(format!("{prefix}residual_force.png")),
            &format!("{title}: residual force φâ"),
            &force_panels(rows, ctx),
        )?,
    ])
}
