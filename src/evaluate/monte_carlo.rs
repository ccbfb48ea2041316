//! The robustness campaign (issue #8): every motor × speeds × wind seeds × {complete, 50 %}
//! failures, plus nominal flights with no failure, all flown by NFFT. It counts detections,
//! false identifications and the isolation-time distribution.

use nalgebra::Vector3;
use rayon::prelude::*;

use super::controller::Controller;
use super::detection::{self, DetectionOutcome};
use super::flight::{fly, EvalSetup, FlightSpec, Route};
use super::metrics::quantile;
use super::EvaluateError;
use crate::sim::rng::Rng;
use crate::sim::{FailureEvent, WindConfig};

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureKind {
    /// η = 0.
    Complete,
    /// η = 0.5.
    Half,
}

impl FailureKind {
    pub fn key(self) -> &'static str {
        match self {
            FailureKind::Complete => "complete",
            FailureKind::Half => "50%",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct CampaignPlan {
    /// 0 is hover; otherwise straight north at this ground speed.
    pub speeds_mps: Vec<f64>,
    pub wind_seeds: Vec<u64>,
    pub kinds: Vec<FailureKind>,
    /// ArduPilot motor numbers; empty: every motor.
    pub motors: Vec<usize>,
    /// Flight before the failure: hover to settle, then the route, s.
    pub settle_s: f64,
    pub before_failure_s: f64,
    /// Flown after the onset: a failure not identified by then counts as missed, s.
    pub after_failure_s: f64,
    /// Route time of each nominal flight (one per speed × seed), s.
    pub nominal_s: f64,
}

impl CampaignPlan {
    /// The whole campaign: 8 × 4 × 8 × 2 = 512 failure flights and 32 nominal minutes.
    pub fn full() -> CampaignPlan {
        CampaignPlan {
            speeds_mps: vec![0.0, 3.0, 7.5, 10.0],
            wind_seeds: (1..=8).collect(),
            kinds: vec![FailureKind::Complete, FailureKind::Half],
            motors: Vec::new(),
            settle_s: 3.0,
            before_failure_s: 4.0,
            after_failure_s: 3.0,
            nominal_s: 60.0,
        }
    }

    /// The CI subset: every motor in hover and at 7.5 m/s, one wind, both kinds.
    pub fn quick() -> CampaignPlan {
        CampaignPlan {
            speeds_mps: vec![0.0, 7.5],
            wind_seeds: vec![1],
            nominal_s: 30.0,
            ..CampaignPlan::full()
        }
    }

    /// Every flight of the campaign: the failure flights, then the nominal ones.
    pub fn runs(&self, motor_count: usize) -> Vec<CampaignRun> {
        let motors: Vec<usize> = if self.motors.is_empty() {
            (1..=motor_count).collect()
        } else {
            self.motors.clone()
        };
        let mut runs = Vec::new();
        for &speed in &self.speeds_mps {
            for &seed in &self.wind_seeds {
                for &kind in &self.kinds {
                    for &motor in &motors {
                        runs.push(CampaignRun {
                            speed_mps: speed,
                            wind_seed: seed,
                            failure: Some((motor, kind)),
                        });
                    }
                }
            }
        }
        for &speed in &self.speeds_mps {
            for &seed in &self.wind_seeds {
                runs.push(CampaignRun {
                    speed_mps: speed,
                    wind_seed: seed,
                    failure: None,
                });
            }
        }
        runs
    }
}

/// One flight of the campaign.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CampaignRun {
    pub speed_mps: f64,
    pub wind_seed: u64,
    /// (ArduPilot motor, kind); `None` for a nominal flight.
    pub failure: Option<(usize, FailureKind)>,
}

/// A seed's wind: steady 0–4 m/s from any direction, gusts 0.3–1.5 m/s.
pub fn wind_of_seed(seed: u64) -> WindConfig {
    let mut rng = Rng::new(seed ^ 0x5749_4E44);
    let speed = 4.0 * rng.uniform();
    let dir = std::f64::consts::TAU * rng.uniform();
    WindConfig {
        steady_ned_mps: Vector3::new(speed * dir.cos(), speed * dir.sin(), 0.0),
        turbulence_std_mps: 0.3 + 1.2 * rng.uniform(),
        turbulence_tau_s: 2.0,
    }
}

impl CampaignRun {
    pub fn spec(&self, plan: &CampaignPlan) -> FlightSpec {
        let route = if self.speed_mps > 0.0 {
            Route::Straight {
                speed_mps: self.speed_mps,
            }
        } else {
            Route::Hover
        };
        // The onset moves with the seed so that failures do not all fall on one phase of
        // the estimator's and the script's loops.
        let motor_salt = self.failure.map_or(0, |(m, _)| m as u64);
        let jitter_s = 0.5 * Rng::new(self.wind_seed * 131 + motor_salt).uniform();
        let onset_s = plan.before_failure_s + jitter_s;
        let (failures, route_s) = match self.failure {
            Some((motor, kind)) => (
                vec![match kind {
                    FailureKind::Complete => FailureEvent::complete(motor as u8, onset_s, None),
                    FailureKind::Half => FailureEvent::partial(motor as u8, 0.5, onset_s, None),
                }],
                onset_s + plan.after_failure_s,
            ),
            None => (Vec::new(), plan.nominal_s),
        };
        FlightSpec {
            seed: 1000 * self.wind_seed + motor_salt + (self.speed_mps * 10.0) as u64,
            controller: Controller::Nfft,
            route,
            settle_s: plan.settle_s,
            route_s,
            failures,
            wind: wind_of_seed(self.wind_seed),
            rpm: false,
        }
    }
}

/// What one campaign flight showed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunOutcome {
    pub run: CampaignRun,
    /// Onset to the failed motor's confirmed identification, s; `None`: missed (or nominal).
    pub isolation_s: Option<f64>,
    /// Identifications of a motor that was healthy when reported.
    pub false_identifications: usize,
    /// The first of them: (ArduPilot motor, seconds after the onset, or after the route
    /// started in a nominal flight; negative: before the onset).
    pub first_false_identification: Option<(usize, f64)>,
    /// Simulated seconds flown.
    pub flown_s: f64,
    /// Onset to the pipeline calling the failure uncontrollable (run/uncontrollable.rs: the
    /// time to a parachute or a landing), s; in a nominal flight, the route's start to a call.
    pub uncontrollable_s: Option<f64>,
    /// The detection stage's delay and false alarms over its grid of settings.
    pub detection: DetectionOutcome,
}

pub fn fly_run(
    setup: &EvalSetup,
    plan: &CampaignPlan,
    run: &CampaignRun,
) -> Result<RunOutcome, EvaluateError> {
    let spec = run.spec(plan);
    let rec = fly(setup, &spec)?;
    let windows = rec.failure_windows();
    let isolation_s = windows.first().and_then(|&(on, off, motor)| {
        rec.identified_at(motor, on, off + 1)
            .map(|t| (t - on) as f64 * 1e-6)
    });
    let reference_us = windows.first().map_or(rec.route_start_us, |w| w.0);
    let false_ids = rec.false_identifications();
    Ok(RunOutcome {
        run: *run,
        isolation_s,
        false_identifications: false_ids.len(),
        first_false_identification: false_ids.first().map(|e| {
            (
                e.event.motor,
                (e.reported_us as f64 - reference_us as f64) * 1e-6,
            )
        }),
        flown_s: spec.settle_s + spec.route_s,
        uncontrollable_s: rec
            .uncontrollable
            .first()
            .map(|u| (u.time_us as f64 - reference_us as f64) * 1e-6),
        detection: detection::outcome(&rec),
    })
}

/// Flies every run over rayon's pool; `done` is called after each flight (a progress bar).
pub fn run_campaign(
    setup: &EvalSetup,
    plan: &CampaignPlan,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<RunOutcome>, EvaluateError> {
    plan.runs(setup.vehicle.motor_count())
        .par_iter()
        .map(|run| {
            let r = fly_run(setup, plan, run);
            done();
            r
        })
        .collect()
}

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Distribution {
    pub median: f64,
    pub p95: f64,
    pub max: f64,
}

impl Distribution {
    pub fn of(v: &[f64]) -> Distribution {
        Distribution {
            median: quantile(v, 0.5),
            p95: quantile(v, 0.95),
            max: quantile(v, 1.0),
        }
    }
}

/// The `monte_carlo` object of `--json`: the keys first, then the breakdown.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct CampaignSummary {
    pub runs: usize,
    pub failures: usize,
    pub detected: usize,
    pub false_identifications: usize,
    /// Over every detected failure, complete and 50 %.
    pub isolation_s: Distribution,
    pub complete_failures: usize,
    pub complete_detected: usize,
    pub half_failures: usize,
    pub half_detected: usize,
    pub nominal_runs: usize,
    pub nominal_flight_s: f64,
    pub complete_isolation_s: Distribution,
    /// Failure flights the pipeline called uncontrollable (a quad-X: every one), and onset to
    /// the call, s: the time to the configured action.
    pub uncontrollable: usize,
    pub uncontrollable_s: Distribution,
    /// Nominal flights it called uncontrollable: each one a false alarm.
    pub nominal_uncontrollable: usize,
}

impl CampaignSummary {
    pub fn of(outcomes: &[RunOutcome]) -> CampaignSummary {
        let count = |f: &dyn Fn(&RunOutcome) -> bool| outcomes.iter().filter(|o| f(o)).count();
        let is_kind = |o: &RunOutcome, k: FailureKind| o.run.failure.is_some_and(|(_, x)| x == k);
        let iso = |k: Option<FailureKind>| -> Vec<f64> {
            outcomes
                .iter()
                .filter(|o| k.is_none_or(|k| is_kind(o, k)))
                .filter_map(|o| o.isolation_s)
                .collect()
        };
        CampaignSummary {
            runs: outcomes.len(),
            failures: count(&|o| o.run.failure.is_some()),
            detected: count(&|o| o.isolation_s.is_some()),
            false_identifications: outcomes.iter().map(|o| o.false_identifications).sum(),
            isolation_s: Distribution::of(&iso(None)),
            complete_failures: count(&|o| is_kind(o, FailureKind::Complete)),
            complete_detected: count(&|o| {
                is_kind(o, FailureKind::Complete) && o.isolation_s.is_some()
            }),
            half_failures: count(&|o| is_kind(o, FailureKind::Half)),
            half_detected: count(&|o| is_kind(o, FailureKind::Half) && o.isolation_s.is_some()),
            nominal_runs: count(&|o| o.run.failure.is_none()),
            nominal_flight_s: outcomes
                .iter()
                .filter(|o| o.run.failure.is_none())
                .map(|o| o.flown_s)
                .sum(),
            complete_isolation_s: Distribution::of(&iso(Some(FailureKind::Complete))),
            uncontrollable: count(&|o| o.run.failure.is_some() && o.uncontrollable_s.is_some()),
            uncontrollable_s: Distribution::of(
                &outcomes
                    .iter()
                    .filter(|o| o.run.failure.is_some())
                    .filter_map(|o| o.uncontrollable_s)
                    .collect::<Vec<_>>(),
            ),
            nominal_uncontrollable: count(&|o| {
                o.run.failure.is_none() && o.uncontrollable_s.is_some()
            }),
        }
    }

    /// Detected share of the complete failures (NaN for none).
    pub fn complete_detection_rate(&self) -> f64 {
        self.complete_detected as f64 / self.complete_failures as f64
    }
}
