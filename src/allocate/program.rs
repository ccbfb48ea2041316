//! The max-control-authority program (paper eq. 32) on clarabel, and the eq. 33 rescaling.
//!
//! Variables: the columns Ā_T, Ā_R, Ā_P, Ā_Y (m each) and slacks t ≥ |Ā − Ā0| (m each), so
//! the ℓ1 form of −‖Ā − Ā0‖ keeps the program a linear program, as the paper says it is.
//! Because B_{R,P,Y}·Ā_T = 0, the objective of eq. 32 reduces to
//!   h·B_T Ā_T + 2·Σ_{i∈R,P,Y} B_i Ā_i − λ·Σ t.
//! Each term is divided by the nominal row size Σ|B0_r,·| so newtons and newton-metres weigh
//! alike, and λ is small: the deviation term only breaks ties (a motor on an axis' zero line,
//! a failed motor), which is what makes the nominal case land exactly on sign(Bᵀ).
//! docs/allocation.md has the full statement and where it departs from the paper.
//!
//! `Anchor::HoverThrust` (the default) puts the torque vertices at the nominal hover thrust
//! instead of at h·Ā_T, and falls back to the paper's form when that is infeasible.
//!
//! The solver is set up once per motor count (`column_program`: all axes, yaw given up, and the
//! same two anchored); a solve writes B into the constraint values and the objective, and
//! re-solves.

use nalgebra::Matrix4;

use super::column_program::ColumnProgram;
use super::controllability::{axis_to_drop, require_nonzero_rows, row_scales};
use super::envelope::Envelope;
use super::{validate_input, ActuationMatrix, AllocationMatrix, Axis, Method, Rejection, Solved};

/// The −‖Ā − Ā0‖ term of eq. 32.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Deviation {
    /// λ·Σ|Ā − Ā0| through slacks: the program stays a linear program.
    L1,
    /// ½λ·‖Ā − Ā0‖²_F: a QP with a diagonal P and no slacks, about half the size.
    SquaredFrobenius,
}

/// Where the torque vertices of eq. 32 sit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Anchor {
    /// As the paper writes it: at h·Ā_T with 0 ≤ Ā_T ≤ 1 and B_T·Ā_T maximised. After a
    /// failure B_T·Ā_T shrinks, so the vertices sit below the thrust the vehicle hovers at.
    Throttle,
    /// At the nominal hover thrust: h·B_T·Ā_T = h·Σ B0_T (and h·Ā_T ≤ 1 in place of Ā_T ≤ 1),
    /// so the authority is maximised where the vehicle actually flies. Falls back to
    /// `Throttle` when the remaining motors cannot hold hover thrust with zero torque.
    HoverThrust,
}

/// Settings of the program. `hover_throttle` is the paper's h.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProgramSettings {
    /// h ∈ (0,1): the torque vertices sit at h·A_T.
    pub hover_throttle: f64,
    /// λ of the ℓ1 deviation term, relative to the normalised authority terms.
    pub deviation_weight: f64,
    pub deviation: Deviation,
    /// The paper's `Throttle` by default; `HoverThrust` is the option docs/allocation.md argues
    /// for, which in closed loop left three double failures unidentified.
    pub anchor: Anchor,
    /// With `Anchor::HoverThrust`: the thrust reach T_max along Ā_T must be at least this times
    /// the hover thrust (every motor keeps room to climb), else the paper's form is used.
    pub min_thrust_margin: f64,
    /// Wall-clock limit per solve (s); past it the solve reports `Timeout`. Infinite by
    /// default: how busy the machine is must never decide whether the pipeline exists or
    /// what a published figure is. Only a flight sets one (`run::pipeline::FLIGHT_SOLVE_BUDGET`),
    /// where a late table is worse than the last good one.
    pub time_limit_s: f64,
    /// The bound every solve has: the interior-point method needs about 9 iterations here, so
    /// reaching 100 means the data is numerically hostile, not that the machine is slow.
    pub max_iterations: u32,
    /// Largest condition number of the row-scaled B·Bᵀ before yaw is given up.
    pub max_condition: f64,
    /// An axis whose authority falls below this fraction of nominal counts as lost.
    pub min_authority_fraction: f64,
}

impl Default for ProgramSettings {
    fn default() -> Self {
        ProgramSettings {
            hover_throttle: 0.5,
            deviation_weight: 1e-3,
            deviation: Deviation::L1,
            anchor: Anchor::Throttle,
            min_thrust_margin: 1.15,
            time_limit_s: f64::INFINITY,
            max_iterations: 100,
            max_condition: 1e4,
            min_authority_fraction: 0.05,
        }
    }
}

/// How a solve of eq. 32 ended when it did not give a solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ProgramError {
    #[error("settings rejected: {0}")]
    Settings(&'static str),
    #[error("solver set-up failed")]
    Setup,
    #[error("problem data update rejected by the solver")]
    DataUpdate,
    #[error("the program is primal infeasible")]
    Infeasible,
    #[error("the program is unbounded (dual infeasible)")]
    Unbounded,
    /// Only with a finite `time_limit_s` (a flight's budget): never a numerical verdict.
    #[error("wall-clock budget of the solve ran out")]
    Timeout,
    #[error("no convergence within the iteration limit")]
    MaxIterations,
    #[error("numerical error")]
    Numerical,
    #[error("insufficient progress")]
    InsufficientProgress,
    #[error("solver ended with status {0}")]
    Other(&'static str),
}

/// Eq. 32 + eq. 33 as an allocation [`Method`].
pub struct MaxAuthority {
    settings: ProgramSettings,
    m: usize,
    scales: [f64; 4],
    full: ColumnProgram,
    no_yaw: ColumnProgram,
    /// The same two set-ups anchored at hover thrust, when `Anchor::HoverThrust` is chosen.
    anchored: Option<(ColumnProgram, ColumnProgram)>,
    last_anchor: Anchor,
    abar: AllocationMatrix,
    nominal_abar: AllocationMatrix,
    nominal: AllocationMatrix,
    /// diag(B0·Ā0): thrust (N) and moments (N·m) of the nominal program solution.
    nominal_authority: [f64; 4],
    last_authority: [f64; 4],
    last_iterations: u32,
}

impl MaxAuthority {
    /// Sets the program up for `b0` (the nominal B) and solves it once for the nominal Ā0,
    /// which becomes the deviation target of every later solve.
    pub fn new(b0: &ActuationMatrix, settings: ProgramSettings) -> Result<Self, Rejection> {
        let m = b0.ncols();
        if m == 0 || m > crate::model::MAX_MOTORS {
            return Err(Rejection::WrongMotorCount {
                expected: crate::model::MAX_MOTORS,
                got: m,
            });
        }
        validate_input(b0, m)?;
        let h = settings.hover_throttle;
        if !(h > 0.0 && h < 1.0) {
            return Err(Rejection::Solver(ProgramError::Settings(
                "hover_throttle must lie strictly between 0 and 1",
            )));
        }
        if !(settings.min_thrust_margin >= 1.0 && settings.min_thrust_margin * h < 1.0) {
            return Err(Rejection::Solver(ProgramError::Settings(
                "min_thrust_margin must be at least 1 and below 1/hover_throttle",
            )));
        }
        if !(settings.deviation_weight > 0.0 && settings.deviation_weight.is_finite()) {
            return Err(Rejection::Solver(ProgramError::Settings(
                "deviation_weight must be positive",
            )));
        }
        check_limits(settings.max_iterations, settings.time_limit_s).map_err(Rejection::Solver)?;
        let scales = row_scales(b0);
        require_nonzero_rows(&scales)?;
        // First target: the paper's nominal answer, thrust 1 and min(h, 1−h)·sign(B0ᵀ).
        let mut guess = AllocationMatrix::zeros(m);
        let half_range = h.min(1.0 - h);
        for i in 0..m {
            guess[(i, 0)] = 1.0;
            for c in 1..4 {
                let v = b0[(c, i)];
                let tiny = 1e-9 * scales[c];
                guess[(i, c)] = if v > tiny {
                    half_range
                } else if v < -tiny {
                    -half_range
                } else {
                    0.0
                };
            }
        }
        // Set-up solves (Ā0 and A0) run without a wall-clock limit whatever `settings` asks
        // for later: a busy machine at boot must not be the reason there is no allocator.
        let unbounded = ProgramSettings {
            time_limit_s: f64::INFINITY,
            ..settings
        };
        let setup = |cols: &[usize], anchor| {
            ColumnProgram::new(b0, cols, &guess, &unbounded, anchor).map_err(Rejection::Solver)
        };
        let full = setup(&[0, 1, 2, 3], Anchor::Throttle)?;
        let no_yaw = setup(&[0, 1, 2], Anchor::Throttle)?;
        let anchored = match settings.anchor {
            Anchor::Throttle => None,
            Anchor::HoverThrust => Some((
                setup(&[0, 1, 2, 3], Anchor::HoverThrust)?,
                setup(&[0, 1, 2], Anchor::HoverThrust)?,
            )),
        };
        let mut me = MaxAuthority {
            settings: unbounded,
            m,
            scales,
            full,
            no_yaw,
            anchored,
            last_anchor: Anchor::Throttle,
            abar: AllocationMatrix::zeros(m),
            nominal_abar: AllocationMatrix::zeros(m),
            nominal: AllocationMatrix::zeros(m),
            nominal_authority: [1.0; 4],
            last_authority: [0.0; 4],
            last_iterations: 0,
        };
        me.full
            .solve(b0, &me.scales, &mut me.abar)
            .map_err(Rejection::Solver)?;
        let target = me.abar.clone();
        me.full.set_target(&target).map_err(Rejection::Solver)?;
        me.no_yaw.set_target(&target).map_err(Rejection::Solver)?;
        if let Some((full, no_yaw)) = me.anchored.as_mut() {
            full.set_target(&target).map_err(Rejection::Solver)?;
            no_yaw.set_target(&target).map_err(Rejection::Solver)?;
        }
        me.nominal_abar.copy_from(&target);
        let g0 = me.gram(b0, None);
        for c in 0..4 {
            if !(g0[(c, c)] > 0.0) {
                return Err(Rejection::Uncontrollable {
                    axis: Axis::ALL[c],
                    detail: "the nominal vehicle has no authority on this axis",
                    yaw_given_up: false,
                });
            }
            me.nominal_authority[c] = g0[(c, c)];
        }
        let mut nominal = AllocationMatrix::zeros(m);
        let solved = me.solve(b0, &mut nominal)?;
        if solved.dropped.is_some() {
            return Err(Rejection::Uncontrollable {
                axis: Axis::Yaw,
                detail: "the nominal vehicle cannot control yaw",
                yaw_given_up: false,
            });
        }
        me.nominal = nominal;
        if settings.time_limit_s.is_finite() {
            me.set_limits(settings.max_iterations, settings.time_limit_s)
                .map_err(Rejection::Solver)?;
        }
        Ok(me)
    }

    /// The nominal allocation A0 (eq. 33 applied to the nominal Ā0).
    pub fn nominal(&self) -> &AllocationMatrix {
        &self.nominal
    }

    /// The nominal program solution Ā0 (before eq. 33): the deviation target.
    pub fn nominal_program_solution(&self) -> &AllocationMatrix {
        &self.nominal_abar
    }

    /// Ā of the last solve (before eq. 33).
    pub fn program_solution(&self) -> &AllocationMatrix {
        &self.abar
    }

    /// diag(B·Ā) of the last solve over diag(B0·Ā0): each axis' authority as a fraction of nominal.
    pub fn authority_fractions(&self) -> [f64; 4] {
        let mut f = [0.0; 4];
        for (c, f) in f.iter_mut().enumerate() {
            *f = self.last_authority[c] / self.nominal_authority[c];
        }
        f
    }

    /// Which form the last solve used (a hover-thrust anchor falls back to `Throttle`).
    pub fn last_anchor(&self) -> Anchor {
        self.last_anchor
    }

    /// Interior-point iterations of the last solve.
    pub fn iterations(&self) -> u32 {
        self.last_iterations
    }

    /// Changes the solver's iteration and time limits (a flight's budget: the control period).
    /// `time_limit_s` must be positive; `f64::INFINITY` removes the wall-clock limit.
    pub fn set_limits(
        &mut self,
        max_iterations: u32,
        time_limit_s: f64,
    ) -> Result<(), ProgramError> {
        check_limits(max_iterations, time_limit_s)?;
        self.full.set_limits(max_iterations, time_limit_s)?;
        self.no_yaw.set_limits(max_iterations, time_limit_s)?;
        if let Some((full, no_yaw)) = self.anchored.as_mut() {
            full.set_limits(max_iterations, time_limit_s)?;
            no_yaw.set_limits(max_iterations, time_limit_s)?;
        }
        self.settings.max_iterations = max_iterations;
        self.settings.time_limit_s = time_limit_s;
        Ok(())
    }

    pub fn settings(&self) -> &ProgramSettings {
        &self.settings
    }

    fn gram(&self, b: &ActuationMatrix, dropped: Option<Axis>) -> Matrix4<f64> {
        let mut g = Matrix4::zeros();
        for r in 0..4 {
            for c in 0..4 {
                let mut acc = 0.0;
                for i in 0..self.m {
                    acc += b[(r, i)] * self.abar[(i, c)];
                }
                g[(r, c)] = acc;
            }
        }
        if let Some(axis) = dropped {
            let d = axis.index();
            for j in 0..4 {
                g[(d, j)] = 0.0;
                g[(j, d)] = 0.0;
            }
            g[(d, d)] = 1.0;
        }
        g
    }
}

fn check_limits(max_iterations: u32, time_limit_s: f64) -> Result<(), ProgramError> {
    if max_iterations == 0 {
        return Err(ProgramError::Settings("max_iterations must be at least 1"));
    }
    // NaN fails this too; +∞ is the unbounded default.
    if !(time_limit_s > 0.0) {
        return Err(ProgramError::Settings(
            "time_limit_s must be positive (f64::INFINITY for no limit)",
        ));
    }
    Ok(())
}

impl Method for MaxAuthority {
    fn name(&self) -> &'static str {
        "max-authority LP"
    }

    fn set_time_limit(&mut self, seconds: f64) -> Result<(), ProgramError> {
        self.set_limits(self.settings.max_iterations, seconds)
    }

    fn motors(&self) -> usize {
        self.m
    }

    fn solve(
        &mut self,
        b: &ActuationMatrix,
        out: &mut AllocationMatrix,
    ) -> Result<Solved, Rejection> {
        validate_input(b, self.m)?;
        if out.nrows() != self.m {
            return Err(Rejection::WrongMotorCount {
                expected: self.m,
                got: out.nrows(),
            });
        }
        let mut dropped = axis_to_drop(b, &self.scales, self.settings.max_condition)?;
        let mut g;
        loop {
            self.abar.fill(0.0);
            let no_yaw = dropped == Some(Axis::Yaw);
            let mut anchored_result = None;
            if let Some((full, reduced)) = self.anchored.as_mut() {
                let program = if no_yaw { reduced } else { full };
                anchored_result = Some(program.solve(b, &self.scales, &mut self.abar));
            }
            self.last_iterations = match anchored_result {
                Some(Ok(iterations)) => {
                    self.last_anchor = Anchor::HoverThrust;
                    iterations
                }
                // Out of time or iterations: the paper's form would not fit either.
                Some(Err(e @ (ProgramError::Timeout | ProgramError::MaxIterations))) => {
                    return Err(Rejection::Solver(e));
                }
                // Hover thrust out of reach with zero torque and the margin (or no anchored
                // set-up): the paper's form still gives the best the motors can do.
                _ => {
                    self.abar.fill(0.0);
                    self.last_anchor = Anchor::Throttle;
                    let program = if no_yaw {
                        &mut self.no_yaw
                    } else {
                        &mut self.full
                    };
                    program
                        .solve(b, &self.scales, &mut self.abar)
                        .map_err(Rejection::Solver)?
                }
            };
            g = self.gram(b, dropped);
            for c in 0..4 {
                self.last_authority[c] = if dropped.map(Axis::index) == Some(c) {
                    0.0
                } else {
                    g[(c, c)]
                };
            }
            let fractions = self.authority_fractions();
            if dropped.is_none() && fractions[3] < self.settings.min_authority_fraction {
                dropped = Some(Axis::Yaw);
                continue;
            }
            for axis in [Axis::Thrust, Axis::Roll, Axis::Pitch] {
                if !(fractions[axis.index()] >= self.settings.min_authority_fraction) {
                    return Err(Rejection::Uncontrollable {
                        axis,
                        detail: "authority below the minimum fraction of nominal",
                        yaw_given_up: dropped.is_some(),
                    });
                }
            }
            break;
        }
        // Eq. 33: A = Ā·(B·Ā)⁻¹. The full inverse, not only the diagonal, so that the solver's
        // equality round-off does not survive as cross-coupling.
        let inv = g.try_inverse().ok_or(Rejection::Uncontrollable {
            axis: Axis::Roll,
            detail: "B·Ā is singular",
            yaw_given_up: dropped.is_some(),
        })?;
        for i in 0..self.m {
            for c in 0..4 {
                let mut acc = 0.0;
                for k in 0..4 {
                    acc += self.abar[(i, k)] * inv[(k, c)];
                }
                out[(i, c)] = acc;
            }
        }
        if let Some(axis) = dropped {
            out.column_mut(axis.index()).fill(0.0);
        }
        // The thrust vertex: Ā_T itself in the paper's form (Ā_T ≤ 1); when anchored, Ā_T
        // scaled until its largest entry reaches 1.
        let thrust_max_n = match self.last_anchor {
            Anchor::Throttle => g[(0, 0)],
            Anchor::HoverThrust => {
                let peak = (0..self.m).fold(0.0f64, |p, i| p.max(self.abar[(i, 0)]));
                g[(0, 0)] / peak.max(1.0)
            }
        };
        let envelope = Envelope {
            thrust_max_n,
            hover_thrust_n: self.settings.hover_throttle * g[(0, 0)],
            torque_nm: [
                self.last_authority[1],
                self.last_authority[2],
                self.last_authority[3],
            ],
            yaw_one_sided_nm: None,
        };
        Ok(Solved { dropped, envelope })
    }
}
