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
//! The solver is set up once per motor count (one program with all axes, one with yaw given
//! up); a solve writes B into the constraint values and the objective, and re-solves.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::Matrix4;

use super::controllability::{axis_to_drop, row_scales};
use super::envelope::Envelope;
use super::{validate_input, ActuationMatrix, AllocationMatrix, Axis, Method, Rejection, Solved};

/// Settings of the program. `hover_throttle` is the paper's h.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProgramSettings {
    /// h ∈ (0,1): the torque vertices sit at h·A_T.
    pub hover_throttle: f64,
    /// λ of the ℓ1 deviation term, relative to the normalised authority terms.
    pub deviation_weight: f64,
    /// Solver wall-clock limit per solve (s); past it the solve reports `Timeout`.
    pub time_limit_s: f64,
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
            time_limit_s: 0.05,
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
    #[error("time limit reached")]
    Timeout,
    #[error("iteration limit reached")]
    MaxIterations,
    #[error("numerical error")]
    Numerical,
    #[error("insufficient progress")]
    InsufficientProgress,
    #[error("solver ended with status {0}")]
    Other(&'static str),
}

fn status_error(status: SolverStatus) -> Option<ProgramError> {
    Some(match status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => return None,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            ProgramError::Infeasible
        }
        SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
            ProgramError::Unbounded
        }
        SolverStatus::MaxTime => ProgramError::Timeout,
        SolverStatus::MaxIterations => ProgramError::MaxIterations,
        SolverStatus::NumericalError => ProgramError::Numerical,
        SolverStatus::InsufficientProgress => ProgramError::InsufficientProgress,
        SolverStatus::Unsolved => ProgramError::Other("unsolved"),
        SolverStatus::CallbackTerminated => ProgramError::Other("callback terminated"),
    })
}

/// Triplets of the constraint matrix, with the B entries tagged so they can be updated.
struct Triplets {
    rows: usize,
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b_tag: Vec<Option<(usize, usize)>>,
    rhs: Vec<f64>,
}

impl Triplets {
    fn push(&mut self, var: usize, value: f64, b_tag: Option<(usize, usize)>) {
        self.i.push(self.rows);
        self.j.push(var);
        self.v.push(value);
        self.b_tag.push(b_tag);
    }
    fn end_row(&mut self, rhs: f64) {
        self.rhs.push(rhs);
        self.rows += 1;
    }
}

/// One clarabel set-up of eq. 32 for a fixed set of columns (all four, or yaw given up).
struct ColumnProgram {
    /// Axis index of each kept column, thrust first.
    cols: [usize; 4],
    k: usize,
    m: usize,
    h: f64,
    lambda: f64,
    solver: DefaultSolver<f64>,
    a_values: Vec<f64>,
    /// (index into `a_values`, row of B, motor) for each constraint entry that is a B entry.
    b_slots: Vec<(usize, usize, usize)>,
    q: Vec<f64>,
    rhs: Vec<f64>,
    /// (index into `rhs`, kept column, motor, sign) of the rows that hold Ā0.
    target_slots: Vec<(usize, usize, usize, f64)>,
}

impl ColumnProgram {
    fn a_var(&self, ci: usize, motor: usize) -> usize {
        ci * self.m + motor
    }

    fn new(
        b0: &ActuationMatrix,
        cols: &[usize],
        target: &AllocationMatrix,
        s: &ProgramSettings,
    ) -> Result<Self, ProgramError> {
        let m = b0.ncols();
        let k = cols.len();
        let h = s.hover_throttle;
        let n = 2 * k * m;
        let a_var = |ci: usize, i: usize| ci * m + i;
        let t_var = |ci: usize, i: usize| k * m + ci * m + i;
        let mut t = Triplets {
            rows: 0,
            i: vec![],
            j: vec![],
            v: vec![],
            b_tag: vec![],
            rhs: vec![],
        };

        // Equalities: each column acts on its own axis only (B_{others}·Ā_c = 0).
        for (ci, &c) in cols.iter().enumerate() {
            for &r in cols.iter() {
                if r == c {
                    continue;
                }
                for i in 0..m {
                    t.push(a_var(ci, i), b0[(r, i)], Some((r, i)));
                }
                t.end_row(0.0);
            }
        }
        let zero_rows = t.rows;
        // 0 ≤ Ā_T ≤ 1.
        for i in 0..m {
            t.push(a_var(0, i), 1.0, None);
            t.end_row(1.0);
            t.push(a_var(0, i), -1.0, None);
            t.end_row(0.0);
        }
        // 0 ≤ h·Ā_T ± Ā_c ≤ 1 for each torque column.
        for ci in 1..k {
            for i in 0..m {
                for sign in [1.0, -1.0] {
                    t.push(a_var(0, i), h, None);
                    t.push(a_var(ci, i), sign, None);
                    t.end_row(1.0);
                    t.push(a_var(0, i), -h, None);
                    t.push(a_var(ci, i), -sign, None);
                    t.end_row(0.0);
                }
            }
        }
        // t ≥ Ā − Ā0 and t ≥ Ā0 − Ā.
        let mut target_slots = Vec::with_capacity(2 * k * m);
        for (ci, &c) in cols.iter().enumerate() {
            for i in 0..m {
                t.push(a_var(ci, i), 1.0, None);
                t.push(t_var(ci, i), -1.0, None);
                target_slots.push((t.rows, ci, i, 1.0));
                t.end_row(target[(i, c)]);
                t.push(a_var(ci, i), -1.0, None);
                t.push(t_var(ci, i), -1.0, None);
                target_slots.push((t.rows, ci, i, -1.0));
                t.end_row(-target[(i, c)]);
            }
        }
        let rows = t.rows;
        let b_tag = std::mem::take(&mut t.b_tag);
        let (ti, tj) = (t.i.clone(), t.j.clone());
        let a = CscMatrix::new_from_triplets(rows, n, t.i, t.j, t.v);
        // Locate each B entry in the compressed columns, so a solve can overwrite it in place.
        let mut b_slots = Vec::new();
        for (idx, tag) in b_tag.iter().enumerate() {
            if let Some((r, i)) = *tag {
                let (row, col) = (ti[idx], tj[idx]);
                let range = a.colptr[col]..a.colptr[col + 1];
                let pos = range
                    .clone()
                    .find(|&p| a.rowval[p] == row)
                    .ok_or(ProgramError::Setup)?;
                b_slots.push((pos, r, i));
            }
        }
        let a_values = a.nzval.clone();
        let p = CscMatrix::<f64>::zeros((n, n));
        let q = vec![0.0; n];
        let cones = [
            SupportedConeT::ZeroConeT(zero_rows),
            SupportedConeT::NonnegativeConeT(rows - zero_rows),
        ];
        let settings = DefaultSettings::<f64> {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            time_limit: s.time_limit_s,
            max_iter: s.max_iterations,
            ..DefaultSettings::default()
        };
        let solver = DefaultSolver::new(&p, &q, &a, &t.rhs, &cones, settings)
            .map_err(|_| ProgramError::Setup)?;
        let mut cols_arr = [0usize; 4];
        cols_arr[..k].copy_from_slice(cols);
        Ok(ColumnProgram {
            cols: cols_arr,
            k,
            m,
            h,
            lambda: s.deviation_weight,
            solver,
            a_values,
            b_slots,
            q,
            rhs: t.rhs,
            target_slots,
        })
    }

    fn set_limits(&mut self, max_iterations: u32, time_limit_s: f64) -> Result<(), ProgramError> {
        let mut settings = self.solver.settings().clone();
        settings.max_iter = max_iterations;
        settings.time_limit = time_limit_s;
        self.solver
            .update_settings(settings)
            .map_err(|_| ProgramError::Settings("iteration or time limit rejected by the solver"))
    }

    fn set_target(&mut self, target: &AllocationMatrix) -> Result<(), ProgramError> {
        for &(row, ci, i, sign) in &self.target_slots {
            self.rhs[row] = sign * target[(i, self.cols[ci])];
        }
        self.solver
            .update_b(&self.rhs)
            .map_err(|_| ProgramError::DataUpdate)
    }

    /// Solves for `b`; on success Ā's kept columns are in `abar` (other columns untouched).
    fn solve(
        &mut self,
        b: &ActuationMatrix,
        scales: &[f64; 4],
        abar: &mut AllocationMatrix,
    ) -> Result<u32, ProgramError> {
        for &(pos, r, i) in &self.b_slots {
            self.a_values[pos] = b[(r, i)];
        }
        let m = self.m;
        for ci in 0..self.k {
            let c = self.cols[ci];
            let weight = if ci == 0 { self.h } else { 2.0 };
            for i in 0..m {
                let var = self.a_var(ci, i);
                self.q[var] = -weight * b[(c, i)] / scales[c];
                self.q[self.k * m + var] = self.lambda;
            }
        }
        self.solver
            .update_A(&self.a_values)
            .map_err(|_| ProgramError::DataUpdate)?;
        self.solver
            .update_q(&self.q)
            .map_err(|_| ProgramError::DataUpdate)?;
        self.solver.solve();
        let sol = &self.solver.solution;
        if let Some(e) = status_error(sol.status) {
            return Err(e);
        }
        for ci in 0..self.k {
            for i in 0..m {
                abar[(i, self.cols[ci])] = sol.x[ci * m + i];
            }
        }
        Ok(sol.iterations)
    }
}

/// Eq. 32 + eq. 33 as an allocation [`Method`].
pub struct MaxAuthority {
    settings: ProgramSettings,
    m: usize,
    scales: [f64; 4],
    full: ColumnProgram,
    no_yaw: ColumnProgram,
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
        if !(settings.deviation_weight > 0.0 && settings.deviation_weight.is_finite()) {
            return Err(Rejection::Solver(ProgramError::Settings(
                "deviation_weight must be positive",
            )));
        }
        let scales = row_scales(b0);
        if scales.iter().any(|s| !(*s > 0.0)) {
            return Err(Rejection::Uncontrollable {
                axis: Axis::Thrust,
                detail: "the nominal actuation matrix has an all-zero row",
            });
        }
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
        let full =
            ColumnProgram::new(b0, &[0, 1, 2, 3], &guess, &settings).map_err(Rejection::Solver)?;
        let no_yaw =
            ColumnProgram::new(b0, &[0, 1, 2], &guess, &settings).map_err(Rejection::Solver)?;
        let mut me = MaxAuthority {
            settings,
            m,
            scales,
            full,
            no_yaw,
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
        me.nominal_abar.copy_from(&target);
        let g0 = me.gram(b0, None);
        for c in 0..4 {
            if !(g0[(c, c)] > 0.0) {
                return Err(Rejection::Uncontrollable {
                    axis: Axis::ALL[c],
                    detail: "the nominal vehicle has no authority on this axis",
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
            });
        }
        me.nominal = nominal;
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
        for c in 0..4 {
            f[c] = self.last_authority[c] / self.nominal_authority[c];
        }
        f
    }

    /// Interior-point iterations of the last solve.
    pub fn iterations(&self) -> u32 {
        self.last_iterations
    }

    /// Changes the solver's iteration and time limits (e.g. to fit a control period).
    pub fn set_limits(
        &mut self,
        max_iterations: u32,
        time_limit_s: f64,
    ) -> Result<(), ProgramError> {
        self.full.set_limits(max_iterations, time_limit_s)?;
        self.no_yaw.set_limits(max_iterations, time_limit_s)?;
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

impl Method for MaxAuthority {
    fn name(&self) -> &'static str {
        "max-authority LP"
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
            let program = if dropped == Some(Axis::Yaw) {
                &mut self.no_yaw
            } else {
                &mut self.full
            };
            self.last_iterations = program
                .solve(b, &self.scales, &mut self.abar)
                .map_err(Rejection::Solver)?;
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
        let thrust_max_n = g[(0, 0)];
        let envelope = Envelope {
            thrust_max_n,
            hover_thrust_n: self.settings.hover_throttle * thrust_max_n,
            torque_nm: [
                self.last_authority[1],
                self.last_authority[2],
                self.last_authority[3],
            ],
        };
        Ok(Solved { dropped, envelope })
    }
}
