//! Sparse failure identification (paper §III-A): motor effectiveness η̂ from the residual.
//!
//! With η̄ = η̂ − 1 and U = diag(u), the fault model is y ≈ B0·U·η̄ (eq. 7). The discrete cost
//! of eq. 23, with exponential forgetting and row weights W, is
//!   J(η̄) = η̄ᵀ M η̄ − 2 bᵀ η̄ + γ‖η̄‖₁ (+ const),
//!   M_k = e^{−ω_f Δt} M_{k−1} + Δt · (B0U)ᵀ W (B0U),   b_k = e^{−ω_f Δt} b_{k−1} + Δt · (B0U)ᵀ W y.
//! On the box η̄ ∈ [−1, 0] the ℓ1 norm is −1ᵀη̄, so J is a smooth convex QP, solved exactly by
//! `box_qp` on every update. The solution is then shaped by eq. 24.
//!
//! With ESC telemetry, rpm is a measurement of the most thrust a rotor can be making
//! (estimate/rpm.rs): it lowers the box's upper bound, η̄_i ≤ κ_i + margin − 1, and proves
//! nothing when it is normal.

use nalgebra::Vector4;
use thiserror::Error;

use super::box_qp::{self, BoxQpError, Hessian};
use super::config::{EffectivenessConfig, EffectivenessMethod};
use super::continuous::ContinuousLaw;
use super::rpm::RpmCeiling;
use super::split_sums::{SplitSample, SplitSums};
use super::subset;
use crate::model::MAX_MOTORS;

#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum EffectivenessError {
    #[error("effectiveness: {0}")]
    Solver(#[from] BoxQpError),
    #[error("effectiveness: the estimate went non-finite")]
    NonFinite,
}

/// η̂ after one update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EtaEstimate {
    /// The optimiser's η̂ ∈ [0,1] (before eq. 24).
    pub raw: [f64; MAX_MOTORS],
    /// After eq. 24: what the allocation uses.
    pub shaped: [f64; MAX_MOTORS],
    /// Active-set iterations of the solve (0 for the continuous law).
    pub iterations: usize,
    /// How much worse the best explanation that clears the suspected motors (all of them, or
    /// any one below ξ) fits, relative to the data the best fit leaves unexplained
    /// (`ambiguity_separation`); +∞ with fewer than two suspects, or with the continuous law.
    pub separation: f64,
    /// The data cannot tell the suspected motors from another set of them: `separation`
    /// fell below half of `EffectivenessConfig::ambiguity_separation` and has not yet risen
    /// above it.
    pub ambiguous: bool,
    /// The motors an ambiguous estimate cannot tell apart: the suspects and those of the other
    /// explanation that fits about as well (bit i = motor i+1); 0 when not ambiguous.
    pub candidates: u16,
}

/// A pair must fit this much more than `decisive_ratio` better than the best single motor to
/// be preferred to it: in forward flight with wind, the two neighbours of a dead motor 8 fit
/// its data 2.25 times better than motor 8 itself with B0's columns alone (the rotors' drag
/// moment, which that model does not have), and at 2 the search named them.
const PAIR_OVER_SINGLE: f64 = 1.5;

/// A named partial loss is doubted when another set of one or two motors fits this much better:
/// the 135° pairs at 70 % against the rotor between them read 1.5–2.4; true single partial
/// losses, twins at unequal losses left out, 1.00–1.04 in hover and at 7.5 m/s in wind.
const PAIR_DOUBTS_SINGLE: f64 = 1.4;
/// Once held, a doubt stays while the other set fits this much better. True single failures
/// read 1.00–1.04: at 1.05 a 50 % failure of the campaign was never named. At 7.5 m/s the pairs
/// the doubt holds at 70 % drift down to the single (the thrust row at speed, docs/estimator.md
/// §7): at 1.2, 1+4, 2+3 and 4+7 were named as one rotor 1.9–3.7 s after the onset.
const PAIR_DOUBT_STAYS: f64 = 1.15;
/// A suspect below this is a near complete loss, doubted only as `NEAR_COMPLETE_DOUBT` or
/// `HELD_DOUBT_ETA` allow: with B0's columns alone (`rotor_drag = false`) a dead motor 8 at
/// 7.5 m/s in wind read up to 2.7, the rotor drag moment that model lacks.
const PARTIAL_ETA: f64 = 0.4;
/// Below `PARTIAL_ETA` a suspect is still doubted where another set fits this much better:
/// in hover 3 + 4 at 50 % read as motor 8 alone, the pair fitted 2.3–3.0 times better as
/// motor 8 fell from 0.4 to 0.3, and motor 8 was named at 0.16 s. A complete loss's
/// neighbours fit it less than that: at 2.0 one of the campaign was named at 0.74 s instead of
/// by 0.22 s; 2.2–2.6 leave the campaign as it was, 3.0 loses the gain.
const NEAR_COMPLETE_DOUBT: f64 = 2.4;
/// While the sums are young after a restart (`Window::Restart`), one motor is named only where
/// every pair without it fits this much worse: with tens of milliseconds of data the ℓ1 prior
/// alone picks the single, and in hover 3 + 4 at 50 % read as motor 8 at 0.24 within 30 ms.
/// At 0.8 that came back; 1.0–3.0 give the same pair table, and above 1.0 the campaign's
/// complete failures wait longer.
const YOUNG_SINGLE_OVER_PAIR: f64 = 1.0;
/// How long after a restart that test holds. Its doubt must be able to hold `DOUBT_HOLD_S`: at
/// 0.15 s the same-spin pairs at 70 % in hover were named as the rotor between them at 0.19 s;
/// 0.2, 0.25 and 0.3 s give the same pair table.
const YOUNG_S: f64 = 0.2;
/// Above this airspeed the test does not hold: the rotors' drag moments let a dead rotor's two
/// neighbours fit its young sums as well as it does (closed loop, motor 8 dead at 7.5 m/s
/// named at 0.03 s, then held in doubt into an ambiguity for a fifth of the flight after; the
/// campaign's complete failures of motors 1, 2 and 8 at 3–10 m/s named at 0.28–0.40 s).
const SLOW_AIRSPEED_MPS: f64 = 2.0;
/// A doubt that has held its `DOUBT_HOLD_S` outlives its set's fall below `PARTIAL_ETA`, but not
/// below this: in hover 3 + 4 at 70 % read as motor 8 alone fell from 0.53 to 0.35 while its
/// misfit stayed three times the pair's, and was named the moment the doubt let go; a complete
/// loss whose doubt happened to hold must still be named once it reads as one.
const HELD_DOUBT_ETA: f64 = 0.05;
/// How long a doubt must hold: a complete loss passes through partial values in its first
/// ~0.1 s, while its neighbours can fit the transient better (at 0.1 s, 1.25: four 50 %
/// failures of the campaign were delayed by 0.1–1.3 s; at 0.15 s, 1.4: two).
const DOUBT_HOLD_S: f64 = 0.15;

/// Twins whose η̄ differ by more than this are a single and a thrust-and-yaw change.
const TWIN_UNEQUAL: f64 = 0.15;
/// Reweighted ℓ1 from rpm: a rotor whose speed proves it lost at least L of its thrust has its
/// ℓ1 weight scaled by ε/(ε + L), the Candès–Wakin–Boyd weight with |η̄| bounded below by L.
const RPM_L1_EPS: f64 = 0.05;

/// The search's least squares: R(x) = c − 2bᵀx + xᵀMx.
struct SearchSums {
    mm: Hessian,
    b: [f64; MAX_MOTORS],
    c: f64,
    floor: f64,
}

impl SearchSums {
    fn misfit(&self, m: usize, x: &[f64; MAX_MOTORS]) -> f64 {
        let mut r = self.c;
        for i in 0..m {
            r -= 2.0 * self.b[i] * x[i];
            for j in 0..m {
                r += x[i] * self.mm[i][j] * x[j];
            }
        }
        r.max(self.floor)
    }
}

/// What the thrust row says between two explanations of the moments.
enum ThrustVerdict {
    /// The alternative fits decisively better: `debiased` is its estimate.
    Alternative {
        debiased: [f64; MAX_MOTORS],
        ratio: f64,
    },
    /// The current estimate fits decisively better.
    Current,
    Undecided,
}

/// What the detection stage (estimate/detect.rs) asks of the sums at this update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Window {
    /// Its statistics are all zero: nothing has begun that the sums should start again from.
    Quiet,
    /// Some statistic is above zero: keep the sums since it left zero beside the main ones.
    Open,
    /// It has just alarmed: the main sums become those since the window opened, this
    /// sample included. The data from before the change describe another vehicle, and with
    /// ω_f's 0.2 s memory they held η̂ of a dead rotor above ζ for ~0.1 s.
    Restart,
}

/// The sums since the detection stage's statistics left zero.
#[derive(Clone, Copy, Default)]
struct WindowSums {
    split: SplitSums,
    sum_yy: f64,
    /// Σ e^{−ω_f(t−t_k)}Δt_k over the window: its share of the 1/ω_f a full memory holds.
    fill_s: f64,
}

/// The least-squares sums again, weighted and of the thrust row alone, but restarted at each
/// onset: what the thrust row's verdict compares explanations on. `m`, `b`, `mt`, `bt` are
/// assembled from the split parts with the current drag shares.
#[derive(Clone, Copy, Default)]
struct VerdictSums {
    m: Hessian,
    b: [f64; MAX_MOTORS],
    yy: f64,
    mt: Hessian,
    bt: [f64; MAX_MOTORS],
    yyt: f64,
    split: SplitSums,
    split_t: SplitSums,
}

/// The thrust row alone, unweighted.
const THRUST_ONLY: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

impl VerdictSums {
    fn add(&mut self, decay: f64, dt_s: f64, m: usize, sample: &SplitSample, yy: f64) {
        self.yy = decay * self.yy + dt_s * yy;
        self.yyt = decay * self.yyt + dt_s * sample.y[0] * sample.y[0];
        self.split.add(decay, dt_s, m, sample);
        let thrust = SplitSample {
            w: &THRUST_ONLY,
            ..*sample
        };
        self.split_t.add(decay, dt_s, m, &thrust);
    }

    fn assemble(&mut self, m: usize, share: &[f64; MAX_MOTORS]) {
        self.split.assemble(m, share, &mut self.m, &mut self.b);
        self.split_t.assemble(m, share, &mut self.mt, &mut self.bt);
    }

    /// (weighted misfit, thrust-row misfit) of η̄ `x`.
    fn misfit(&self, m: usize, x: &[f64; MAX_MOTORS]) -> (f64, f64) {
        let quad = |mm: &Hessian| -> f64 {
            (0..m)
                .map(|i| x[i] * (0..m).map(|j| mm[i][j] * x[j]).sum::<f64>())
                .sum()
        };
        let dot = |b: &[f64; MAX_MOTORS]| -> f64 { (0..m).map(|i| b[i] * x[i]).sum() };
        (
            self.yy - 2.0 * dot(&self.b) + quad(&self.m),
            self.yyt - 2.0 * dot(&self.bt) + quad(&self.mt),
        )
    }
}

/// G0 = B0ᵀWB0 and the columns of W·B0.
fn weighted_columns(
    w: &[f64; 4],
    b0: &[[f64; 4]; MAX_MOTORS],
    m: usize,
) -> (Hessian, [[f64; 4]; MAX_MOTORS]) {
    let mut g0 = [[0.0; MAX_MOTORS]; MAX_MOTORS];
    let mut wb0 = [[0.0; 4]; MAX_MOTORS];
    for i in 0..m {
        for r in 0..4 {
            wb0[i][r] = w[r] * b0[i][r];
        }
        for j in 0..m {
            g0[i][j] = (0..4).map(|r| w[r] * b0[i][r] * b0[j][r]).sum();
        }
    }
    (g0, wb0)
}

/// Eq. 24.
pub fn shape(eta: f64, zeta: f64, xi: f64) -> f64 {
    if eta >= zeta {
        1.0
    } else if eta < xi {
        0.0
    } else {
        (eta - xi) / (zeta - xi)
    }
}

/// The exact ℓ1 identification of eq. 23 (or the continuous law, by configuration).
pub struct EffectivenessEstimator {
    cfg: EffectivenessConfig,
    m: usize,
    /// G0 = B0ᵀ W B0, m × m.
    g0: Hessian,
    /// Columns of W·B0 (to form (B0U)ᵀ W y).
    wb0: [[f64; 4]; MAX_MOTORS],
    /// Assembled from `split` with the current drag shares.
    sum_m: Hessian,
    sum_b: [f64; MAX_MOTORS],
    split: SplitSums,
    /// How much of each rotor's drag goes per unit of its lost thrust: 1/(1 + √η̂), the chord
    /// from η̂ to 1 of drag ∝ √T (estimate/split_sums.rs).
    drag_share: [f64; MAX_MOTORS],
    /// Any rotor drag column is non-zero.
    has_drag: bool,
    /// Σ yᵀWy with the same forgetting: with sum_m and sum_b it gives the least-squares
    /// residual of any η̄, which the ambiguity test compares.
    sum_yy: f64,
    eta_bar: [f64; MAX_MOTORS],
    /// The alternative of the ambiguity test (warm start of its solve).
    alternative: [f64; MAX_MOTORS],
    separation: f64,
    ambiguous: bool,
    /// How long each motor's η̂ has been below ξ without a break, s.
    failed_s: [f64; MAX_MOTORS],
    continuous: ContinuousLaw,
    hess: Hessian,
    lin: [f64; MAX_MOTORS],
    /// η̄ after debiasing the motors below ζ (equal to eta_bar for the continuous law).
    debiased: [f64; MAX_MOTORS],
    /// Motors whose rpm ceiling proves them below ζ (bit i = motor i+1), with hysteresis.
    rpm_flagged: u16,
    /// Upper bounds of η̄ this update: 0, or lower where rpm caps the motor's thrust.
    hi: [f64; MAX_MOTORS],
    /// How long each motor's ℓ1 η̂ has been below `debias_candidate` without a break, s.
    candidate_s: [f64; MAX_MOTORS],
    last_dt_s: f64,
    /// The suspects and the motors the ambiguity test's other explanation puts below ζ
    /// (bit i = motor i+1): what an ambiguous estimate cannot tell apart.
    candidates: u16,
    /// What `l1_weight` is relative to: the mean diagonal of M in steady hover.
    gamma_scale: f64,
    /// The fault model's columns: B0's, the thrust entry times `thrust_scale` (the calibrated
    /// collective), plus the rotor drag each rotor takes with it (`drag`).
    b0: [[f64; 4]; MAX_MOTORS],
    /// B0's columns as the vehicle file gives them.
    base: [[f64; 4]; MAX_MOTORS],
    /// `base` with the thrust entry times `thrust_scale`: the A of the split sums.
    scaled: [[f64; 4]; MAX_MOTORS],
    /// The rotor drag's offsets to the columns (estimate/rotor_drag.rs), this update's.
    drag: [[f64; 4]; MAX_MOTORS],
    thrust_scale: f64,
    /// The sums the thrust row's verdict compares explanations on: restarted at an onset.
    verdict: VerdictSums,
    /// The thrust row's weight by its measured noise (thrust_row.rs), once measured.
    selection_weight: Option<f64>,
    decisive_ratio: f64,
    /// The last update's explanation came from the ambiguity test's alternative, chosen by
    /// the thrust row.
    chosen_by_thrust: bool,
    /// The support the search chose over the ℓ1 solution (bit i = motor i+1), kept until the
    /// ℓ1 solution fits decisively better or the motors recover; 0: none.
    chosen: u16,
    /// How long the named set (`doubt_set`) has been `doubted` in a row, s.
    doubt_s: f64,
    doubt_set: u16,
    doubting: bool,
    /// An identification is under way (the onset hold, estimate/onset.rs): the thrust row's
    /// evidence since the onset may name another set of motors than the ℓ1 solution.
    identifying: bool,
    /// Each motor's twins (subset::twins).
    twins: [u16; MAX_MOTORS],
    window: Option<WindowSums>,
    window_step: Window,
    /// After a restart, the main sums' fill until it reaches the full memory 1/ω_f: γ is
    /// scaled by its share, so that the ℓ1 term shrinks η̂ as much relative to the data as
    /// in steady flight (at full γ, 30 ms of data could not move η̂ at all).
    restarted_fill_s: Option<f64>,
    /// Time since the last restart, s; infinite before the first.
    restart_age_s: f64,
    /// Below `SLOW_AIRSPEED_MPS`: where the young-sums test holds.
    slow: bool,
}

impl EffectivenessEstimator {
    /// `hover_u` is the thrust fraction at hover; it fixes the scale γ is relative to.
    pub fn new(cfg: EffectivenessConfig, b0_columns: &[[f64; 4]], hover_u: f64) -> Self {
        let m = b0_columns.len().min(MAX_MOTORS);
        let mut b0 = [[0.0; 4]; MAX_MOTORS];
        b0[..m].copy_from_slice(&b0_columns[..m]);
        let (g0, wb0) = weighted_columns(&cfg.row_weights, &b0, m);
        let continuous = ContinuousLaw::new(&cfg, m);
        // γ is given relative to the mean diagonal of M in steady hover, u_hover²·G0_ii/ω_f, so
        // one value suits a 3 kg SITL octa and the paper's 9.4 kg octocopter alike.
        let mean_g0 = (0..m).map(|i| g0[i][i]).sum::<f64>() / m.max(1) as f64;
        let hover_u = if hover_u.is_finite() && hover_u > 0.0 {
            hover_u.min(1.0)
        } else {
            0.5
        };
        let gamma_scale = mean_g0 * hover_u * hover_u / cfg.forgetting_rate_per_s;
        EffectivenessEstimator {
            gamma_scale,
            b0,
            base: b0,
            scaled: b0,
            drag: [[0.0; 4]; MAX_MOTORS],
            thrust_scale: 1.0,
            verdict: VerdictSums::default(),
            selection_weight: None,
            decisive_ratio: f64::INFINITY,
            chosen_by_thrust: false,
            chosen: 0,
            doubt_s: 0.0,
            doubt_set: 0,
            doubting: false,
            identifying: true,
            twins: subset::twins(&b0[..m]),
            cfg,
            m,
            g0,
            wb0,
            sum_m: [[0.0; MAX_MOTORS]; MAX_MOTORS],
            sum_b: [0.0; MAX_MOTORS],
            split: SplitSums::default(),
            drag_share: [0.5; MAX_MOTORS],
            has_drag: false,
            sum_yy: 0.0,
            eta_bar: [0.0; MAX_MOTORS],
            alternative: [0.0; MAX_MOTORS],
            separation: f64::INFINITY,
            ambiguous: false,
            failed_s: [0.0; MAX_MOTORS],
            continuous,
            hess: [[0.0; MAX_MOTORS]; MAX_MOTORS],
            lin: [0.0; MAX_MOTORS],
            debiased: [0.0; MAX_MOTORS],
            rpm_flagged: 0,
            hi: [0.0; MAX_MOTORS],
            candidate_s: [0.0; MAX_MOTORS],
            last_dt_s: 0.0,
            candidates: 0,
            window: None,
            window_step: Window::Quiet,
            restarted_fill_s: None,
            restart_age_s: f64::INFINITY,
            slow: true,
        }
    }

    pub fn config(&self) -> &EffectivenessConfig {
        &self.cfg
    }

    /// The calibrated collective (thrust_row.rs): B0's thrust entries times `scale`. Changed
    /// only in healthy flight, and slowly, so the sums may carry across the change.
    pub fn set_thrust_scale(&mut self, scale: f64) {
        if !scale.is_finite() || (scale - self.thrust_scale).abs() <= 1e-4 * self.thrust_scale {
            return;
        }
        self.thrust_scale = scale;
        self.rebuild_columns();
    }

    /// This update's rotor drag offsets to the columns (estimate/rotor_drag.rs). They change
    /// with the airspeed and the commands; each sample enters the sums with its own, and the
    /// drag shares are applied when the sums are assembled (estimate/split_sums.rs).
    pub fn set_rotor_drag(&mut self, drag: &[[f64; 4]; MAX_MOTORS]) {
        if drag.iter().flatten().all(|v| v.is_finite()) && *drag != self.drag {
            self.drag = *drag;
            self.has_drag = drag[..self.m].iter().flatten().any(|&v| v != 0.0);
            self.rebuild_columns();
        }
    }

    /// The columns of this instant, A + s·D with the current drag shares: what the
    /// continuous law and the diagnostics use.
    fn rebuild_columns(&mut self) {
        for i in 0..self.m {
            for r in 0..4 {
                let scale = if r == 0 { self.thrust_scale } else { 1.0 };
                self.scaled[i][r] = self.base[i][r] * scale;
                self.b0[i][r] = self.scaled[i][r] + self.drag_share[i] * self.drag[i][r];
            }
        }
        (self.g0, self.wb0) = weighted_columns(&self.cfg.row_weights, &self.b0, self.m);
    }

    /// The thrust row's weight by its measured noise, for the ambiguity test (None: not
    /// measured yet; the test then weighs it as the least squares do), and by what factor one
    /// explanation's misfit must exceed the other's for that row to decide.
    pub fn set_selection_weight(&mut self, w: Option<f64>, decisive_ratio: f64) {
        self.selection_weight = w.filter(|w| w.is_finite() && *w >= 0.0);
        self.decisive_ratio = decisive_ratio.max(1.0);
    }

    /// Whether an identification is under way (the onset hold). Once it has settled, the
    /// thrust row no longer names a set of motors the ℓ1 solution does not: the vehicle then
    /// flies at another tilt and airspeed than the calibration saw, and the sums since the
    /// onset read the thrust row's drift as a loss (the Monte-Carlo campaign: motor 8 dead at
    /// 3–10 m/s, 3 + 4 named 1.4–3 s later in 15 of 24 windy flights).
    pub fn set_identifying(&mut self, identifying: bool) {
        self.identifying = identifying;
    }

    /// The data's misfit of an η (not η̄) since the last onset (`restart_verdict`), within
    /// the forgetting window: with the row weights, and of the thrust row alone, unweighted.
    /// For diagnosis and tests.
    pub fn misfit(&self, eta: &[f64; MAX_MOTORS]) -> (f64, f64) {
        let mut x = [0.0; MAX_MOTORS];
        for i in 0..self.m {
            x[i] = eta[i] - 1.0;
        }
        self.verdict.misfit(self.m, &x)
    }

    /// An onset (estimate/onset.rs): the data from before it fit every explanation of the
    /// failure badly alike, and would blur the verdict between them; it starts afresh.
    pub fn restart_verdict(&mut self) {
        self.verdict = VerdictSums::default();
    }

    /// The last update's search doubted the named motors (`doubted`): the identification is
    /// still being decided.
    pub fn doubting(&self) -> bool {
        self.doubting
    }

    /// The last estimate is the alternative the thrust row chose over the ℓ1 solution.
    pub fn chosen_by_thrust(&self) -> bool {
        self.chosen_by_thrust
    }

    /// Back to "all motors healthy, no history".
    pub fn reset(&mut self) {
        self.sum_m = [[0.0; MAX_MOTORS]; MAX_MOTORS];
        self.sum_b = [0.0; MAX_MOTORS];
        self.split = SplitSums::default();
        self.drag_share = [0.5; MAX_MOTORS];
        self.sum_yy = 0.0;
        self.verdict = VerdictSums::default();
        self.chosen_by_thrust = false;
        self.chosen = 0;
        self.doubt_s = 0.0;
        self.doubt_set = 0;
        self.doubting = false;

        self.eta_bar = [0.0; MAX_MOTORS];
        self.alternative = [0.0; MAX_MOTORS];
        self.separation = f64::INFINITY;
        self.ambiguous = false;
        self.failed_s = [0.0; MAX_MOTORS];
        self.debiased = [0.0; MAX_MOTORS];
        self.rpm_flagged = 0;
        self.hi = [0.0; MAX_MOTORS];
        self.candidate_s = [0.0; MAX_MOTORS];
        self.candidates = 0;
        self.continuous.reset();
        self.window = None;
        self.restarted_fill_s = None;
        self.restart_age_s = f64::INFINITY;
    }

    /// Below `SLOW_AIRSPEED_MPS`, where the young-sums test holds.
    pub fn young_test_holds(&self) -> bool {
        self.slow
    }

    /// The vehicle's airspeed, m/s: the young-sums test (`YOUNG_SINGLE_OVER_PAIR`) holds only
    /// below `SLOW_AIRSPEED_MPS`.
    pub fn set_airspeed(&mut self, airspeed_mps: f64) {
        self.slow = !(airspeed_mps >= SLOW_AIRSPEED_MPS);
    }

    /// What the detection stage asks of the sums from the next update on ([`Window`]).
    pub fn set_window(&mut self, window: Window) {
        self.window_step = window;
    }

    /// One update with residual `y` (already net of the aerodynamic model), regressor thrust
    /// fractions `u` and the ceilings ESC rpm puts on η̂, if any.
    pub fn update(
        &mut self,
        dt_s: f64,
        y: &Vector4<f64>,
        u: &[f64; MAX_MOTORS],
        rpm: Option<&RpmCeiling>,
    ) -> Result<EtaEstimate, EffectivenessError> {
        let m = self.m;
        let mut decay = (-self.cfg.forgetting_rate_per_s * dt_s).exp();
        let zeta = self.cfg.zeta;
        let mut flagged = 0u16;
        for i in 0..m {
            let eta_max = rpm.map_or(f64::INFINITY, |c| c.eta_max[i]);
            self.hi[i] = if eta_max.is_nan() {
                0.0
            } else {
                (eta_max - 1.0).clamp(-1.0, 0.0)
            };
            // Proven below ζ: the ceiling is under it; it stays proven until the ceiling is
            // well above it, so that a ceiling hovering about ζ does not restart the sums.
            let was = self.rpm_flagged & (1 << i) != 0;
            if eta_max < zeta || (was && eta_max < 0.5 * (1.0 + zeta)) {
                flagged |= 1 << i;
            }
        }
        // A motor whose rpm starts (or stops) proving it failed marks a change point: the data
        // from before it describes another vehicle and would drag the fit (a dead rotor cannot
        // be reconciled with the healthy history by the others, whose η̂ ≤ 1), so it is dropped.
        if flagged != self.rpm_flagged {
            decay = 0.0;
            self.rpm_flagged = flagged;
        }
        self.last_dt_s = dt_s;
        let w = self.cfg.row_weights;
        let yy: f64 = (0..4).map(|r| w[r] * y[r] * y[r]).sum();
        self.sum_yy = decay * self.sum_yy + dt_s * yy;
        let sample = SplitSample {
            a: &self.scaled,
            d: &self.drag,
            w: &w,
            u,
            y,
            has_d: self.has_drag,
        };
        self.verdict.add(decay, dt_s, m, &sample, yy);
        self.split.add(decay, dt_s, m, &sample);
        self.restart_age_s += dt_s;
        if let Some(f) = &mut self.restarted_fill_s {
            *f = decay * *f + dt_s;
            if *f * self.cfg.forgetting_rate_per_s >= 0.99 {
                self.restarted_fill_s = None;
            }
        }
        match self.window_step {
            Window::Quiet => self.window = None,
            Window::Open | Window::Restart => {
                let w = self.window.get_or_insert_with(WindowSums::default);
                w.split.add(decay, dt_s, m, &sample);
                w.sum_yy = decay * w.sum_yy + dt_s * yy;
                w.fill_s = decay * w.fill_s + dt_s;
            }
        }
        if self.window_step == Window::Restart {
            if let Some(w) = self.window.take() {
                self.split = w.split;
                self.sum_yy = w.sum_yy;
                self.restarted_fill_s = Some(w.fill_s);
                self.restart_age_s = 0.0;
            }
            self.window_step = Window::Open;
        }
        self.split
            .assemble(m, &self.drag_share, &mut self.sum_m, &mut self.sum_b);
        self.verdict.assemble(m, &self.drag_share);
        let iterations = match self.cfg.method {
            EffectivenessMethod::L1Exact => self.solve_exact()?,
            EffectivenessMethod::Continuous => {
                self.continuous
                    .step(dt_s, y, u, &self.wb0, &self.g0, &self.hi, &mut self.eta_bar);
                self.debiased = self.eta_bar;
                self.separation = f64::INFINITY;
                self.ambiguous = false;
                0
            }
        };
        let mut out = EtaEstimate {
            raw: [1.0; MAX_MOTORS],
            shaped: [1.0; MAX_MOTORS],
            iterations,
            separation: self.separation,
            ambiguous: self.ambiguous,
            candidates: if self.ambiguous { self.candidates } else { 0 },
        };
        for i in 0..m {
            let eta = 1.0 + self.debiased[i];
            if !eta.is_finite() {
                return Err(EffectivenessError::NonFinite);
            }
            out.raw[i] = eta.clamp(0.0, 1.0);
            self.drag_share[i] = 1.0 / (1.0 + out.raw[i].sqrt());
            out.shaped[i] = shape(out.raw[i], self.cfg.zeta, self.cfg.xi);
            self.failed_s[i] = if out.raw[i] < self.cfg.xi {
                self.failed_s[i] + dt_s
            } else {
                0.0
            };
        }
        if self.has_drag {
            self.rebuild_columns();
        }
        Ok(out)
    }

    /// The QP of eq. 23: minimise ½ η̄ᵀ H η̄ + gᵀ η̄ on [−1, hi] with H = 2(M + ρI),
    /// g = −2b − γ, hi_i = 0 or the rpm ceiling's κ_i + margin − 1.
    fn solve_exact(&mut self) -> Result<usize, EffectivenessError> {
        let m = self.m;
        let mut g = [0.0; MAX_MOTORS];
        let trace: f64 = (0..m).map(|i| self.sum_m[i][i]).sum();
        let ridge = self.cfg.ridge * (trace / m as f64) + 1e-9;
        // Per-motor ℓ1 weights γ_i = γ·√M_ii / mean √M: the lasso on standardised regressors
        // (docs/estimator.md). Plain γ would make an outboard rotor, whose column B0_i·u_i is
        // larger, a cheaper explanation per unit of η̄ than the inboard rotor that really failed.
        let mean_scale = (0..m)
            .map(|i| self.sum_m[i][i].max(0.0).sqrt())
            .sum::<f64>()
            / m as f64;
        let fill = self.restarted_fill_s.map_or(1.0, |f| {
            (f * self.cfg.forgetting_rate_per_s).clamp(0.0, 1.0)
        });
        let gamma_mean = self.cfg.l1_weight * self.gamma_scale * fill;
        let mut gamma = [gamma_mean; MAX_MOTORS];
        if mean_scale > 0.0 {
            for i in 0..m {
                gamma[i] = gamma_mean * self.sum_m[i][i].max(0.0).sqrt() / mean_scale;
            }
        }
        // Reweighted ℓ1 (Candès, Wakin & Boyd 2008): a motor that has been below ξ for
        // `established_after_s` pays less ℓ1 to stay there, so the support found holds through
        // the re-allocation's transients instead of wandering to another set that fits the
        // last 0.2 s about as well (double failures: held 0–100 % → 100 % of the last second).
        // The data alone still brings a recovered motor back: the least squares want it at 1.
        for i in 0..m {
            // The search's choice counts as established too: the ℓ1 weights then lean towards
            // it, as reweighting would after it had held a while.
            let chosen = self.chosen & (1 << i) != 0;
            if chosen || (!self.ambiguous && self.failed_s[i] >= self.cfg.established_after_s) {
                gamma[i] *= self.cfg.established_l1_factor;
            }
            let proven_loss = -self.hi[i];
            if proven_loss > 0.0 {
                gamma[i] *= RPM_L1_EPS / (RPM_L1_EPS + proven_loss);
            }
        }
        for i in 0..m {
            for j in 0..m {
                self.hess[i][j] = 2.0 * self.sum_m[i][j];
            }
            self.hess[i][i] += 2.0 * ridge;
            g[i] = -2.0 * self.sum_b[i] - gamma[i];
        }
        let lo = [-1.0; MAX_MOTORS];
        let hi = self.hi;
        self.lin = g;
        let report = box_qp::solve(
            m,
            &self.hess,
            &g[..m],
            &lo[..m],
            &hi[..m],
            &mut self.eta_bar[..m],
        )?;
        // A motor held below `debias_candidate` for `debias_after_s` counts as suspected too:
        // a partial failure that leaves 64 % of the thrust reads about 0.84 through the ℓ1
        // shrinkage, above ζ for ever (SITL hover-m8-80), while a manoeuvre's dip is gone
        // within 0.2 s. It is tested for ambiguity and debiased like a motor below ζ.
        let mut selected = [false; MAX_MOTORS];
        for i in 0..m {
            let eta = 1.0 + self.eta_bar[i];
            self.candidate_s[i] = if eta < self.cfg.debias_candidate {
                self.candidate_s[i] + self.last_dt_s
            } else {
                0.0
            };
            selected[i] = eta < self.cfg.zeta
                || (self.candidate_s[i] > 0.0 && self.candidate_s[i] >= self.cfg.debias_after_s);
        }
        let mut iterations = report.iterations;
        // Debiasing (docs/estimator.md): the ℓ1 term both selects the failed motors and shrinks
        // their estimate towards 1 by about γ/(2M_ii). The selected motors are re-estimated by
        // the same least squares without the ℓ1 term, the others held at their ℓ1 value;
        // selection stays the ℓ1 one, the level becomes unbiased.
        let mut debias = [0.0; MAX_MOTORS];
        let mut any = false;
        let mut lo_d = [0.0; MAX_MOTORS];
        let mut hi_d = [0.0; MAX_MOTORS];
        for i in 0..m {
            let selected = selected[i];
            any |= selected;
            debias[i] = self.eta_bar[i];
            lo_d[i] = if selected { -1.0 } else { self.eta_bar[i] };
            hi_d[i] = if selected { hi[i] } else { self.eta_bar[i] };
            g[i] = -2.0 * self.sum_b[i] - if selected { 0.0 } else { gamma[i] };
        }
        if any {
            iterations += box_qp::solve(
                m,
                &self.hess,
                &g[..m],
                &lo_d[..m],
                &hi_d[..m],
                &mut debias[..m],
            )?
            .iterations;
            self.debiased = debias;
        } else {
            self.debiased = self.eta_bar;
        }
        // After the debiasing: the test compares debiased explanations, and may replace this
        // one by its alternative when the thrust row decides.
        iterations += self.test_ambiguity(&selected);
        self.check_supports();
        Ok(iterations)
    }

    /// The ambiguity test (docs/estimator.md, "Ambiguous failures"). The same QP is solved
    /// again with the motors the ℓ1 solution suspects (η̂ < ζ) held healthy: all of them, and
    /// each one below ξ alone. Each objective can only be higher; by how much at least,
    /// relative to the least-squares residual the best fit leaves, is the evidence that the
    /// suspected motors and no others lost their thrust. Some sets of
    /// rotors produce the same wrench at a steady command (on the octocopter, the opposite
    /// same-spin pairs 3+6 and 4+5, and 1+2 and 7+8), so in steady hover that evidence is nil
    /// however long the data: only a varied command separates them.
    fn test_ambiguity(&mut self, suspected: &[bool; MAX_MOTORS]) -> usize {
        let m = self.m;
        self.chosen_by_thrust = false;
        self.candidates = (0..m)
            .filter(|&i| suspected[i])
            .fold(0, |c, i| c | (1 << i));
        // A lone suspect is never ambiguous: with every thrust entry of B0 positive, the losses
        // of other motors reproduce one rotor's column only if that rotor's position and yaw
        // sign are a convex mix of theirs, which no rotor of the shipped layouts is.
        // Tested on one alone, the ratio reads the noise: in 7.5 m/s of turbulent flight a
        // dead motor 6, never in doubt, scored 0.1–0.3.
        // A suspect whose rpm proves it below ζ cannot be cleared: no alternative frees it.
        let flagged = self.rpm_flagged;
        let proven = move |i: usize| flagged & (1 << i) != 0;
        let unproven = (0..m).filter(|&i| suspected[i] && !proven(i)).count();
        if suspected.iter().filter(|&&s| s).count() < 2 || unproven == 0 {
            self.candidates = 0;
            self.separation = f64::INFINITY;
            self.settle_ambiguity(false, true);
            return 0;
        }
        let hi = self.hi;
        let objective = |x: &[f64; MAX_MOTORS]| -> f64 {
            (0..m)
                .map(|i| {
                    let hx: f64 = (0..m).map(|j| self.hess[i][j] * x[j]).sum();
                    x[i] * (0.5 * hx + self.lin[i])
                })
                .sum()
        };
        let optimum = objective(&self.eta_bar);
        // The data's own misfit Σ (y − B0Uη̄)ᵀW(y − B0Uη̄) of an η̄, without ℓ1 and ridge.
        let misfit = |x: &[f64; MAX_MOTORS]| -> f64 {
            let quad: f64 = (0..m)
                .map(|i| x[i] * (0..m).map(|j| self.sum_m[i][j] * x[j]).sum::<f64>())
                .sum();
            let lin: f64 = (0..m).map(|i| self.sum_b[i] * x[i]).sum();
            self.sum_yy - 2.0 * lin + quad
        };
        let best_misfit = misfit(&self.eta_bar);
        let rpm_shown = (0..m)
            .filter(|&i| suspected[i] && !proven(i))
            .all(|i| hi[i] < 0.0);
        // Alternative 0 clears every suspect; alternative k clears suspect k−1 alone, if it
        // is below ξ: a wrong set that shares a motor with the right one (1, 4, 7 read for
        // 4+5) is only caught that way.
        let mut gap = f64::INFINITY;
        let mut iterations = 0;
        for k in 0..=m {
            if k > 0
                && !(suspected[k - 1] && !proven(k - 1) && 1.0 + self.eta_bar[k - 1] < self.cfg.xi)
            {
                continue;
            }
            let mut lo = [-1.0; MAX_MOTORS];
            let mut x = if k == 0 {
                self.alternative
            } else {
                self.eta_bar
            };
            for i in 0..m {
                // Cleared: as healthy as its rpm allows.
                if (k == 0 && suspected[i] && !proven(i)) || k == i + 1 {
                    lo[i] = hi[i];
                    x[i] = hi[i];
                }
                x[i] = x[i].clamp(lo[i], hi[i]);
            }
            // H restricted to fewer free variables stays positive definite, so this cannot
            // fail where the main solve did not; if it does, that alternative is not counted
            // rather than the whole estimate reset.
            match box_qp::solve(
                m,
                &self.hess,
                &self.lin[..m],
                &lo[..m],
                &hi[..m],
                &mut x[..m],
            ) {
                Ok(r) => iterations += r.iterations,
                Err(_) => continue,
            }
            // Alternative 0 is another set of motors altogether: whether the data tells the two
            // apart is the data's misfit alone. The ℓ1 prior must not vote there: it prefers
            // the set that explains the moments with less lost thrust, and in hover two far
            // rotors at 0.68 cost less than the near ones at 0.23 that really failed (SITL
            // hover-m4m7-half). Alternative k asks whether suspect k is needed at all, where
            // the prior's preference for fewer failed motors is the tie-break.
            // Where rpm shows every unproven suspect losing thrust (a cap under 1), the other
            // set must add motors whose rpm shows nothing, and the prior, which rpm reweights
            // (`RPM_L1_EPS`), votes too: without it four pairs at 70 % kept at 7.5 m/s, their
            // estimate a blend of both sets about ζ, were neither named nor held ambiguous.
            let worse = if k == 0 && !rpm_shown {
                misfit(&x) - best_misfit
            } else {
                objective(&x) - optimum
            };
            gap = gap.min(worse.max(0.0));
            if k == 0 {
                self.alternative = x;
                match self.thrust_decides(&x) {
                    // Only if the search finds that set alone at its size: between twins
                    // (3 + 6 and 4 + 5, excitation off) the verdict named either, ratio ~90
                    // (it compares a blend of both with one of them), and named 4 + 5 for 3 + 6
                    // when 10 updates in a row were taken as enough.
                    ThrustVerdict::Alternative { debiased, ratio }
                        if self.identifying && self.confirmed(&debiased) =>
                    {
                        // The data, the thrust row included, fits the other set of motors far
                        // better: the ℓ1 prior chose the cheaper wrong one.
                        self.debiased = debiased;
                        self.eta_bar = x;
                        self.chosen_by_thrust = true;
                        self.candidates = 0;
                        self.separation = ratio;
                        self.settle_ambiguity(false, true);
                        return iterations;
                    }
                    ThrustVerdict::Current => continue,
                    _ => {}
                }
                for i in 0..m {
                    if 1.0 + x[i] < self.cfg.zeta {
                        self.candidates |= 1 << i;
                    }
                }
            }
        }
        let residual = best_misfit;
        // Noise keeps the residual away from 0 in flight; the floor keeps a noiseless
        // replay from dividing by it.
        let floor = 1e-6 * self.sum_yy + 1e-12;
        self.separation = gap / residual.max(floor);
        if !self.separation.is_finite() {
            self.separation = f64::INFINITY;
        }
        // Hysteresis: a separation that hovers about one threshold would toggle the mixer.
        let exit = self.cfg.ambiguity_separation;
        self.settle_ambiguity(self.separation < 0.5 * exit, self.separation > exit);
        iterations
    }

    /// Checks the estimate against the best explanations by one and by two motors
    /// (subset.rs), on the sums since the onset with the thrust row weighed by its noise. One
    /// that is unique at its size (its runner-up fits `decisive_ratio` worse), no larger than
    /// it need be (a pair only if it fits `decisive_ratio` better than the best single), and
    /// fits `decisive_ratio` better than the estimate replaces it. Where two explanations fit
    /// alike (3 + 6 and 4 + 5) nothing is replaced and the ambiguity test's verdict stands.
    fn check_supports(&mut self) {
        let m = self.m;
        let was_doubting = std::mem::take(&mut self.doubting);
        // rpm-proven motors are right by measurement; the search would not keep them. Nor
        // may it hold at full thrust a motor whose rpm caps it below that: its supports are
        // one or two motors with every other at η = 1 (closed loop, 5 + 6 at 70 % kept at
        // 7.5 m/s, both capped at 0.83: the search named motor 7 alone, with 5 and 6 at 1).
        if self.rpm_flagged != 0 || self.hi[..m].iter().any(|&h| h < 0.0) {
            self.chosen = 0;
            return;
        }
        let lost = self.lost(&self.debiased);
        if lost == 0 && self.chosen == 0 {
            return;
        }
        let Some(q) = self.search_sums() else {
            return;
        };
        let r = self.decisive_ratio;
        let current = q.misfit(m, &self.debiased);
        // A choice holds until the ℓ1 estimate fits decisively better, or its motors recover.
        if self.chosen != 0 {
            let kept = subset::fit(m, &q.mm, &q.b, q.c, &self.hi, self.chosen).filter(|f| {
                let failing = (0..m).any(|i| 1.0 + f.eta_bar[i] < self.cfg.zeta);
                failing && current * r >= f.misfit.max(q.floor)
            });
            match kept {
                Some(f) => {
                    self.apply_choice(&f, current);
                    return;
                }
                None => self.chosen = 0,
            }
        }
        // An estimate the ambiguity test found ambiguous has two explanations that fit alike:
        // the search would pick between twins by the noise.
        if lost == 0 || self.ambiguous || !self.identifying {
            return;
        }
        // One ranking of every support serves the choice and the doubt.
        let ranking = subset::rank(m, &q.mm, &q.b, q.c, &self.hi);
        let choice = self.unique_best(&q, &ranking).filter(|c| c.motors != lost);
        let Some(choice) = choice else {
            let held = was_doubting && self.doubt_s >= DOUBT_HOLD_S;
            let ratio = if held {
                PAIR_DOUBT_STAYS
            } else {
                PAIR_DOUBTS_SINGLE
            };
            let held_set = held && lost == self.doubt_set;
            if let Some(candidates) = self.doubted(&q, &ranking, lost, ratio, held_set) {
                self.doubt_s = if was_doubting && lost == self.doubt_set {
                    self.doubt_s + self.last_dt_s
                } else {
                    0.0
                };
                self.doubt_set = lost;
                self.doubting = true;
                if self.doubt_s >= DOUBT_HOLD_S {
                    self.candidates = candidates;
                    self.settle_ambiguity(true, false);
                }
            }
            return;
        };
        if current > r * choice.misfit.max(q.floor) {
            self.chosen = choice.motors;
            self.apply_choice(&choice, current);
        }
    }

    /// Motors below `debias_candidate` in η̄ `x` (bit i = motor i+1).
    fn lost(&self, x: &[f64; MAX_MOTORS]) -> u16 {
        (0..self.m)
            .filter(|&i| 1.0 + x[i] < self.cfg.debias_candidate)
            .fold(0u16, |b, i| b | (1 << i))
    }

    /// The sums since the onset with the thrust row weighed by its noise; None until the noise
    /// is measured.
    fn search_sums(&self) -> Option<SearchSums> {
        let m = self.m;
        let w0 = self.cfg.row_weights[0];
        let ws = self.selection_weight.filter(|&ws| ws >= w0)?;
        let e = ws - w0;
        let v = &self.verdict;
        let mut q = SearchSums {
            mm: [[0.0; MAX_MOTORS]; MAX_MOTORS],
            b: [0.0; MAX_MOTORS],
            c: v.yy + e * v.yyt,
            floor: 0.0,
        };
        for i in 0..m {
            q.b[i] = v.b[i] + e * v.bt[i];
            for j in 0..m {
                q.mm[i][j] = v.m[i][j] + e * v.mt[i][j];
            }
        }
        q.floor = 1e-6 * q.c + 1e-12;
        Some(q)
    }

    /// A partial loss named on one or two motors that another set of one or two explains
    /// `ratio` times better (`PAIR_DOUBTS_SINGLE` to enter, `PAIR_DOUBT_STAYS` to stay), where
    /// the search cannot say which (its best is not unique): the 135° pairs at 30 % loss against the rotor between them (docs/estimator.md,
    /// "Identifiability without rpm"). The candidates are the named motors and the two best
    /// pairs. Twins at unequal losses do not count (a single loss plus the other twin pair's:
    /// `unique_best`), nor does a near complete loss, whose neighbours can fit it better in
    /// forward flight (`PARTIAL_ETA`), unless the other set fits it
    /// `NEAR_COMPLETE_DOUBT` times better or the doubt has held on this set (`held`): then only
    /// `HELD_DOUBT_ETA` ends it.
    fn doubted(
        &self,
        q: &SearchSums,
        ranking: &subset::Ranking,
        lost: u16,
        ratio: f64,
        held: bool,
    ) -> Option<u16> {
        if lost.count_ones() > 2 {
            return None;
        }
        let named = subset::fit(self.m, &q.mm, &q.b, q.c, &self.hi, lost)?;
        let fl = |s: &subset::Support| s.misfit.max(q.floor);
        let young_doubt = self.restart_age_s < YOUNG_S
            && self.slow
            && lost.count_ones() == 1
            && self.best_disjoint_pair(q, lost) < YOUNG_SINGLE_OVER_PAIR * fl(&named);
        let pairs = || {
            ranking
                .pair
                .iter()
                .flatten()
                .filter(|p| !self.unequal_twins(p))
        };
        let better = pairs()
            .chain(ranking.single.iter().flatten())
            .filter(|s| s.motors != lost)
            .map(fl)
            .fold(f64::INFINITY, f64::min);
        let floor = if held || fl(&named) > NEAR_COMPLETE_DOUBT * better {
            HELD_DOUBT_ETA
        } else {
            PARTIAL_ETA
        };
        if young_doubt {
            return Some(pairs().fold(lost, |c, p| c | p.motors));
        }
        if (0..self.m).any(|i| lost & (1 << i) != 0 && 1.0 + self.debiased[i] < floor) {
            return None;
        }
        (fl(&named) > ratio * better).then(|| pairs().fold(lost, |c, p| c | p.motors))
    }

    /// The best explanation by one or two motors if it is unique at its size (its runner-up
    /// fits √`decisive_ratio` worse) and no larger than it need be (a pair only if it fits
    /// `PAIR_OVER_SINGLE`·`decisive_ratio` better than the best single).
    fn unique_best(&self, q: &SearchSums, ranking: &subset::Ranking) -> Option<subset::Support> {
        let r = self.decisive_ratio;
        let fl = |s: &subset::Support| s.misfit.max(q.floor);
        let unique = |slot: &[Option<subset::Support>; 2]| {
            slot[0].filter(|best| slot[1].is_none_or(|next| fl(&next) > r.sqrt() * fl(best)))
        };
        let single = ranking.single[0].map_or(f64::INFINITY, |s| fl(&s));
        let pair_wins = |p: &subset::Support| fl(p) * PAIR_OVER_SINGLE * r < single;
        // Twins at unequal losses are not unique (subset::twins): neither they nor the single
        // they beat are chosen (the campaign: motor 3 at 50 % at 3 m/s, the onset's thrust
        // transient read as 3 at 0.32 + 6 at 0.69, and motor 6 reported). At equal losses the
        // runner-up, the other twin pair, already tells.
        if ranking.pair[0].is_some_and(|p| self.unequal_twins(&p) && pair_wins(&p)) {
            return None;
        }
        match (unique(&ranking.single), unique(&ranking.pair)) {
            (_, Some(p)) if pair_wins(&p) => Some(p),
            (Some(s), _) if ranking.pair[0].is_none_or(|p| !pair_wins(&p)) => Some(s),
            _ => None,
        }
    }

    /// The misfit of the best pair that shares no motor with `lost`: the other explanation of a
    /// single loss (its two neighbours at about 30 % make its moment).
    fn best_disjoint_pair(&self, q: &SearchSums, lost: u16) -> f64 {
        let m = self.m;
        let mut best = f64::INFINITY;
        for i in 0..m {
            for j in i + 1..m {
                let set = (1u16 << i) | (1 << j);
                if set & lost != 0 {
                    continue;
                }
                if let Some(f) = subset::fit(m, &q.mm, &q.b, q.c, &self.hi, set) {
                    best = best.min(f.misfit.max(q.floor));
                }
            }
        }
        best
    }

    /// Twins (subset::twins) at losses more than `TWIN_UNEQUAL` apart.
    fn unequal_twins(&self, p: &subset::Support) -> bool {
        let i = p.motors.trailing_zeros() as usize;
        if i >= MAX_MOTORS || self.twins[i] & p.motors == 0 {
            return false;
        }
        let j = (p.motors & !(1 << i)).trailing_zeros() as usize;
        j < MAX_MOTORS && (p.eta_bar[i] - p.eta_bar[j]).abs() > TWIN_UNEQUAL
    }

    /// The verdict's alternative `x` stands: the search finds its motors (below
    /// `debias_candidate`) the unique best set.
    fn confirmed(&self, x: &[f64; MAX_MOTORS]) -> bool {
        let Some(q) = self.search_sums() else {
            return false;
        };
        let ranking = subset::rank(self.m, &q.mm, &q.b, q.c, &self.hi);
        self.unique_best(&q, &ranking)
            .is_some_and(|s| s.motors == self.lost(x))
    }

    /// The search's explanation becomes the estimate.
    fn apply_choice(&mut self, choice: &subset::Support, current: f64) {
        self.debiased = choice.eta_bar;
        self.eta_bar = choice.eta_bar;
        self.chosen_by_thrust = true;
        self.candidates = 0;
        self.separation = current / choice.misfit.max(1e-300);
        self.settle_ambiguity(false, true);
    }

    /// The thrust row's verdict between the debiased estimate and the alternative `x` that
    /// clears every suspect (itself debiased on its own motors below ζ), with the thrust row
    /// weighted by its measured noise instead of `row_weights[0]`. Both explain the moments;
    /// they differ in how much thrust is lost (docs/estimator.md, "Identifiability without
    /// rpm"), which the least squares, trusting that row least, and the ℓ1 prior, preferring
    /// less loss, cannot weigh.
    fn thrust_decides(&self, x: &[f64; MAX_MOTORS]) -> ThrustVerdict {
        let m = self.m;
        let w0 = self.cfg.row_weights[0];
        let Some(ws) = self.selection_weight.filter(|&ws| ws >= w0) else {
            return ThrustVerdict::Undecided;
        };
        let mut debiased = *x;
        let mut lo = [0.0; MAX_MOTORS];
        let mut hi = [0.0; MAX_MOTORS];
        let mut g = [0.0; MAX_MOTORS];
        let mut any = false;
        for i in 0..m {
            let free = 1.0 + x[i] < self.cfg.debias_candidate;
            any |= free;
            lo[i] = if free { -1.0 } else { x[i] };
            hi[i] = if free { self.hi[i] } else { x[i] };
            g[i] = if free {
                -2.0 * self.sum_b[i]
            } else {
                self.lin[i]
            };
        }
        if !any {
            return ThrustVerdict::Undecided;
        }
        if box_qp::solve(
            m,
            &self.hess,
            &g[..m],
            &lo[..m],
            &hi[..m],
            &mut debiased[..m],
        )
        .is_err()
        {
            return ThrustVerdict::Undecided;
        }
        let extra = ws - w0;
        let misfit = |x: &[f64; MAX_MOTORS]| -> f64 {
            let (all, thrust) = self.verdict.misfit(m, x);
            all + extra * thrust
        };
        let floor = 1e-6 * (self.verdict.yy + extra * self.verdict.yyt) + 1e-12;
        let current = misfit(&self.debiased).max(floor);
        let other = misfit(&debiased).max(floor);
        let ratio = self.decisive_ratio;
        // Where both fit alike, the one that needs fewer motors to have lost thrust: motor
        // failures are sparse, and the ℓ1 norm, which stands in for that count, cannot tell
        // here (with the thrust row fitted, both lose the same thrust, so the same ℓ1).
        let lost = |x: &[f64; MAX_MOTORS]| {
            (0..m)
                .filter(|&i| 1.0 + x[i] < self.cfg.debias_candidate)
                .count()
        };
        let sparser = lost(&debiased) < lost(&self.debiased);
        if current > ratio * other || (sparser && other <= current * ratio.sqrt()) {
            ThrustVerdict::Alternative {
                debiased,
                ratio: current / other,
            }
        } else if other > ratio * current {
            ThrustVerdict::Current
        } else {
            ThrustVerdict::Undecided
        }
    }

    /// Hysteresis on the separation.
    fn settle_ambiguity(&mut self, enter: bool, clear: bool) {
        if enter {
            self.ambiguous = true;
        } else if clear {
            self.ambiguous = false;
        }
    }

    /// The QP as last posed (m, H, g) on the box [−1, `last_upper()`], for checking against a
    /// reference solver, and its solution η̄.
    pub fn last_problem(&self) -> (usize, &Hessian, &[f64; MAX_MOTORS], &[f64; MAX_MOTORS]) {
        (self.m, &self.hess, &self.lin, &self.eta_bar)
    }

    /// The upper bounds of the last solve's box: 0, or the rpm ceiling minus 1.
    pub fn last_upper(&self) -> &[f64; MAX_MOTORS] {
        &self.hi
    }

    pub fn sums(&self) -> (&Hessian, &[f64; MAX_MOTORS]) {
        (&self.sum_m, &self.sum_b)
    }
}
