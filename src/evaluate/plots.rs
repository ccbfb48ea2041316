//! The PNG figures of the report: Fig. 5 (NFFT's η̂, its mixer factors, φâ against the truth),
//! Fig. 6 (mean attitude error per controller), Fig. 7 (position error), Table I as bars,
//! and the campaign's isolation-time histogram. Drawn with `crate::plot`.

use std::path::Path;

use super::controller::Controller;
use super::evaluation::Evaluation;
use super::paper::{ControllerResult, FailureSet};
use super::EvaluateError;
use crate::plot::{save_bars_png, save_histogram_png, save_panels_png, Panel, Series};
use crate::run::estimate_plots::{save_estimate_pngs, FigureContext};

/// Failure windows of the scenario in route seconds.
fn failure_spans(ev: &Evaluation) -> Vec<(f64, f64)> {
    let d = ev.paper.scenario.lap.failure_duration_s;
    ev.paper
        .scenario
        .onsets_s()
        .into_iter()
        .map(|t| (t, t + d))
        .collect()
}

/// Fig. 5 through the bridge's own estimate figures (`run::estimate_plots`, as `nfft replay`
/// and `nfft demo` draw them): η̂, the allocation's factors, φâ against the true force.
fn fig5(ev: &Evaluation, r: &ControllerResult, dir: &Path) -> Result<Vec<String>, EvaluateError> {
    let settle_s = ev.paper.scenario.settle_s;
    let ctx = FigureContext {
        motor_count: ev.motor_count,
        zeta: Some(ev.zeta),
        xi: Some(ev.xi),
        spans_s: failure_spans(ev)
            .into_iter()
            .map(|(a, b)| (a + settle_s, b + settle_s))
            .collect(),
        true_force_ned_n: Some(&r.true_force_ned_n),
    };
    let motor = r.events.first().map_or(0, |e| e.motor);
    let paths = save_estimate_pngs(
        dir,
        &format!("fig5_nfft_{}_", r.set.key()),
        &format!("Fig. 5: NFFT, motor {motor} failures at 7.5 m/s"),
        &r.estimates,
        &ctx,
    )?;
    Ok(paths
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect())
}

fn fig6(ev: &Evaluation, set: FailureSet, path: &Path) -> Result<(), EvaluateError> {
    let mut panels: Vec<Panel> = ["roll", "pitch", "yaw"]
        .iter()
        .map(|a| {
            Panel::new(
                format!("mean |{a} error| over the failure events"),
                "time after the onset (s)",
                "degrees",
            )
        })
        .collect();
    for r in ev.paper.results.iter().filter(|r| r.set == set) {
        for (k, p) in panels.iter_mut().enumerate() {
            p.series.push(Series::new(
                r.controller.label(),
                r.curves.iter().map(|(t, e)| (*t, e[k])).collect(),
            ));
        }
    }
    panels[2]
        .hlines
        .push((super::metrics::YAW_RECOVERED_DEG, "0.5°".into()));
    save_panels_png(
        path,
        &format!("Fig. 6: attitude error, {} failures at 7.5 m/s", set.key()),
        &panels,
        1200,
        1200,
    )?;
    Ok(())
}

fn fig7(ev: &Evaluation, path: &Path) -> Result<(), EvaluateError> {
    let spans = failure_spans(ev);
    let mut panels: Vec<Panel> = ["north", "east", "down"]
        .iter()
        .map(|a| {
            Panel::new(
                format!("{a} position error, outboard failures"),
                "route time (s)",
                "m",
            )
        })
        .collect();
    for r in ev
        .paper
        .results
        .iter()
        .filter(|r| r.set == FailureSet::Outboard)
    {
        for (k, p) in panels.iter_mut().enumerate() {
            p.series.push(Series::new(
                r.controller.label(),
                r.position_error.iter().map(|(t, e)| (*t, e[k])).collect(),
            ));
            p.vspans = spans.clone();
        }
    }
    save_panels_png(
        path,
        "Fig. 7(a): position error at 7.5 m/s",
        &panels,
        1400,
        1200,
    )?;
    Ok(())
}

fn bars(ev: &Evaluation, dir: &Path, out: &mut Vec<String>) -> Result<(), EvaluateError> {
    let by_controller =
        |f: &dyn Fn(&ControllerResult) -> f64, set: FailureSet| -> Vec<(String, f64)> {
            ev.paper
                .results
                .iter()
                .filter(|r| r.set == set)
                .map(|r| (r.controller.label().to_string(), f(r)))
                .collect()
        };
    for set in FailureSet::ALL {
        let groups: Vec<(String, Vec<(String, f64)>)> = vec![
            ("roll".into(), by_controller(&|r| r.table.roll.mean, set)),
            ("pitch".into(), by_controller(&|r| r.table.pitch.mean, set)),
            ("yaw".into(), by_controller(&|r| r.table.yaw.mean, set)),
        ];
        let name = format!("table1_{}.png", set.key());
        save_bars_png(
            &dir.join(&name),
            &format!("Table I: mean peak attitude error, {} failures", set.key()),
            "degrees",
            &groups,
        )?;
        out.push(name);
    }
    let groups: Vec<(String, Vec<(String, f64)>)> = FailureSet::ALL
        .iter()
        .map(|&set| {
            (
                set.key().to_string(),
                by_controller(&|r| r.mean_position_error_m, set),
            )
        })
        .collect();
    save_bars_png(
        &dir.join("fig7_mean_position_error.png"),
        "Fig. 7(b): mean position error over the rectangle",
        "m",
        &groups,
    )?;
    out.push("fig7_mean_position_error.png".into());
    Ok(())
}

/// Writes every plot into `dir`; returns their file names, in report order.
pub fn write_all(ev: &Evaluation, dir: &Path) -> Result<Vec<String>, EvaluateError> {
    let mut out = Vec::new();
    bars(ev, dir, &mut out)?;
    if let Some(r) = ev.paper.get(FailureSet::Outboard, Controller::Nfft) {
        out.extend(fig5(ev, r, dir)?);
    }
    for set in FailureSet::ALL {
        let name = format!("fig6_attitude_{}.png", set.key());
        fig6(ev, set, &dir.join(&name))?;
        out.push(name);
    }
    fig7(ev, &dir.join("fig7_position_error.png"))?;
    out.push("fig7_position_error.png".into());
    let iso: Vec<f64> = ev.campaign.iter().filter_map(|o| o.isolation_s).collect();
    save_histogram_png(
        &dir.join("isolation_histogram.png"),
        "Monte Carlo: onset to confirmed identification (NFFT)",
        "isolation time (s)",
        &iso,
        40,
    )?;
    out.push("isolation_histogram.png".into());
    Ok(out)
}
