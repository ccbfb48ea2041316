//! The whole Monte-Carlo campaign of `nfft evaluate` (512 failure flights and 32 nominal
//! minutes, every motor × 4 speeds × 8 winds × {complete, 50 %}), not only the `--quick`
//! subset: the quick one flies a single wind, and missed 30 false identifications the whole
//! campaign made (motor 8 dead at 3–10 m/s in the other winds, 3 + 4 named 1.4–3 s later).
//! Seeded and in simulated time: the figures are deterministic. ~15 s on two cores.

use nfft::evaluate::monte_carlo::{
    run_campaign, CampaignPlan, CampaignSummary, Distribution, FailureKind,
};
use nfft::evaluate::EvalSetup;

#[test]
fn the_whole_campaign_names_every_failure_and_no_healthy_motor() {
    let setup = EvalSetup::shipped().expect("shipped vehicle and estimator files");
    let outcomes = run_campaign(&setup, &CampaignPlan::full(), &|| {}).expect("campaign");
    let s = CampaignSummary::of(&outcomes);
    println!("{s:#?}");
    // The slow tail, to read beside the figures.
    for o in &outcomes {
        if o.isolation_s.is_some_and(|t| t > 0.12) {
            println!("slow: {:?} {:?}", o.run, o.isolation_s);
        }
    }
    let false_ids: Vec<_> = outcomes
        .iter()
        .filter(|o| o.false_identifications > 0)
        .map(|o| (o.run, o.first_false_identification))
        .collect();
    assert!(
        false_ids.is_empty(),
        "{} false identifications: {false_ids:#?}",
        s.false_identifications
    );
    assert_eq!(s.failures, 512);
    assert_eq!(
        s.complete_detected, s.complete_failures,
        "complete failures missed"
    );
    assert_eq!(s.half_detected, s.half_failures, "50 % failures missed");
    // Isolation of the complete failures, as the bridge reports them (confirmed): 0.155 s
    // median and 0.216 s max before issue 20; with the restart on the detection stage's alarm
    // and its fast confirmation, 0.053 s median and 0.084 s max (issue 20 asks 60 and 120 ms).
    assert!(
        s.complete_isolation_s.median <= 0.06 && s.complete_isolation_s.max <= 0.12,
        "{:?}",
        s.complete_isolation_s
    );
    // The 50 % failures (issue 20 asks 0.3 s median).
    let half: Vec<f64> = outcomes
        .iter()
        .filter(|o| matches!(o.run.failure, Some((_, FailureKind::Half))))
        .filter_map(|o| o.isolation_s)
        .collect();
    let half = Distribution::of(&half);
    println!("50 % isolation: {half:?}");
    assert!(half.median <= 0.3, "{half:?}");
}
