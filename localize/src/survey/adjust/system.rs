//! The adjustment's linear system laid open, to compare the arrow solve with general solvers
//! (`asterism bench survey-solver`).

use nalgebra::{DMatrix, DVector};

use super::{AdjustError, AdjustParams, Normal, Problem, check, damped, linearize, solve};

/// One Levenberg–Marquardt step's damped normal equations at `problem`'s current estimate, to
/// compare linear solvers on: [`LinearSystem::arrow`] solves them as [`adjust`] does,
/// [`LinearSystem::dense`] writes them out whole for any other solver.
pub struct LinearSystem {
    normal: Normal,
    lambda: f64,
}

impl LinearSystem {
    /// The system of `problem` with damping `lambda`.
    pub fn new(problem: &Problem, params: &AdjustParams, lambda: f64) -> Result<Self, AdjustError> {
        check(problem)?;
        Ok(Self {
            normal: linearize(problem, params),
            lambda,
        })
    }

    /// Unknowns: 3 per pose, 3 per LED, 2 per robot tilt.
    pub fn unknowns(&self) -> usize {
        self.normal.grad.len()
    }

    /// The step, through the arrow structure; `None` when a factor is not positive definite.
    pub fn arrow(&self) -> Option<DVector<f64>> {
        solve(&self.normal, self.lambda)
    }

    /// The damped matrix `H` and the right-hand side `−g`, whole (`H x = −g` is the step).
    pub fn dense(&self) -> (DMatrix<f64>, DVector<f64>) {
        let n = &self.normal;
        let k = n.pose_diag.len();
        let size = n.grad.len();
        let mut h = DMatrix::zeros(size, size);
        for (i, d) in n.pose_diag.iter().enumerate() {
            h.fixed_view_mut::<3, 3>(3 * i, 3 * i)
                .copy_from(&damped(d, self.lambda));
        }
        for (i, off) in n.pose_off.iter().enumerate() {
            h.fixed_view_mut::<3, 3>(3 * (i + 1), 3 * i).copy_from(off);
            h.fixed_view_mut::<3, 3>(3 * i, 3 * (i + 1))
                .copy_from(&off.transpose());
        }
        let far = n.far.nrows();
        h.view_mut((0, 3 * k), (3 * k, far)).copy_from(&n.cross);
        h.view_mut((3 * k, 0), (far, 3 * k))
            .copy_from(&n.cross.transpose());
        let mut c = n.far.clone();
        for i in 0..far {
            c[(i, i)] += self.lambda * n.far[(i, i)] + 1e-12;
        }
        h.view_mut((3 * k, 3 * k), (far, far)).copy_from(&c);
        (h, -&n.grad)
    }
}
