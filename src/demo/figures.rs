//! The demo's PNG figures: Fig. 5 (η̂, the allocation factors, φâ against the simulator's true
//! residual force, from the bridge's estimate log) and Fig. 6 (roll, pitch and yaw attitude
//! error with and without nfft, from the ground truth).

use std::path::{Path, PathBuf};

use super::metrics::attitude_error_deg;
use super::scenario::TruthRow;
use crate::plot::{save_panels_png, Panel, PlotError, Series};
use crate::run::estimate_log::EstimateLogRow;
use crate::run::estimate_plots::{
    save_estimate_pngs, FigureContext, FIGURE_WIDTH_PX, PANEL_HEIGHT_PX,
};

fn t_s(r: &TruthRow) -> f64 {
    r.time_us as f64 * 1e-6
}

/// The span where the simulated failure was active, seconds (first to last row with it on).
pub fn failure_window_s(truth: &[TruthRow]) -> Option<(f64, f64)> {
    let first = truth.iter().find(|r| r.failure_active)?;
    let last = truth.iter().rev().find(|r| r.failure_active)?;
    Some((t_s(first), t_s(last)))
}

/// The simulator's true residual aerodynamic force, NED, N, over time.
pub fn true_force(truth: &[TruthRow]) -> Vec<(f64, [f64; 3])> {
    truth
        .iter()
        .map(|r| {
            let f = r.aero_force_ned_n;
            (t_s(r), [f.x, f.y, f.z])
        })
        .collect()
}

/// Fig. 6: one panel per axis, nfft's flight and the baseline's overlaid.
pub fn attitude_error_panels(
    nfft: &[TruthRow],
    baseline: Option<&[TruthRow]>,
    failure_s: Option<(f64, f64)>,
) -> Vec<Panel> {
    let series = |label: &str, truth: &[TruthRow], axis: usize| {
        let points = truth
            .iter()
            .map(|r| {
                let e = attitude_error_deg(r);
                (t_s(r), [e.0, e.1, e.2][axis])
            })
            .collect();
        Series::new(label, points)
    };
    ["roll", "pitch", "yaw"]
        .iter()
        .enumerate()
        .map(|(axis, name)| {
            let mut s = vec![series("nfft", nfft, axis)];
            if let Some(b) = baseline {
                s.push(series("baseline (ArduCopter alone)", b, axis));
            }
            Panel {
                series: s,
                vspans: failure_s.into_iter().collect(),
                ..Panel::new(
                    format!("{name} attitude error"),
                    "simulated time (s)",
                    "error (deg)",
                )
            }
        })
        .collect()
}

/// Writes fig5_eta.png, fig5_allocation.png, fig5_residual_force.png and
/// fig6_attitude_error.png into `dir`; returns their paths.
pub fn save_demo_pngs(
    dir: &Path,
    estimates: &[EstimateLogRow],
    motor_count: usize,
    thresholds: (f64, f64),
    nfft_truth: &[TruthRow],
    baseline_truth: Option<&[TruthRow]>,
) -> Result<Vec<PathBuf>, PlotError> {
    let failure = failure_window_s(nfft_truth);
    let force = true_force(nfft_truth);
    let ctx = FigureContext {
        motor_count,
        zeta: Some(thresholds.0),
        xi: Some(thresholds.1),
        spans_s: failure.into_iter().collect(),
        true_force_ned_n: Some(&force),
    };
    let mut paths = save_estimate_pngs(dir, "fig5_", "nfft demo (Fig. 5)", estimates, &ctx)?;
    let fig6 = dir.join("fig6_attitude_error.png");
    let panels = attitude_error_panels(nfft_truth, baseline_truth, failure);
    save_panels_png(
        &fig6,
        "nfft demo (Fig. 6): attitude error, failure window shaded",
        &panels,
        FIGURE_WIDTH_PX,
        PANEL_HEIGHT_PX * 3 + 40,
    )?;
    paths.push(fig6);
    Ok(paths)
}
