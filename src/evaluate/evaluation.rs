//! The whole evaluation: the paper's scenario for every controller and the Monte-Carlo
//! campaign, flown over rayon's pool, and the acceptance figures of issue #8 from them.

use rayon::prelude::*;

use super::controller::Controller;
use super::flight::{fly, EvalSetup};
use super::monte_carlo::{run_campaign, CampaignPlan, CampaignSummary, RunOutcome};
use super::paper::{ControllerResult, FailureSet, PaperResults, PaperScenario};
use super::EvaluateError;

#[derive(Clone, Debug, PartialEq)]
pub struct EvaluationPlan {
    pub scenario: PaperScenario,
    pub controllers: Vec<Controller>,
    pub campaign: CampaignPlan,
}

impl EvaluationPlan {
    pub fn full() -> EvaluationPlan {
        EvaluationPlan {
            scenario: PaperScenario::default(),
            controllers: Controller::ALL.to_vec(),
            campaign: CampaignPlan::full(),
        }
    }

    /// `--quick`: the whole paper scenario, a smaller campaign.
    pub fn quick() -> EvaluationPlan {
        EvaluationPlan {
            campaign: CampaignPlan::quick(),
            ..EvaluationPlan::full()
        }
    }

    pub fn flight_count(&self, motor_count: usize) -> usize {
        FailureSet::ALL.len() * self.controllers.len() + self.campaign.runs(motor_count).len()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    pub plan: EvaluationPlan,
    pub motor_count: usize,
    /// ζ and ξ of eq. 24 the estimator ran with (drawn on Fig. 5).
    pub zeta: f64,
    pub xi: f64,
    pub paper: PaperResults,
    pub campaign: Vec<RunOutcome>,
    pub summary: CampaignSummary,
}

/// Flies the plan; `done` is called after each flight. Deterministic for a plan.
pub fn evaluate(
    setup: &EvalSetup,
    plan: &EvaluationPlan,
    done: &(dyn Fn() + Sync),
) -> Result<Evaluation, EvaluateError> {
    let specs = plan.scenario.specs(&plan.controllers);
    let results = specs
        .par_iter()
        .map(|spec| {
            let rec = fly(setup, spec);
            done();
            let set = plan
                .scenario
                .failure_set_of(spec)
                .unwrap_or(FailureSet::Outboard);
            rec.map(|r| ControllerResult::of(set, &r))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let campaign = run_campaign(setup, &plan.campaign, done)?;
    Ok(Evaluation {
        plan: plan.clone(),
        motor_count: setup.vehicle.motor_count(),
        zeta: setup.estimator.effectiveness.zeta,
        xi: setup.estimator.effectiveness.xi,
        paper: PaperResults {
            scenario: plan.scenario.clone(),
            results,
        },
        summary: CampaignSummary::of(&campaign),
        campaign,
    })
}

/// Issue #8's acceptance figures, as measured (NaN where a controller was not flown).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Acceptance {
    /// 1 − NFFT/Baseline mean position error (outboard flights, Fig. 7): ≥ 0.40 wanted.
    pub position_error_reduction: f64,
    /// 1 − NFFT/Baseline outboard mean peak yaw error: ≥ 0.40 wanted.
    pub outboard_yaw_reduction: f64,
    /// NFFT/Omniscient outboard mean peak yaw error: ≤ 2 wanted (the paper's 3.7).
    pub outboard_yaw_over_omniscient: f64,
    /// Campaign: 0 wanted.
    pub false_identifications: usize,
    /// Campaign, complete failures: ≥ 0.99 wanted.
    pub complete_detection_rate: f64,
}

impl Acceptance {
    pub fn of(ev: &Evaluation) -> Acceptance {
        let get = |set, c| ev.paper.get(set, c);
        let pos = |c| get(FailureSet::Outboard, c).map_or(f64::NAN, |r| r.mean_position_error_m);
        let yaw = |c| get(FailureSet::Outboard, c).map_or(f64::NAN, |r| r.table.yaw.mean);
        Acceptance {
            position_error_reduction: 1.0 - pos(Controller::Nfft) / pos(Controller::Baseline),
            outboard_yaw_reduction: 1.0 - yaw(Controller::Nfft) / yaw(Controller::Baseline),
            outboard_yaw_over_omniscient: yaw(Controller::Nfft) / yaw(Controller::Omniscient),
            false_identifications: ev.summary.false_identifications,
            complete_detection_rate: ev.summary.complete_detection_rate(),
        }
    }

    /// (what, measured, bound, holds) for the report.
    pub fn checks(&self) -> [(&'static str, String, &'static str, bool); 5] {
        [
            (
                "NFFT vs Baseline, mean position error (outboard)",
                format!("{:.0} % lower", 100.0 * self.position_error_reduction),
                "≥ 40 % lower",
                self.position_error_reduction >= 0.40,
            ),
            (
                "NFFT vs Baseline, outboard mean peak yaw",
                format!("{:.0} % lower", 100.0 * self.outboard_yaw_reduction),
                "≥ 40 % lower",
                self.outboard_yaw_reduction >= 0.40,
            ),
            (
                "NFFT / Omniscient, outboard mean peak yaw",
                format!("{:.2}×", self.outboard_yaw_over_omniscient),
                "≤ 2×",
                self.outboard_yaw_over_omniscient <= 2.0,
            ),
            (
                "Monte Carlo false identifications",
                self.false_identifications.to_string(),
                "0",
                self.false_identifications == 0,
            ),
            (
                "Monte Carlo detection, complete failures",
                format!("{:.1} %", 100.0 * self.complete_detection_rate),
                "≥ 99 %",
                self.complete_detection_rate >= 0.99,
            ),
        ]
    }
}
