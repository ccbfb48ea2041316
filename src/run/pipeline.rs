//! The bridge's math in one synchronous struct: telemetry samples in, estimates and checked
//! mixer tables out. The tokio tasks of `nfft run`, `nfft replay` and the tests drive this
//! same struct, so what runs in flight is what was tested on logs.
//!
//! Data flows one way: telemetry → estimator (η̂, φâ) → allocation (B = B0·diag(η̂), eq. 4;
//! eq. 32–33) → factor table for `Motors_dynamic:load_factors` plus the NED acceleration
//! feed-forward −φâ/m.

use std::time::Duration;

use nalgebra::Vector3;

use super::uncontrollable::{Uncontrollable, UncontrollableWatch};
use super::washout::Washout;
use crate::allocate::attainable;
use crate::allocate::factors::{keep_failed_rows_nominal, table_for, AxisGains};
use crate::allocate::trim::{fit_trim, TrimLimits};
use crate::allocate::{
    ActuationMatrix, AllocationMatrix, Allocator, AllocatorSettings, BaselineSettings, Decision,
    MaxAuthority, Method, MinimumNormYaw, ProgramError, ProgramSettings, Px4Reinvert, Rejection,
};
use crate::estimate::config::EstimatorConfig;
use crate::estimate::excitation::Excitation;
use crate::estimate::nfft::{Estimate, Estimator, EstimatorError, Status};
use crate::estimate::residual::VehicleParams;
use crate::estimate::sample as es;
use crate::model::vehicle::GRAVITY_MSS;
use crate::model::{FactorTable, Vehicle, MAX_MOTORS};
use crate::telemetry::{Sample, SampleData};

use super::events::{Alarm, EventDetector, IdentificationEvent};

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
    #[error("allocation setup: {0}")]
    Allocation(String),
}

/// Wall-clock budget of one allocation solve in flight (`nfft run`'s bridge, via
/// [`PipelineConfig::in_flight`]). The allocation runs at most every 20 ms (the 50 Hz
/// allocation rate, and the channel sends at most one frame per 20 ms, docs/channel.md), and one
/// step solves at most twice (yaw given up, or the hover anchor falling back to the paper's
/// form): 10 ms a solve keeps a step inside one channel slot, so a table is never later than
/// the next slot. A solve takes about 0.2 ms and its p99 was 4.3 ms on a machine at load 8–9
/// (docs/allocation.md), so only a machine far busier than that runs out. When it does, the
/// last good table stays, the event is counted (`Pipeline::allocation_timeouts`) and the next
/// estimate tries again.
pub const FLIGHT_SOLVE_BUDGET: Duration = Duration::from_millis(10);

/// Washout time constant of the feed-forward, s: longer than the failure's first second,
/// which the feed-forward is there for, and short next to a leg of steady flight, whose drag
/// ArduCopter's velocity integrator holds by itself.
pub const FEEDFORWARD_WASHOUT_S: f64 = 2.0;

/// Which allocation turns B = B0·diag(η̂) into the mixer (`nfft evaluate` compares them).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AllocationMethod {
    /// Eq. 32–33 for thrust, roll and pitch, the minimum-norm yaw column (the bridge's).
    #[default]
    MaxAuthority,
    /// PX4's handling: a motor below ξ has its column zeroed, the rest pseudo-inverted.
    Px4Reinvert,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PipelineConfig {
    /// Allocation runs when the estimate changes, at most this often (issue: default 50 Hz).
    pub allocation_rate_hz: f64,
    /// A change of any shaped η̂ smaller than this is not a change.
    pub eta_change: f64,
    /// Keep the failed motor's row at its nominal value (paper §IV-A, persistent excitation).
    pub keep_failed_rows_nominal: bool,
    /// Send −φâ/m as the position controller's acceleration offset (eq. 6's −φâ term).
    pub feedforward: bool,
    /// Largest feed-forward magnitude sent, m/s² (the Lua side bounds it again).
    pub feedforward_max_mps2: f64,
    /// Send only the changing part of −φâ/m, its steady part low-passed out with this time
    /// constant, s; 0 sends the whole of it, as eq. 25 has it. Every position controller this
    /// project flies, ArduCopter's and the embedded vehicle's (sim/fc/offsets.rs), turns a held
    /// acceleration offset into a position offset or, above its acceleration limit, into speed
    /// (run/washout.rs), so the default washes it out everywhere.
    pub feedforward_washout_s: f64,
    /// A motor's drop below ζ must hold this long before the allocation acts on it (and
    /// before it is reported): manoeuvres shake η̂ for a few updates.
    pub confirm_ms: u64,
    /// Estimation runs only while armed and at least this high above the take-off point:
    /// on the ground the ground's reaction is a residual no motor model explains.
    pub min_altitude_m: f64,
    /// Carry the estimator's unexplained moment about these axes [roll, pitch, yaw] in the
    /// failure table's thrust column (allocate/trim.rs); never in the nominal table. Yaw only
    /// by default: ArduCopter's roll and pitch integrators hold a steady moment within a
    /// fraction of a second, and their residual right after a failure is the failure's own
    /// transient, which a trim would only echo (demo: roll/pitch peaks 10 → 12° with them).
    pub moment_trim_axes: [bool; 3],
    /// Largest trim per axis, as a fraction of the healthy vehicle's attainable moment on it.
    pub moment_trim_max_fraction: f64,
    /// The trimmed table must keep this fraction of the untrimmed table's moment range.
    pub moment_trim_min_room: f64,
    /// A trim that moved less than this on every axis is not a change, N·m.
    pub moment_trim_change_nm: f64,
    pub allocation: AllocationMethod,
    /// Wall-clock limit of each allocation solve after start-up. `None` (the default) for
    /// everything whose result is a figure or a state: set-up, `nfft evaluate`, the demo's
    /// in-process flights, replay. Only a flight sets one ([`PipelineConfig::in_flight`]).
    pub solve_budget: Option<Duration>,
}

impl PipelineConfig {
    /// This configuration as flown: allocation solves bounded by [`FLIGHT_SOLVE_BUDGET`] unless
    /// a budget was already chosen. Start-up stays unbounded either way.
    pub fn in_flight(mut self) -> Self {
        self.solve_budget.get_or_insert(FLIGHT_SOLVE_BUDGET);
        self
    }
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            allocation_rate_hz: 50.0,
            eta_change: 0.02,
            keep_failed_rows_nominal: true,
            feedforward: true,
            feedforward_max_mps2: 3.0,
            feedforward_washout_s: FEEDFORWARD_WASHOUT_S,
            min_altitude_m: 1.0,
            confirm_ms: super::events::DEFAULT_CONFIRM_MS,
            moment_trim_axes: [false, false, true],
            moment_trim_max_fraction: 0.5,
            moment_trim_min_room: 0.25,
            moment_trim_change_nm: 0.02,
            allocation: AllocationMethod::MaxAuthority,
            solve_budget: None,
        }
    }
}

/// A new mixer for the flight controller, already checked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MixerCommand {
    pub time_us: u64,
    pub table: FactorTable,
    pub decision: Decision,
    /// The shaped η̂ the table was built for.
    pub eta: [f64; MAX_MOTORS],
    /// True when every motor is healthy and this is the vehicle's own nominal table.
    pub nominal: bool,
    /// The moment (N·m, body roll/pitch/yaw) the thrust column makes at hover thrust: minus
    /// the disturbance it cancels.
    pub trim_nm: Vector3<f64>,
    /// Only the trim moved: the allocation (and `decision`) are the previous solve's.
    pub trim_only: bool,
    /// Yaw has no two-sided authority but keeps a column at the lowest priority (a hexa-X
    /// after a failure: allocate/yaw_column.rs), so the heading may drift one way.
    pub yaw_one_sided: bool,
}

/// The estimator's view of one telemetry sample; `None` for what it does not take (heartbeats,
/// servo ports past the first). ESC telemetry comes four motors a message, so `rpm` holds the
/// latest of every motor between messages.
pub fn estimator_sample(s: &Sample, rpm: &mut [f64; MAX_MOTORS]) -> Option<es::Sample> {
    let t = s.time_boot_us;
    Some(match s.data {
        SampleData::Imu(i) => es::Sample::Imu(es::ImuSample {
            time_us: t,
            specific_force_mps2: i.specific_force_body_mps2,
            gyro_rps: i.gyro_body_radps,
        }),
        SampleData::Attitude(a) => es::Sample::Attitude(es::AttitudeSample {
            time_us: t,
            body_to_ned: a.attitude,
        }),
        SampleData::Position(p) => es::Sample::Velocity(es::VelocitySample {
            time_us: t,
            velocity_ned_mps: p.velocity_ned_mps,
        }),
        SampleData::Servo(sv) if sv.port == 0 => {
            let mut pwm = [0u16; MAX_MOTORS];
            pwm.copy_from_slice(&sv.pwm_us[..MAX_MOTORS]);
            es::Sample::Motors(es::MotorSample {
                time_us: t,
                outputs: es::MotorOutputs::PwmUs(pwm),
            })
        }
        SampleData::Esc(e) => {
            let first = usize::from(e.first_motor);
            for (k, &r) in e.rpm.iter().enumerate() {
                if let Some(slot) = rpm.get_mut(first + k) {
                    *slot = r;
                }
            }
            es::Sample::Rpm(es::RpmSample {
                time_us: t,
                rpm: *rpm,
            })
        }
        SampleData::Servo(_) | SampleData::Heartbeat(_) => return None,
    })
}

pub struct Pipeline {
    estimator: Estimator,
    /// What a fresh estimator is built from at each take-off.
    make_estimator: Box<dyn Fn() -> Result<Estimator, EstimatorError> + Send>,
    altitude_m: f64,
    flying: bool,
    allocator: Allocator<Box<dyn Method + Send>>,
    gains: AxisGains,
    b0: ActuationMatrix,
    b: ActuationMatrix,
    nominal: FactorTable,
    motor_count: usize,
    mass_kg: f64,
    cfg: PipelineConfig,
    rpm: [f64; MAX_MOTORS],
    armed: bool,
    last_alloc_us: Option<u64>,
    allocated_eta: [f64; MAX_MOTORS],
    allocated_trim: Vector3<f64>,
    /// The last solve's decision, which a trim-only update carries on.
    last_decision: Decision,
    uncontrollable: UncontrollableWatch,
    trimmed: AllocationMatrix,
    trim_limits: TrimLimits,
    /// ξ of eq. 24: a failed motor whose raw η̂ is back above it is coming back.
    xi: f64,
    latest: Option<Estimate>,
    detector: EventDetector,
    events: Vec<IdentificationEvent>,
    /// η given from outside (`nfft evaluate`'s omniscient controller), replacing η̂ for the mixer.
    known_eta: Option<[f64; MAX_MOTORS]>,
    /// Excites the vehicle while the identification is ambiguous; its current output, NED m/s².
    excitation: Excitation,
    excitation_ned: Vector3<f64>,
    /// Allocation solves that ran out of `solve_budget` (the last good table stayed).
    allocation_timeouts: u64,
    washout: Option<Washout>,
    /// φâ as the feed-forward sends it (washed out or whole), N, NED.
    feedforward_force_ned_n: Vector3<f64>,
}

impl Pipeline {
    pub fn new(
        vehicle: &Vehicle,
        est: EstimatorConfig,
        cfg: PipelineConfig,
    ) -> Result<Pipeline, PipelineError> {
        let zeta = est.effectiveness.zeta;
        let xi = est.effectiveness.xi;
        let b0 = vehicle.b0();
        let m = vehicle.motor_count();
        // The estimator's prior on the drag basis comes from the vehicle file's aero model.
        let est = est.with_vehicle_drag_prior(vehicle);
        let est_action = est.on_uncontrollable.clone();
        let excitation = Excitation::new(est.excitation.clone());
        let v = vehicle.clone();
        let make_estimator =
            Box::new(move || Estimator::new(VehicleParams::from_vehicle(&v), est.clone()));
        let estimator = make_estimator()?;
        let uncontrollable = UncontrollableWatch::new(est_action.action, est_action.confirm_s);
        let settings = ProgramSettings {
            hover_throttle: vehicle.hover_thrust_fraction(),
            ..ProgramSettings::default()
        };
        let setup_error = |e: Rejection| PipelineError::Allocation(e.to_string());
        // Start-up always solves without a wall-clock limit (MaxAuthority::new ignores one):
        // the budget only bounds the solves a flight makes after it.
        let program = MaxAuthority::new(&b0, settings).map_err(setup_error)?;
        let nominal_a = program.nominal().clone();
        let reach = attainable(&nominal_a, vehicle.mass_kg() * GRAVITY_MSS, 1e-9);
        let trim_limits = TrimLimits {
            max_nm: std::array::from_fn(|k| {
                reach.positive_nm[k].min(reach.negative_nm[k]) * cfg.moment_trim_max_fraction
            }),
            min_room_fraction: cfg.moment_trim_min_room,
        };
        let method: Box<dyn Method + Send> = match cfg.allocation {
            // Eq. 32–33 for thrust, roll and pitch; the minimum-norm yaw column (allocate/yaw_column.rs).
            AllocationMethod::MaxAuthority => Box::new(MinimumNormYaw::new(program)),
            AllocationMethod::Px4Reinvert => Box::new(Px4Reinvert::new(
                &b0,
                BaselineSettings {
                    hover_thrust_n: vehicle.mass_kg() * GRAVITY_MSS,
                    max_condition: ProgramSettings::default().max_condition,
                },
                xi,
            )),
        };
        let mut allocator = Allocator::new(method, Some(nominal_a), AllocatorSettings::default());
        allocator
            .method_mut()
            .set_time_limit(budget_s(cfg.solve_budget))
            .map_err(|e| setup_error(Rejection::Solver(e)))?;
        let nominal = vehicle.nominal_factors();
        let gains =
            AxisGains::of(&b0, &nominal).map_err(|e| PipelineError::Allocation(e.to_string()))?;
        let detector = EventDetector::as_bridge_runs_it(zeta, xi, cfg.confirm_ms, &b0);
        Ok(Pipeline {
            estimator,
            make_estimator,
            altitude_m: 0.0,
            flying: false,
            allocator,
            gains,
            b: b0.clone(),
            b0,
            nominal,
            motor_count: m,
            mass_kg: vehicle.mass_kg(),
            cfg,
            rpm: [f64::NAN; MAX_MOTORS],
            armed: false,
            last_alloc_us: None,
            allocated_eta: [1.0; MAX_MOTORS],
            allocated_trim: Vector3::zeros(),
            last_decision: Decision::Applied,
            uncontrollable,
            trimmed: AllocationMatrix::zeros(m),
            trim_limits,
            latest: None,
            detector,
            xi,
            events: Vec::new(),
            known_eta: None,
            excitation,
            excitation_ned: Vector3::zeros(),
            allocation_timeouts: 0,
            washout: (cfg.feedforward_washout_s.is_finite() && cfg.feedforward_washout_s > 0.0)
                .then(|| Washout::new(cfg.feedforward_washout_s)),
            feedforward_force_ned_n: Vector3::zeros(),
        })
    }

    /// Allocation solves that ran out of the flight's `solve_budget` so far. Always 0 without
    /// a budget.
    pub fn allocation_timeouts(&self) -> u64 {
        self.allocation_timeouts
    }

    /// Changes the wall-clock budget of the solves from the next allocation on (`None`: none).
    pub fn set_solve_budget(&mut self, budget: Option<Duration>) -> Result<(), PipelineError> {
        self.allocator
            .method_mut()
            .set_time_limit(budget_s(budget))
            .map_err(|e| PipelineError::Allocation(Rejection::Solver(e).to_string()))?;
        self.cfg.solve_budget = budget;
        Ok(())
    }

    /// Makes the mixer follow `eta` (index i = motor i+1) instead of the estimate, from the next
    /// `allocate` on; `None` goes back to η̂. The estimator and its events run on regardless.
    pub fn set_known_effectiveness(&mut self, eta: Option<&[f64]>) {
        self.known_eta = eta.map(|e| {
            let mut k = [1.0; MAX_MOTORS];
            for (k, &e) in k.iter_mut().zip(e) {
                *k = e.clamp(0.0, 1.0);
            }
            k
        });
    }

    pub fn nominal_table(&self) -> &FactorTable {
        &self.nominal
    }

    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    pub fn latest(&self) -> Option<&Estimate> {
        self.latest.as_ref()
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Armed and above `min_altitude_m`: the estimate means something.
    pub fn flying(&self) -> bool {
        self.flying
    }

    fn update_flying(&mut self) {
        let flying = self.armed && self.altitude_m >= self.cfg.min_altitude_m;
        if flying && !self.flying {
            // A take-off: start from the prior (all motors healthy, no residual force) rather
            // than from whatever the ground taught the last estimator.
            if let Ok(e) = (self.make_estimator)() {
                self.estimator = e;
            }
            self.excitation.reset();
            self.excitation_ned = Vector3::zeros();
            if let Some(w) = &mut self.washout {
                w.reset();
            }
            self.allocated_eta = [1.0; MAX_MOTORS];
        }
        self.flying = flying;
    }

    /// Feeds one telemetry sample; returns the estimate when it produced a new one.
    pub fn push(&mut self, s: &Sample) -> Option<Estimate> {
        match s.data {
            SampleData::Position(p) => {
                self.altitude_m = -p.position_ned_m.z;
                self.update_flying();
            }
            SampleData::Heartbeat(h) => {
                self.armed = h.armed;
                self.update_flying();
            }
            _ => {}
        }
        let sample = estimator_sample(s, &mut self.rpm)?;
        if !self.flying && matches!(sample, es::Sample::Imu(_)) {
            return None;
        }
        let est = self.estimator.update(&sample);
        if matches!(est.status, Status::Updated | Status::Reset(_)) {
            self.latest = Some(est);
            // An ambiguous η̂ names one of several sets of motors that fit equally: it is neither
            // reported nor acted on, and the excitation runs until the data tells them apart.
            let ambiguous = est.ambiguous && self.known_eta.is_none();
            // A crossing must hold for `confirm_ms` of estimates that can be acted on: one
            // begun just before an ambiguity is not confirmed by the ambiguity's length
            // (SITL hover-m4m7-half without rpm named motor 2 for 45 ms that way), and one
            // made in doubt waits the doubt out.
            self.detector.observe_estimate(
                est.time_us / 1000,
                &est.eta_raw[..self.motor_count],
                &self.estimator.last_rpm().eta_max[..self.motor_count],
                ambiguous,
                est.doubted && self.known_eta.is_none(),
                Alarm {
                    raised: est.detection.alarm,
                    young_test: est.young_test,
                },
                &mut self.events,
            );
            self.excitation_ned = self.excitation.step(est.time_us, ambiguous);
            self.feedforward_force_ned_n = match &mut self.washout {
                Some(w) => w.step(est.time_us, est.residual_force_ned_n),
                None => est.residual_force_ned_n,
            };
            Some(est)
        } else {
            None
        }
    }

    /// Failure events confirmed since the last call (identified / cleared), oldest first.
    pub fn take_events(&mut self, out: &mut Vec<IdentificationEvent>) {
        out.append(&mut self.events);
    }

    /// Whether the excitation of an ambiguous identification is running.
    pub fn exciting(&self) -> bool {
        self.excitation.active()
    }

    /// The NED acceleration offset for the position controller: −φâ/m (eq. 25's −φâ: the
    /// thrust must supply what the residual force takes away) plus the excitation of an
    /// ambiguous identification, bounded. `None` when there is nothing to send.
    pub fn feedforward_ned_mps2(&self, est: &Estimate) -> Option<Vector3<f64>> {
        let exciting = self.excitation.active();
        if !self.cfg.feedforward && !exciting {
            return None;
        }
        let mut a = Vector3::zeros();
        if self.cfg.feedforward {
            a = if self.washout.is_some() {
                -self.feedforward_force_ned_n / self.mass_kg
            } else {
                -est.residual_force_ned_n / self.mass_kg
            };
            if !a.iter().all(|v| v.is_finite()) {
                if !exciting {
                    return None;
                }
                a = Vector3::zeros();
            }
        }
        a += self.excitation_ned;
        let n = a.norm();
        Some(if n > self.cfg.feedforward_max_mps2 {
            a * (self.cfg.feedforward_max_mps2 / n)
        } else {
            a
        })
    }

    /// A confirmed failure the allocation cannot fly, once, when it is due (run/uncontrollable.rs):
    /// call after [`Pipeline::allocate`] with the same estimate.
    pub fn uncontrollable(&mut self, est: &Estimate) -> Option<Uncontrollable> {
        let mask = |f: &dyn Fn(usize) -> bool| {
            (0..self.motor_count)
                .filter(|&i| f(i))
                .fold(0u16, |m, i| m | 1 << i)
        };
        let confirmed = mask(&|i| self.detector.is_degraded(i));
        // The motors the last solve was for: the η̂ it allocated, healthy ones shaped to 1.
        let refused = uncontrollable_refusal(&self.last_decision)
            .then(|| mask(&|i| self.allocated_eta[i] < 1.0));
        self.uncontrollable
            .step(est.time_us, est.ambiguous, confirmed, refused)
    }

    /// A new mixer when the estimate changed enough and the rate limit allows; `None` otherwise.
    /// A solve that ran out of `solve_budget` gives the table in force (`KeptLastGood`), or
    /// `None` before the first, and is retried at the next estimate the rate limit lets through.
    pub fn allocate(&mut self, est: &Estimate) -> Option<MixerCommand> {
        let m = self.motor_count;
        // The mixer in use stays until the identification is unambiguous (see `push`).
        if est.ambiguous && self.known_eta.is_none() {
            return None;
        }
        // Only confirmed failures reach the mixer; an unconfirmed dip counts as healthy.
        let mut eta = est.eta;
        for (i, e) in eta.iter_mut().enumerate().take(m) {
            if !self.detector.is_degraded(i) {
                *e = 1.0;
            }
        }
        if let Some(known) = self.known_eta {
            eta = known;
        }
        let est = &Estimate { eta, ..*est };
        let changed =
            (0..m).any(|i| (est.eta[i] - self.allocated_eta[i]).abs() > self.cfg.eta_change);
        let healthy = (0..m).all(|i| est.eta[i] >= 1.0);
        let trim_on = self.cfg.moment_trim_axes.iter().any(|&a| a);
        let mut disturbance = est.moment_disturbance_nm;
        for (k, &on) in self.cfg.moment_trim_axes.iter().enumerate() {
            if !on {
                disturbance[k] = 0.0;
            }
        }
        // A failed motor coming back takes the asymmetry the trim was for with it, and the
        // fault model, still counting it out, would read its thrust as a disturbance.
        let recovering = (0..m).any(|i| est.eta[i] <= 0.0 && est.eta_raw[i] > self.xi);
        if recovering {
            disturbance = Vector3::zeros();
        }
        let trim_moved = trim_on
            && !healthy
            && (disturbance - self.allocated_trim).amax() > self.cfg.moment_trim_change_nm;
        if !changed && !trim_moved {
            return None;
        }
        let period_us = (1e6 / self.cfg.allocation_rate_hz.max(0.1)) as u64;
        if self
            .last_alloc_us
            .is_some_and(|t| est.time_us < t + period_us)
        {
            return None;
        }
        self.last_alloc_us = Some(est.time_us);
        let previous_eta = std::mem::replace(&mut self.allocated_eta, est.eta);
        if healthy {
            self.allocated_trim = Vector3::zeros();
            return Some(MixerCommand {
                time_us: est.time_us,
                table: self.nominal,
                decision: Decision::Applied,
                eta: est.eta,
                nominal: true,
                trim_nm: Vector3::zeros(),
                trim_only: false,
                yaw_one_sided: false,
            });
        }
        // A trim alone re-uses the checked allocation; only a new η̂ re-solves.
        let decision = if changed {
            for i in 0..m {
                for r in 0..4 {
                    self.b[(r, i)] = self.b0[(r, i)] * est.eta[i].clamp(0.0, 1.0);
                }
            }
            let decision = self.allocator.step(&self.b);
            if timed_out(&decision) {
                // The table in force stays; this η̂ counts as not yet allocated, so the next
                // estimate after the rate limit solves again instead of waiting for η̂ to move.
                self.allocation_timeouts += 1;
                self.allocated_eta = previous_eta;
            } else {
                self.last_decision = decision;
            }
            decision
        } else {
            self.last_decision
        };
        let current = self.allocator.current()?;
        let mut table = table_for(&current.a, &self.gains).ok()?;
        let mut trim = Vector3::zeros();
        if trim_on {
            let thrust_ref = self.mass_kg * GRAVITY_MSS;
            if let Some(made) = fit_trim(
                &current.a,
                &current.envelope,
                &disturbance,
                thrust_ref,
                &self.trim_limits,
                &mut self.trimmed,
            ) {
                // A table with a negative throttle factor is not used.
                if let Ok(t) = table_for(&self.trimmed, &self.gains) {
                    if t.rows().iter().all(|r| r.throttle >= 0.0) {
                        table = t;
                        trim = made;
                    }
                }
            }
        }
        self.allocated_trim = disturbance;
        if self.cfg.keep_failed_rows_nominal
            && keep_failed_rows_nominal(&mut table, &self.nominal, est.failed_mask()).is_err()
        {
            return None;
        }
        Some(MixerCommand {
            time_us: est.time_us,
            table,
            decision,
            eta: est.eta,
            nominal: false,
            trim_nm: trim,
            trim_only: !changed,
            yaw_one_sided: current.envelope.yaw_one_sided_nm.is_some(),
        })
    }
}

/// Whether a solve was refused because the motors left cannot control the vehicle (not for a
/// solver's or a check's reason, which the last good table answers).
fn uncontrollable_refusal(decision: &Decision) -> bool {
    matches!(
        decision,
        Decision::KeptLastGood(Rejection::Uncontrollable { .. })
            | Decision::NoAllocation(Rejection::Uncontrollable { .. })
    )
}

fn budget_s(budget: Option<Duration>) -> f64 {
    budget.map_or(f64::INFINITY, |d| d.as_secs_f64())
}

fn timed_out(decision: &Decision) -> bool {
    matches!(
        decision,
        Decision::KeptLastGood(Rejection::Solver(ProgramError::Timeout))
            | Decision::NoAllocation(Rejection::Solver(ProgramError::Timeout))
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::nfft::Status;

    fn pipeline(cfg: PipelineConfig) -> Pipeline {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let vehicle = Vehicle::load(root.join("params/octocopter.toml")).unwrap();
        Pipeline::new(&vehicle, EstimatorConfig::default(), cfg).unwrap()
    }

    fn estimate(time_us: u64) -> Estimate {
        Estimate {
            time_us,
            motor_count: 8,
            eta: [1.0; MAX_MOTORS],
            eta_raw: [1.0; MAX_MOTORS],
            residual_force_body_n: Vector3::zeros(),
            residual_force_ned_n: Vector3::zeros(),
            residual_wrench: nalgebra::Vector4::zeros(),
            moment_disturbance_nm: Vector3::zeros(),
            ambiguous: false,
            separation: f64::INFINITY,
            candidates: 0,
            doubted: false,
            onset_hold: false,
            innovation: [f64::NAN; 3],
            detection: Default::default(),
            young_test: true,
            status: Status::Updated,
        }
    }

    fn dead(motors: &[usize]) -> [f64; 8] {
        let mut eta = [1.0; 8];
        for &m in motors {
            eta[m - 1] = 0.0;
        }
        eta
    }

    const TIMEOUT: Decision = Decision::KeptLastGood(Rejection::Solver(ProgramError::Timeout));

    #[test]
    fn only_a_flight_bounds_its_solves_and_start_up_never() {
        assert_eq!(PipelineConfig::default().solve_budget, None);
        let flown = PipelineConfig::default().in_flight();
        assert_eq!(flown.solve_budget, Some(FLIGHT_SOLVE_BUDGET));
        let chosen = PipelineConfig {
            solve_budget: Some(Duration::from_millis(3)),
            ..PipelineConfig::default()
        };
        assert_eq!(
            chosen.in_flight().solve_budget,
            Some(Duration::from_millis(3))
        );
        // A budget no solve can meet still builds the pipeline: set-up is not bounded.
        let p = pipeline(PipelineConfig {
            solve_budget: Some(Duration::from_nanos(1)),
            ..PipelineConfig::default()
        });
        assert_eq!(p.allocation_timeouts(), 0);
        // A zero budget is a settings error named as such, not a panic.
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let vehicle = Vehicle::load(root.join("params/octocopter.toml")).unwrap();
        let zero = PipelineConfig {
            solve_budget: Some(Duration::ZERO),
            ..PipelineConfig::default()
        };
        let err = Pipeline::new(&vehicle, EstimatorConfig::default(), zero)
            .err()
            .unwrap();
        assert!(
            err.to_string().contains("time_limit_s must be positive"),
            "{err}"
        );
    }

    #[test]
    fn a_solve_out_of_budget_keeps_the_table_is_counted_and_retried() {
        let mut p = pipeline(PipelineConfig::default());
        p.set_known_effectiveness(Some(&dead(&[6])));
        let t0 = 10_000_000;
        let first = p.allocate(&estimate(t0)).expect("motor 6 out: a new table");
        assert_eq!(first.decision, Decision::Applied);
        let in_force = p.allocator.current().unwrap().a.clone();

        // A budget no solve can meet stands for a machine too busy for the real one.
        p.set_solve_budget(Some(Duration::from_nanos(1))).unwrap();
        p.set_known_effectiveness(Some(&dead(&[3, 6])));
        let period = 20_000;
        let late = p
            .allocate(&estimate(t0 + period))
            .expect("the table in force");
        assert_eq!(late.decision, TIMEOUT);
        assert_eq!(p.allocation_timeouts(), 1);
        assert_eq!(p.allocator.current().unwrap().a, in_force);
        // Motor 3's row is the only one that may differ (kept nominal for excitation).
        for (k, (a, b)) in late.table.rows().iter().zip(first.table.rows()).enumerate() {
            if k != 2 {
                assert_eq!(a, b, "motor {}", k + 1);
            }
        }
        // Inside the rate limit nothing runs; after it the same η̂ is tried again.
        assert!(p.allocate(&estimate(t0 + period + 5_000)).is_none());
        assert_eq!(p.allocation_timeouts(), 1);
        let again = p.allocate(&estimate(t0 + 2 * period)).unwrap();
        assert_eq!((again.decision, p.allocation_timeouts()), (TIMEOUT, 2));

        // With time to solve, the retry lands the double-failure table.
        p.set_solve_budget(None).unwrap();
        let solved = p.allocate(&estimate(t0 + 3 * period)).unwrap();
        assert!(solved.decision.is_new(), "{:?}", solved.decision);
        assert_ne!(p.allocator.current().unwrap().a, in_force);
        assert_eq!(p.allocation_timeouts(), 2);
        // Allocated now: the same η̂ is not solved again.
        assert!(p.allocate(&estimate(t0 + 4 * period)).is_none());
    }
}
