//! The clarabel set-up of the program of eq. 32 for one set of columns (see `program` for the
//! formulation): constraint triplets with the B entries tagged, so a solve overwrites only the
//! data (`update_A`, `update_q`, `update_b`) and re-solves with the symbolic factorisation kept.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use super::program::{Anchor, Deviation, ProgramError, ProgramSettings};
use super::{ActuationMatrix, AllocationMatrix};

pub(super) fn status_error(status: SolverStatus) -> Option<ProgramError> {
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
pub(super) struct ColumnProgram {
    /// Axis index of each kept column, thrust first.
    cols: [usize; 4],
    k: usize,
    m: usize,
    lambda: f64,
    /// Weight of B_T·Ā_T in the objective: h, or 0 when it is pinned by the hover anchor.
    thrust_weight: f64,
    deviation: Deviation,
    /// Ā0 column-stacked over the kept columns (enters q for the squared penalty).
    target: Vec<f64>,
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

    pub(super) fn new(
        b0: &ActuationMatrix,
        cols: &[usize],
        target: &AllocationMatrix,
        s: &ProgramSettings,
        anchor: Anchor,
    ) -> Result<Self, ProgramError> {
        let m = b0.ncols();
        let anchored = anchor == Anchor::HoverThrust;
        let k = cols.len();
        let h = s.hover_throttle;
        let slacks = s.deviation == Deviation::L1;
        let n = if slacks { 2 * k * m } else { k * m };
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

        // Anchored at hover thrust: B_T·Ā_T = Σ B0_T, so that h·Ā_T gives h·Σ B0_T newtons.
        if anchored {
            for i in 0..m {
                t.push(a_var(0, i), b0[(0, i)], Some((0, i)));
            }
            t.end_row(b0.row(0).iter().sum());
        }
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
        // Ā_T ≤ 1 (the thrust vertex), or h·margin·Ā_T ≤ 1 when anchored at hover thrust, so
        // that collective thrust along Ā_T reaches margin × hover.
        // Ā_T ≥ 0 needs no row of its own: 0 ≤ h·Ā_T ± Ā_c below implies it (k ≥ 3 always).
        for i in 0..m {
            let coefficient = if anchored {
                h * s.min_thrust_margin
            } else {
                1.0
            };
            t.push(a_var(0, i), coefficient, None);
            t.end_row(1.0);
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
        for (ci, &c) in cols.iter().enumerate().filter(|_| slacks) {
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
        let p = if slacks {
            CscMatrix::<f64>::zeros((n, n))
        } else {
            CscMatrix::new_from_triplets(
                n,
                n,
                (0..n).collect(),
                (0..n).collect(),
                vec![s.deviation_weight; n],
            )
        };
        let mut target_vec = vec![0.0; k * m];
        for (ci, &c) in cols.iter().enumerate() {
            for i in 0..m {
                target_vec[ci * m + i] = target[(i, c)];
            }
        }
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
            // One thread and qdldl: the KKT system has a few hundred rows, far below where
            // threads or a supernodal factorisation pay. Iterative refinement off: it was half
            // of the solve time, and eq. 33's full inverse restores B·A = I to round-off anyway.
            max_threads: 1,
            direct_solve_method: "qdldl".to_string(),
            iterative_refinement_enable: false,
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
            lambda: s.deviation_weight,
            thrust_weight: if anchored { 0.0 } else { h },
            deviation: s.deviation,
            target: target_vec,
            solver,
            a_values,
            b_slots,
            q,
            rhs: t.rhs,
            target_slots,
        })
    }

    pub(super) fn set_limits(
        &mut self,
        max_iterations: u32,
        time_limit_s: f64,
    ) -> Result<(), ProgramError> {
        let mut settings = self.solver.settings().clone();
        settings.max_iter = max_iterations;
        settings.time_limit = time_limit_s;
        self.solver
            .update_settings(settings)
            .map_err(|_| ProgramError::Settings("iteration or time limit rejected by the solver"))
    }

    pub(super) fn set_target(&mut self, target: &AllocationMatrix) -> Result<(), ProgramError> {
        for &(row, ci, i, sign) in &self.target_slots {
            self.rhs[row] = sign * target[(i, self.cols[ci])];
        }
        for ci in 0..self.k {
            for i in 0..self.m {
                self.target[ci * self.m + i] = target[(i, self.cols[ci])];
            }
        }
        if self.deviation == Deviation::SquaredFrobenius {
            return Ok(());
        }
        self.solver
            .update_b(&self.rhs)
            .map_err(|_| ProgramError::DataUpdate)
    }

    /// Solves for `b`; on success Ā's kept columns are in `abar` (other columns untouched).
    pub(super) fn solve(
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
            let weight = if ci == 0 { self.thrust_weight } else { 2.0 };
            for i in 0..m {
                let var = self.a_var(ci, i);
                self.q[var] = -weight * b[(c, i)] / scales[c];
                match self.deviation {
                    Deviation::L1 => self.q[self.k * m + var] = self.lambda,
                    Deviation::SquaredFrobenius => self.q[var] -= self.lambda * self.target[var],
                }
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
