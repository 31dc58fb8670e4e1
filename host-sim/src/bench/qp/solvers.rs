//! The QP side of the comparison: the CBF-QP the filter solves in closed form,
//!
//!   min ½‖u − u*‖²  s.t.  c(u) = c_drift + μ_r eᵀu ≥ 0  (the nearest obstacle's constraint),
//!
//! as a controller would hand it to a solver every tick: P = I and q = −u* (½uᵀPu + qᵀu is
//! ½‖u − u*‖² up to a constant), one constraint row μ_r eᵀ.
//!
//! - [`ClarabelOnce`]: clarabel (interior point) set up once, then per scene its data updated
//!   in place (`update_q`, `update_A`, `update_b`; presolve off, which updating requires) and
//!   solved. An interior-point method has no warm start; clarabel 0.11 has none.
//! - [`clarabel_setup_solve`]: clarabel set up and solved from scratch for the scene, as a
//!   controller that builds its QP every tick does.
//! - `OsqpOnce` (feature `osqp`): OSQP (ADMM) set up once, then per scene `update_lin_cost`,
//!   `update_A` (same sparsity) and `update_bounds`, solved warm-started from the previous
//!   solution, at [`OSQP_EPS`], without polishing (see `osqp_once::settings`).

use std::iter::zip;

use cbfly_core::barrier::BarrierTerms;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus,
};
use nalgebra::Vector3;

/// OSQP's absolute and relative tolerances (`eps_abs`, `eps_rel`), as CBF-QP controllers set
/// them (cvxpy's defaults for OSQP); OSQP's own defaults are 1e-3.
pub const OSQP_EPS: f64 = 1e-5;

/// Indices 0, 1, 2: the three entries of q and of the constraint row.
const ALL3: [usize; 3] = [0, 1, 2];

/// clarabel's defaults (tolerances ~1e-8), silenced, with presolve off so that the data can
/// be updated: what a controller would use.
pub fn clarabel_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .build()
        .expect("valid clarabel settings")
}

/// Tight tolerances, only to show where default-tolerance differences come from.
pub fn clarabel_tight_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .tol_gap_abs(1e-13)
        .tol_gap_rel(1e-13)
        .tol_feas(1e-13)
        .build()
        .expect("valid clarabel settings")
}

/// The constraint row in clarabel's form Ax + s = b, s ≥ 0: A = −μ_r eᵀ, b = c_drift.
fn clarabel_row(terms: &BarrierTerms<f64>) -> [f64; 3] {
    let row = terms.offset_m * (-terms.input_gain);
    [row.x, row.y, row.z]
}

fn clarabel_solution(solver: &DefaultSolver<f64>) -> Option<Vector3<f64>> {
    matches!(solver.solution.status, SolverStatus::Solved).then(|| {
        let x = &solver.solution.x;
        Vector3::new(x[0], x[1], x[2])
    })
}

/// clarabel set up and solved for one scene; the solution (`None` unless solved) and the
/// iterations.
pub fn clarabel_setup_solve(
    settings: &DefaultSettings<f64>,
    u_star: &Vector3<f64>,
    terms: &BarrierTerms<f64>,
) -> (Option<Vector3<f64>>, u32) {
    let mut solver = clarabel_new(settings, u_star, terms);
    solver.solve();
    (clarabel_solution(&solver), solver.solution.iterations)
}

fn clarabel_new(
    settings: &DefaultSettings<f64>,
    u_star: &Vector3<f64>,
    terms: &BarrierTerms<f64>,
) -> DefaultSolver<f64> {
    let p = CscMatrix::identity(3);
    let a = CscMatrix::new(
        1,
        3,
        vec![0, 1, 2, 3],
        vec![0, 0, 0],
        clarabel_row(terms).into(),
    );
    let q = [-u_star.x, -u_star.y, -u_star.z];
    let b = [terms.c_drift];
    let cones = [NonnegativeConeT(1)];
    DefaultSolver::new(&p, &q, &a, &b, &cones, settings.clone()).expect("a valid QP")
}

/// clarabel set up once and updated per scene (module header).
pub struct ClarabelOnce {
    solver: DefaultSolver<f64>,
}

impl ClarabelOnce {
    /// Set up on a first scene (its data also fixes clarabel's equilibration).
    pub fn new(
        settings: &DefaultSettings<f64>,
        u_star: &Vector3<f64>,
        terms: &BarrierTerms<f64>,
    ) -> Self {
        Self {
            solver: clarabel_new(settings, u_star, terms),
        }
    }

    /// Updates q, A and b in place and solves; the solution (`None` unless solved) and the
    /// iterations.
    pub fn solve(
        &mut self,
        u_star: &Vector3<f64>,
        terms: &BarrierTerms<f64>,
    ) -> (Option<Vector3<f64>>, u32) {
        let q = [-u_star.x, -u_star.y, -u_star.z];
        let row = clarabel_row(terms);
        let b = [terms.c_drift];
        let s = &mut self.solver;
        s.update_q(&zip(&ALL3, &q)).expect("presolve is off");
        s.update_A(&zip(&ALL3, &row)).expect("presolve is off");
        s.update_b(&zip(&ALL3[..1], &b)).expect("presolve is off");
        s.solve();
        (clarabel_solution(s), s.solution.iterations)
    }
}

#[cfg(feature = "osqp")]
pub use self::osqp_once::{OsqpOnce, OsqpResult};

#[cfg(feature = "osqp")]
mod osqp_once {
    use std::borrow::Cow;

    use cbfly_core::barrier::BarrierTerms;
    use nalgebra::Vector3;
    use osqp::{CscMatrix, Problem, Settings, Status};

    use super::OSQP_EPS;

    /// OSQP's infinity (OSQP_INFTY): a bound at or beyond it is no bound.
    const OSQP_INFINITY: f64 = 1e30;
    /// The row's sparsity: 1 × 3, every entry present.
    const ROW_INDPTR: [usize; 4] = [0, 1, 2, 3];
    const ROW_INDICES: [usize; 3] = [0, 0, 0];

    /// What one OSQP solve gave.
    #[derive(Debug, Clone, Copy)]
    pub struct OsqpResult {
        /// The solution, when solved (also when only "solved inaccurate").
        pub u: Option<Vector3<f64>>,
        /// ADMM iterations.
        pub iterations: u32,
    }

    /// OSQP set up once and updated per scene (module header of `solvers`).
    pub struct OsqpOnce {
        problem: Problem,
    }

    /// The settings: silent, [`OSQP_EPS`], warm start on and polishing off (OSQP's
    /// defaults). Polishing stays off: besides its cost, OSQP 1.0 prints a line on stdout
    /// whenever it finds no active constraint to polish on, whatever `verbose` says, so a
    /// polished run would time a `printf` in every scene where the constraint is inactive.
    pub fn settings() -> Settings {
        Settings::default()
            .verbose(false)
            .eps_abs(OSQP_EPS)
            .eps_rel(OSQP_EPS)
            .polishing(false)
            .warm_starting(true)
    }

    /// The row in OSQP's form l ≤ Ax ≤ u: A = μ_r eᵀ, l = −c_drift, u = ∞.
    fn row(terms: &BarrierTerms<f64>) -> [f64; 3] {
        let r = terms.offset_m * terms.input_gain;
        [r.x, r.y, r.z]
    }

    fn matrix(values: &[f64; 3]) -> CscMatrix<'_> {
        CscMatrix {
            nrows: 1,
            ncols: 3,
            indptr: Cow::Borrowed(&ROW_INDPTR),
            indices: Cow::Borrowed(&ROW_INDICES),
            data: Cow::Borrowed(values),
        }
    }

    impl OsqpOnce {
        /// Set up on a first scene.
        pub fn new(u_star: &Vector3<f64>, terms: &BarrierTerms<f64>) -> Result<Self, String> {
            let p = CscMatrix::from(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
                .into_upper_tri();
            let q = [-u_star.x, -u_star.y, -u_star.z];
            let a = row(terms);
            let problem = Problem::new(
                p,
                &q,
                matrix(&a),
                &[-terms.c_drift],
                &[OSQP_INFINITY],
                &settings(),
            )
            .map_err(|e| format!("OSQP setup: {e}"))?;
            Ok(Self { problem })
        }

        /// Updates q, A and the bounds and solves, warm-started from the last solution.
        pub fn solve(&mut self, u_star: &Vector3<f64>, terms: &BarrierTerms<f64>) -> OsqpResult {
            let q = [-u_star.x, -u_star.y, -u_star.z];
            let a = row(terms);
            let p = &mut self.problem;
            p.update_lin_cost(&q);
            p.update_A(matrix(&a));
            p.update_bounds(&[-terms.c_drift], &[OSQP_INFINITY]);
            let status = p.solve();
            let iterations = status.iter();
            let u = match &status {
                Status::Solved(s) | Status::SolvedInaccurate(s) => {
                    let x = s.x();
                    Some(Vector3::new(x[0], x[1], x[2]))
                }
                _ => None,
            };
            OsqpResult { u, iterations }
        }
    }
}
