//! What `nfft evaluate` writes: the `--json` object (keys as issue #8 names them), the
//! markdown report with the paper's numbers beside ours, and the CSV data behind each figure.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::{json, Map, Value};

use super::controller::Controller;
use super::evaluation::{Acceptance, Evaluation};
use super::metrics::MaxMean;
use super::paper::{
    paper_position_error_ratio, paper_table1, FailureSet, PAPER_NFFT_YAW_RECOVERY_S,
};
use super::EvaluateError;
use crate::run::estimate_log;

fn max_mean(m: &MaxMean) -> Value {
    json!({"max": m.max, "mean": m.mean})
}

/// The `--json` object: `table1`, `mean_position_error_m`, `monte_carlo` (the keys),
/// then `scenario` (isolation and yaw recovery per controller) and `acceptance`.
pub fn json(ev: &Evaluation) -> Value {
    let mut table1 = Map::new();
    let mut scenario = Map::new();
    for set in FailureSet::ALL {
        let mut rows = Map::new();
        let mut extra = Map::new();
        for r in ev.paper.results.iter().filter(|r| r.set == set) {
            rows.insert(
                r.controller.key().into(),
                json!({
                    "roll": max_mean(&r.table.roll),
                    "pitch": max_mean(&r.table.pitch),
                    "yaw": max_mean(&r.table.yaw),
                }),
            );
            extra.insert(
                r.controller.key().into(),
                json!({
                    "mean_position_error_m": r.mean_position_error_m,
                    "isolation_s": max_mean(&r.isolation_s),
                    "events": r.events.len(),
                    "events_isolated": r.events_isolated,
                    "yaw_recovery_s": r.yaw_recovery_s,
                    "yaw_settled_s": r.yaw_settled_s,
                }),
            );
        }
        table1.insert(set.key().into(), Value::Object(rows));
        scenario.insert(set.key().into(), Value::Object(extra));
    }
    let mut position = Map::new();
    for r in ev
        .paper
        .results
        .iter()
        .filter(|r| r.set == FailureSet::Outboard)
    {
        position.insert(r.controller.key().into(), json!(r.mean_position_error_m));
    }
    json!({
        "table1": table1,
        "mean_position_error_m": position,
        "monte_carlo": ev.summary,
        "scenario": scenario,
        "acceptance": Acceptance::of(ev),
    })
}

fn f2(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        "–".into()
    }
}

fn opt_s(v: Option<f64>) -> String {
    v.map_or("not within the event".into(), |t| format!("{t:.2} s"))
}

/// The markdown report. `plots` are the PNG file names written beside it.
pub fn markdown(ev: &Evaluation, command: &str, wall_s: f64, plots: &[String]) -> String {
    let mut s = String::new();
    let sc = &ev.paper.scenario;
    let _ = writeln!(
        s,
        "# NFFT evaluation: the paper's Table I and Figs. 5–7, and a Monte-Carlo campaign\n"
    );
    let _ = writeln!(
        s,
        "Regenerate with `{command}` ({wall_s:.0} s of wall time for this run). Every flight is \
         in-process simulation through the bridge's own pipeline (docs/evaluate.md); the figures \
         are deterministic.\n"
    );
    let _ = writeln!(
        s,
        "Scenario: the embedded octocopter, the demo's {:.0} × {:.0} m rectangle (corners \
         rounded to {:.0} m) at {:.1} m/s, {} laps, four {:.0}-s complete failures of motor {} (inboard) or motor {} (outboard), one on each \
         long leg; steady wind ({:.1}, {:.1}) m/s NE with {:.1} m/s gusts, seed {}. The paper's \
         numbers are from real flights of its octocopter.\n",
        sc.lap.north_m,
        sc.lap.east_m,
        sc.lap.corner_radius_m,
        sc.lap.speed_mps,
        sc.laps,
        sc.lap.failure_duration_s,
        sc.inboard_motor,
        sc.outboard_motor,
        sc.wind.steady_ned_mps.x,
        sc.wind.steady_ned_mps.y,
        sc.wind.turbulence_std_mps,
        sc.seed
    );

    let _ = writeln!(
        s,
        "## Acceptance (issue #8)\n\n| check | measured | wanted | holds |\n|---|---|---|---|"
    );
    for (what, measured, bound, holds) in Acceptance::of(ev).checks() {
        let _ = writeln!(
            s,
            "| {what} | {measured} | {bound} | {} |",
            if holds { "yes" } else { "**no**" }
        );
    }

    let _ = writeln!(
        s,
        "\n## Table I: maximum / mean peak attitude error during failures (degrees)\n"
    );
    let _ = writeln!(s, "Ours, then the paper's in brackets.\n");
    let _ = writeln!(s, "| | controller | roll max | roll mean | pitch max | pitch mean | yaw max | yaw mean |\n|---|---|---|---|---|---|---|---|");
    for set in FailureSet::ALL {
        for r in ev.paper.results.iter().filter(|r| r.set == set) {
            let p = paper_table1(set, r.controller);
            let cell = |ours: f64, axis: usize, k: usize| match p {
                Some(p) => format!("{} ({:.2})", f2(ours), p[axis][k]),
                None => f2(ours),
            };
            let t = &r.table;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                set.key(),
                r.controller.label(),
                cell(t.roll.max, 0, 0),
                cell(t.roll.mean, 0, 1),
                cell(t.pitch.max, 1, 0),
                cell(t.pitch.mean, 1, 1),
                cell(t.yaw.max, 2, 0),
                cell(t.yaw.mean, 2, 1),
            );
        }
    }

    let _ = writeln!(s, "\n## Fig. 7: mean position error over the rectangle\n");
    let _ = writeln!(s, "| controller | outboard (m) | vs Baseline | paper vs Baseline | inboard (m) |\n|---|---|---|---|---|");
    let base = ev
        .paper
        .get(FailureSet::Outboard, Controller::Baseline)
        .map_or(f64::NAN, |r| r.mean_position_error_m);
    for c in &ev.plan.controllers {
        let out = ev
            .paper
            .get(FailureSet::Outboard, *c)
            .map_or(f64::NAN, |r| r.mean_position_error_m);
        let inb = ev
            .paper
            .get(FailureSet::Inboard, *c)
            .map_or(f64::NAN, |r| r.mean_position_error_m);
        let paper = paper_position_error_ratio(*c)
            .map_or("–".into(), |x| format!("{:+.0} %", 100.0 * (x - 1.0)));
        let _ = writeln!(
            s,
            "| {} | {} | {:+.0} % | {paper} | {} |",
            c.label(),
            f2(out),
            100.0 * (out / base - 1.0),
            f2(inb)
        );
    }

    let _ = writeln!(s, "\n## Fig. 6: isolation and recovery per failure event\n");
    let _ = writeln!(s, "Isolation: onset to the pipeline's confirmed identification (mean / max over the events). On the mean yaw-error curve of the four events (Fig. 6): when it is first back within 0.5° after its peak (paper: NFFT {PAPER_NFFT_YAW_RECOVERY_S} s after an outboard failure; Baseline and Neural-Fly never), and when it stays within 0.5° to the end of the event.\n");
    let _ = writeln!(s, "| | controller | isolated | isolation mean | isolation max | yaw back within 0.5° | yaw stays within 0.5° |\n|---|---|---|---|---|---|---|");
    for r in &ev.paper.results {
        let _ = writeln!(
            s,
            "| {} | {} | {} / {} | {} | {} | {} | {} |",
            r.set.key(),
            r.controller.label(),
            r.events_isolated,
            r.events.len(),
            f2(r.isolation_s.mean),
            f2(r.isolation_s.max),
            opt_s(r.yaw_recovery_s),
            opt_s(r.yaw_settled_s)
        );
    }

    let m = &ev.summary;
    let cp = &ev.plan.campaign;
    let _ = writeln!(s, "\n## Monte Carlo (NFFT)\n");
    let _ = writeln!(
        s,
        "Every motor × speeds {:?} m/s (0 = hover, else straight north) × wind seeds {:?} × \
         {{complete, 50 %}}, failure {:.1}–{:.1} s into the route and {:.0} s flown after it; plus \
         {} nominal flights of {:.0} s.\n",
        cp.speeds_mps,
        cp.wind_seeds,
        cp.before_failure_s,
        cp.before_failure_s + 0.5,
        cp.after_failure_s,
        m.nominal_runs,
        cp.nominal_s
    );
    let _ = writeln!(s, "| runs | failures | detected | complete detected | 50 % detected | false identifications | isolation median | p95 | max |\n|---|---|---|---|---|---|---|---|---|");
    let _ = writeln!(
        s,
        "| {} | {} | {} | {} / {} | {} / {} | {} | {} s | {} s | {} s |",
        m.runs,
        m.failures,
        m.detected,
        m.complete_detected,
        m.complete_failures,
        m.half_detected,
        m.half_failures,
        m.false_identifications,
        f2(m.isolation_s.median),
        f2(m.isolation_s.p95),
        f2(m.isolation_s.max)
    );
    let _ = writeln!(s, "\nBy speed and kind (detected / flown, median isolation):\n\n| speed (m/s) | complete | 50 % | false identifications |\n|---|---|---|---|");
    for &v in &cp.speeds_mps {
        let at: Vec<_> = ev
            .campaign
            .iter()
            .filter(|o| o.run.speed_mps == v)
            .collect();
        let cell = |k| {
            let f: Vec<_> = at
                .iter()
                .filter(|o| o.run.failure.is_some_and(|(_, x)| x == k))
                .collect();
            let iso: Vec<f64> = f.iter().filter_map(|o| o.isolation_s).collect();
            format!(
                "{} / {}, {} s",
                iso.len(),
                f.len(),
                f2(super::metrics::quantile(&iso, 0.5))
            )
        };
        let _ = writeln!(
            s,
            "| {v} | {} | {} | {} |",
            cell(super::monte_carlo::FailureKind::Complete),
            cell(super::monte_carlo::FailureKind::Half),
            at.iter().map(|o| o.false_identifications).sum::<usize>()
        );
    }
    let missed: Vec<String> = ev
        .campaign
        .iter()
        .filter(|o| o.run.failure.is_some() && o.isolation_s.is_none())
        .map(|o| {
            let (motor, kind) = o
                .run
                .failure
                .unwrap_or((0, super::monte_carlo::FailureKind::Complete));
            format!(
                "motor {motor} {} at {} m/s, wind seed {}",
                kind.key(),
                o.run.speed_mps,
                o.run.wind_seed
            )
        })
        .collect();
    if !missed.is_empty() {
        let _ = writeln!(s, "\nMissed: {}.", missed.join("; "));
    }
    let false_ids: Vec<String> = ev
        .campaign
        .iter()
        .filter_map(|o| {
            let (motor, t) = o.first_false_identification?;
            let flight = match o.run.failure {
                Some((m, k)) => format!("motor {m} {} failing", k.key()),
                None => "nominal flight".into(),
            };
            Some(format!(
                "motor {motor} identified {t:+.2} s ({flight} at {} m/s, wind seed {}; {} in that flight)",
                o.run.speed_mps, o.run.wind_seed, o.false_identifications
            ))
        })
        .collect();
    if !false_ids.is_empty() {
        let _ = writeln!(
            s,
            "\nFalse identifications (time after the onset): {}.",
            false_ids.join("; ")
        );
    }
    if !plots.is_empty() {
        let _ = writeln!(s, "\n## Plots\n");
        for p in plots {
            let _ = writeln!(s, "![{p}]({p})\n");
        }
    }
    let _ = writeln!(s, "\nData: `table1.csv`, `events.csv` (per failure event), `fig5_nfft_inboard.csv` and `fig5_nfft_outboard.csv` (the bridge's estimate log), `fig6_mean_error.csv`, `fig7_position_error.csv`, `monte_carlo.csv`.");
    s
}

fn write(dir: &Path, name: &str, text: &str) -> Result<(), EvaluateError> {
    let path = dir.join(name);
    std::fs::write(&path, text).map_err(|source| EvaluateError::Write { path, source })
}

/// The CSV files behind the tables and figures.
pub fn write_csv(ev: &Evaluation, dir: &Path) -> Result<(), EvaluateError> {
    let mut t1 =
        String::from("set,controller,axis,max_deg,mean_deg,paper_max_deg,paper_mean_deg\n");
    let mut events = String::from(
        "set,controller,event,motor,onset_route_s,roll_deg,pitch_deg,yaw_deg,isolation_s\n",
    );
    let mut f6 = String::from("set,controller,t_s,roll_deg,pitch_deg,yaw_deg\n");
    let mut f7 = String::from("set,controller,t_s,north_m,east_m,down_m\n");
    for r in &ev.paper.results {
        let (set, c) = (r.set.key(), r.controller.key());
        let p = paper_table1(r.set, r.controller);
        for (k, (axis, v)) in [
            ("roll", r.table.roll),
            ("pitch", r.table.pitch),
            ("yaw", r.table.yaw),
        ]
        .into_iter()
        .enumerate()
        {
            let (pm, pa) = p.map_or((String::new(), String::new()), |p| {
                (p[k][0].to_string(), p[k][1].to_string())
            });
            let _ = writeln!(t1, "{set},{c},{axis},{:.4},{:.4},{pm},{pa}", v.max, v.mean);
        }
        for (k, e) in r.events.iter().enumerate() {
            let onset_s = (e.onset_us as f64 - ev.paper.scenario.settle_s * 1e6) * 1e-6;
            let p = e.peak_error_deg;
            let iso = e.isolation_s.map_or(String::new(), |t| format!("{t:.4}"));
            let _ = writeln!(
                events,
                "{set},{c},{},{},{onset_s:.2},{:.3},{:.3},{:.3},{iso}",
                k + 1,
                e.motor,
                p.roll,
                p.pitch,
                p.yaw
            );
        }
        for (t, e) in &r.curves {
            let _ = writeln!(f6, "{set},{c},{t:.3},{:.4},{:.4},{:.4}", e[0], e[1], e[2]);
        }
        for (t, e) in &r.position_error {
            let _ = writeln!(f7, "{set},{c},{t:.3},{:.4},{:.4},{:.4}", e[0], e[1], e[2]);
        }
    }
    // Fig. 5: NFFT's estimate log, in the bridge's own CSV format (run::estimate_log).
    for r in ev
        .paper
        .results
        .iter()
        .filter(|r| r.controller == Controller::Nfft)
    {
        let mut f5 = estimate_log::csv_header(ev.motor_count);
        f5.push('\n');
        let mut buf = Vec::new();
        for row in &r.estimates {
            let _ = estimate_log::write_csv_row(&mut buf, row, ev.motor_count);
        }
        f5.push_str(&String::from_utf8_lossy(&buf));
        write(dir, &format!("fig5_nfft_{}.csv", r.set.key()), &f5)?;
    }
    let mut mc = String::from("speed_mps,wind_seed,motor,kind,isolation_s,false_identifications,first_false_motor,first_false_s,flown_s,uncontrollable_s\n");
    for o in &ev.campaign {
        let (motor, kind) = o
            .run
            .failure
            .map_or((String::new(), "none"), |(m, k)| (m.to_string(), k.key()));
        let iso = o.isolation_s.map_or(String::new(), |t| format!("{t:.4}"));
        let (fm, ft) = o
            .first_false_identification
            .map_or((String::new(), String::new()), |(m, t)| {
                (m.to_string(), format!("{t:.3}"))
            });
        let unc = o
            .uncontrollable_s
            .map_or(String::new(), |t| format!("{t:.4}"));
        let _ = writeln!(
            mc,
            "{},{},{motor},{kind},{iso},{},{fm},{ft},{:.1},{unc}",
            o.run.speed_mps, o.run.wind_seed, o.false_identifications, o.flown_s
        );
    }
    write(dir, "table1.csv", &t1)?;
    write(dir, "events.csv", &events)?;
    write(dir, "fig6_mean_error.csv", &f6)?;
    write(dir, "fig7_position_error.csv", &f7)?;
    write(dir, "monte_carlo.csv", &mc)
}

pub fn write_markdown(dir: &Path, text: &str) -> Result<(), EvaluateError> {
    write(dir, "report.md", text)
}
