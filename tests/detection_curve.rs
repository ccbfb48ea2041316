//! The detection stage's delay against its false-alarm rate over the whole Monte-Carlo
//! campaign (issue #20, docs/estimator.md §9): 512 failure flights and 32 nominal minutes,
//! each flight's innovations run through the CUSUM at every grid setting. Seeded and in
//! simulated time: deterministic. `NFFT_DETECTION_RATES="imu,attitude,servo"` (Hz) flies the
//! second test at other stream rates.

use nfft::estimate::EstimatorConfig;
use nfft::evaluate::detection::{curve, CurvePoint};
use nfft::evaluate::feed::TelemetryRates;
use nfft::evaluate::monte_carlo::{run_campaign, CampaignPlan};
use nfft::evaluate::EvalSetup;

fn table(points: &[CurvePoint]) {
    println!("nu sigma | h sigma*s | complete: detected, delay median/p95/max ms | 50 %: detected, median/p95/max ms | false alarms (per hour)");
    for p in points {
        println!(
            "{:>4} | {:>5} | {}/{} {:.1}/{:.1}/{:.1} | {}/{} {:.1}/{:.1}/{:.1} | {} ({:.1})",
            p.drift_sigma,
            p.threshold_sigma_s,
            p.complete_detected,
            p.complete_failures,
            p.complete_delay_s.median * 1e3,
            p.complete_delay_s.p95 * 1e3,
            p.complete_delay_s.max * 1e3,
            p.half_detected,
            p.half_failures,
            p.half_delay_s.median * 1e3,
            p.half_delay_s.p95 * 1e3,
            p.half_delay_s.max * 1e3,
            p.false_alarms,
            p.false_alarms_per_hour,
        );
    }
}

/// The shipped setting's point, after checking it raised no false alarm and missed nothing.
fn silent_and_complete<'a>(points: &'a [CurvePoint], setup: &EvalSetup) -> &'a CurvePoint {
    let shipped = &setup.estimator.detection;
    let p = points
        .iter()
        .find(|p| {
            p.drift_sigma == shipped.drift_sigma && p.threshold_sigma_s == shipped.threshold_sigma_s
        })
        .expect("the shipped setting is on the grid");
    assert_eq!(p.false_alarms, 0, "{p:#?}");
    assert_eq!(p.complete_detected, p.complete_failures, "{p:#?}");
    assert_eq!(p.half_detected, p.half_failures, "{p:#?}");
    p
}

#[test]
fn the_shipped_detector_sees_every_complete_failure_fast_and_raises_no_false_alarm() {
    let setup = EvalSetup::shipped().expect("shipped vehicle and estimator files");
    let outcomes = run_campaign(&setup, &CampaignPlan::full(), &|| {}).expect("campaign");
    let points = curve(&outcomes);
    table(&points);
    assert_eq!(
        setup.estimator.detection,
        EstimatorConfig::default().detection,
        "params/estimator.toml's [detection] is the default"
    );
    let p = silent_and_complete(&points, &setup);
    // Measured at ν 8σ, h 0.5 σ·s: 30.7 / 41.9 / 52.3 ms complete, 57.4 / 96.5 / 139.8 ms at
    // 50 %, against an isolation of 0.155 s median: detection is not what takes the time.
    assert!(p.complete_delay_s.max <= 0.06, "{p:#?}");
    assert!(p.half_delay_s.max <= 0.15, "{p:#?}");
    // The sums do not depend on h, so a lower threshold at the same drift alarms whenever a
    // higher one does: it detects at least as many failures.
    for w in points.windows(2) {
        if w[0].drift_sigma == w[1].drift_sigma {
            assert!(w[0].complete_detected >= w[1].complete_detected, "{w:#?}");
            assert!(w[0].half_detected >= w[1].half_detected, "{w:#?}");
        }
    }
}

/// The same campaign at the rates ArduCopter SITL serves (HIGHRES_IMU, ATTITUDE and
/// SERVO_OUTPUT_RAW at ~200 Hz, tests/data/sitl's sidecars) instead of a Cube's 400 Hz IMU: what
/// the IMU rate is worth to the detection stage.
#[test]
fn at_sitl_rates_the_shipped_detector_still_raises_no_false_alarm() {
    let mut setup = EvalSetup::shipped().expect("shipped vehicle and estimator files");
    let rates: Vec<f64> = std::env::var("NFFT_DETECTION_RATES")
        .map(|v| v.split(',').map(|x| x.parse().expect("Hz")).collect())
        .unwrap_or_else(|_| vec![200.0, 200.0, 200.0]);
    setup.rates = TelemetryRates {
        imu_hz: rates[0],
        attitude_hz: rates[1],
        servo_hz: rates[2],
        ..TelemetryRates::default()
    };
    println!("rates IMU / ATTITUDE / SERVO_OUTPUT_RAW {rates:?} Hz");
    let outcomes = run_campaign(&setup, &CampaignPlan::full(), &|| {}).expect("campaign");
    let points = curve(&outcomes);
    table(&points);
    silent_and_complete(&points, &setup);
}
