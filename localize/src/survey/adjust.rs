//! Joint least squares over robot poses and LED positions (bundle adjustment on the ceiling),
//! solved by Levenberg–Marquardt with Huber-weighted bearings.
//!
//! The normal equations have an arrow structure: poses couple only with their neighbours in time
//! (odometry), so the pose block `A` is block-tridiagonal; LEDs couple only through poses, so the
//! LED block `C` is block-diagonal. With `A = L Lᵀ` (block-bidiagonal `L`, no fill),
//! `W = L⁻¹ B` and the LED Schur complement `S = C − Wᵀ W`,
//!
//! ```text
//! H = [L 0; Wᵀ I] · [I 0; 0 S] · [Lᵀ W; 0 I]
//! ```
//!
//! which is solved exactly in O(K·J²) for K poses and J LEDs, loop closures included (they only
//! show up in `B`). `S⁻¹` is the LEDs' marginal covariance. Each robot's camera tilt (two angles,
//! when asked for) joins the LEDs on the far side of the arrow: it couples with every pose and
//! LED of its robot's bearings, so `C` is dense there, which `S` is anyway.

use asterism_model::Pose2;
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Matrix3xX, SMatrix, Vector2, Vector3};

use super::factors::{BearingFactor, OdometryFactor, huber_weight};

mod system;
pub use system::LinearSystem;

/// The unknowns and the measurements between them.
#[derive(Debug, Clone, Default)]
pub struct Problem {
    /// Robot poses (map frame), each robot's in time order.
    pub poses: Vec<Pose2>,
    /// LED positions (map frame), metres.
    pub leds: Vec<Vector3<f64>>,
    /// (pose, LED, factor).
    pub bearings: Vec<(usize, usize, BearingFactor)>,
    /// (pose `a`, factor) between pose `a` and pose `a + 1`.
    pub odometry: Vec<(usize, OdometryFactor)>,
    /// (pose, prior, σ of x and y in m, σ of θ in rad).
    pub pose_priors: Vec<(usize, Pose2, f64, f64)>,
    /// (LED, prior position, σ per axis in m).
    pub led_priors: Vec<(usize, Vector3<f64>, Vector3<f64>)>,
    /// Per pose, the robot it belongs to (read only with `tilts`).
    pub pose_robot: Vec<usize>,
    /// Each robot's camera tilt correction (about base x, then y, radians; as `locate::tilt`),
    /// estimated with the rest; empty: every camera is taken as calibrated.
    pub tilts: Vec<Vector2<f64>>,
    /// σ of the zero-mean prior on each tilt angle, radians (> 0 with `tilts`).
    pub tilt_sigma_rad: f64,
}

/// How the solver runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdjustParams {
    /// Most Levenberg–Marquardt iterations.
    pub max_iterations: usize,
    /// Huber threshold of the bearing residuals, in σ.
    pub huber_k: f64,
    /// Relative cost decrease below which the solver stops.
    pub tolerance: f64,
}

impl Default for AdjustParams {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            huber_k: 2.0,
            tolerance: 1e-7,
        }
    }
}

/// What the solver reached.
#[derive(Debug, Clone, PartialEq)]
pub struct Adjusted {
    /// The final robust cost (½ Σ ρ(r²)).
    pub cost: f64,
    /// Iterations run.
    pub iterations: usize,
    /// RMS of the whitened bearing residuals (1 when the bearings' σ is right).
    pub rms_bearing: f64,
    /// Bearings more than 3 σ off at the end.
    pub outliers: usize,
    /// Marginal covariance of each LED, m².
    pub led_covariances: Vec<Matrix3<f64>>,
    /// Marginal covariance of each robot's tilt, rad² (empty without tilts).
    pub tilt_covariances: Vec<Matrix2<f64>>,
}

/// Why the problem could not be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdjustError {
    /// No poses or no LEDs.
    #[error("nothing to adjust: {poses} poses, {leds} LEDs")]
    Empty {
        /// Poses given.
        poses: usize,
        /// LEDs given.
        leds: usize,
    },
    /// A factor refers to a pose or LED that does not exist.
    #[error("a measurement refers to a missing pose or LED")]
    BadIndex,
    /// The information matrix is singular: something is not observed (no prior fixes the frame).
    #[error("the problem is not fully constrained (singular information)")]
    Singular,
}

/// The normal equations Jᵀ W J and Jᵀ W r in their arrow blocks.
struct Normal {
    pose_diag: Vec<Matrix3<f64>>,
    /// `pose_off[k]` = H(k + 1, k).
    pose_off: Vec<Matrix3<f64>>,
    /// H over the far side: the LEDs (3J), then the robots' tilts (2 each).
    far: DMatrix<f64>,
    /// LEDs on the far side.
    leds: usize,
    /// H(pose, far side), 3K × (3J + 2R).
    cross: DMatrix<f64>,
    grad: DVector<f64>,
    cost: f64,
}

/// Solves `problem` in place (its poses and LEDs become the estimate).
pub fn adjust(problem: &mut Problem, params: &AdjustParams) -> Result<Adjusted, AdjustError> {
    check(problem)?;
    let mut lambda = 1e-4;
    let mut normal = linearize(problem, params);
    let mut iterations = 0;
    while iterations < params.max_iterations {
        iterations += 1;
        let Some(step) = solve(&normal, lambda) else {
            lambda *= 10.0;
            if lambda > 1e8 {
                return Err(AdjustError::Singular);
            }
            continue;
        };
        let trial = stepped(problem, &step);
        let trial_cost = cost(&trial, params);
        if trial_cost < normal.cost {
            let gain = (normal.cost - trial_cost) / normal.cost.max(1e-300);
            *problem = trial;
            normal = linearize(problem, params);
            lambda = (lambda / 3.0).max(1e-9);
            if gain < params.tolerance {
                break;
            }
        } else {
            lambda *= 4.0;
            if lambda > 1e8 {
                break;
            }
        }
    }
    let (led_covariances, tilt_covariances) = marginals(&normal).ok_or(AdjustError::Singular)?;
    let (rms_bearing, outliers) = bearing_stats(problem);
    Ok(Adjusted {
        cost: normal.cost,
        iterations,
        rms_bearing,
        outliers,
        led_covariances,
        tilt_covariances,
    })
}

fn check(p: &Problem) -> Result<(), AdjustError> {
    let (k, j) = (p.poses.len(), p.leds.len());
    if k == 0 || j == 0 {
        return Err(AdjustError::Empty { poses: k, leds: j });
    }
    let ok = p.bearings.iter().all(|&(a, l, _)| a < k && l < j)
        && p.odometry.iter().all(|&(a, _)| a + 1 < k)
        && p.pose_priors.iter().all(|&(a, ..)| a < k)
        && p.led_priors.iter().all(|&(l, ..)| l < j)
        && (p.tilts.is_empty()
            || (p.pose_robot.len() == k
                && p.pose_robot.iter().all(|&r| r < p.tilts.len())
                && p.tilt_sigma_rad > 0.0));
    ok.then_some(()).ok_or(AdjustError::BadIndex)
}

/// Huber's ρ of a whitened residual norm `r` (½ r² inside `k`).
fn rho(r: f64, k: f64) -> f64 {
    if r <= k {
        0.5 * r * r
    } else {
        k * r - 0.5 * k * k
    }
}

/// The whitened residual of bearing `(a, l, f)`, through its robot's tilt when tilts are solved.
fn bearing_residual(p: &Problem, a: usize, l: usize, f: &BearingFactor) -> Vector2<f64> {
    match p
        .tilts
        .get(p.pose_robot.get(a).copied().unwrap_or(usize::MAX))
    {
        Some(t) => f.residual_tilted(&p.poses[a], &p.leds[l], t),
        None => f.residual(&p.poses[a], &p.leds[l]),
    }
}

fn cost(p: &Problem, params: &AdjustParams) -> f64 {
    let bearings: f64 = p
        .bearings
        .iter()
        .map(|(a, l, f)| rho(bearing_residual(p, *a, *l, f).norm(), params.huber_k))
        .sum();
    let odometry: f64 = p
        .odometry
        .iter()
        .map(|(a, f)| 0.5 * f.residual(&p.poses[*a], &p.poses[a + 1]).norm_squared())
        .sum();
    bearings + odometry + prior_cost(p)
}

fn pose_prior_residual(pose: &Pose2, prior: &Pose2, s_xy: f64, s_t: f64) -> Vector3<f64> {
    Vector3::new(
        (pose.x - prior.x) / s_xy,
        (pose.y - prior.y) / s_xy,
        asterism_model::wrap_angle(pose.theta - prior.theta) / s_t,
    )
}

fn prior_cost(p: &Problem) -> f64 {
    let poses: f64 = p
        .pose_priors
        .iter()
        .map(|(a, prior, s, t)| {
            0.5 * pose_prior_residual(&p.poses[*a], prior, *s, *t).norm_squared()
        })
        .sum();
    let leds: f64 = p
        .led_priors
        .iter()
        .map(|(l, prior, s)| 0.5 * (p.leds[*l] - prior).component_div(s).norm_squared())
        .sum();
    let tilts: f64 = p
        .tilts
        .iter()
        .map(|t| 0.5 * (t / p.tilt_sigma_rad).norm_squared())
        .sum();
    poses + leds + tilts
}

fn linearize(p: &Problem, params: &AdjustParams) -> Normal {
    let (k, j) = (p.poses.len(), p.leds.len());
    let m = 3 * j + 2 * p.tilts.len();
    let mut n = Normal {
        pose_diag: vec![Matrix3::zeros(); k],
        pose_off: vec![Matrix3::zeros(); k.saturating_sub(1)],
        far: DMatrix::zeros(m, m),
        leds: j,
        cross: DMatrix::zeros(3 * k, m),
        grad: DVector::zeros(3 * k + m),
        cost: 0.0,
    };
    for (a, l, f) in &p.bearings {
        add_bearing(&mut n, p, (*a, *l, f), params);
    }
    for (a, f) in &p.odometry {
        let (r, jac) = f.linearize(&p.poses[*a], &p.poses[a + 1]);
        n.cost += 0.5 * r.norm_squared();
        let (ja, jb) = (jac.fixed_columns::<3>(0), jac.fixed_columns::<3>(3));
        n.pose_diag[*a] += ja.tr_mul(&ja);
        n.pose_diag[a + 1] += jb.tr_mul(&jb);
        n.pose_off[*a] += jb.tr_mul(&ja);
        add3(&mut n.grad, 3 * a, &ja.tr_mul(&r));
        add3(&mut n.grad, 3 * (a + 1), &jb.tr_mul(&r));
    }
    for (a, prior, s, t) in &p.pose_priors {
        let r = pose_prior_residual(&p.poses[*a], prior, *s, *t);
        let inv = Vector3::new(1.0 / s, 1.0 / s, 1.0 / t);
        n.cost += 0.5 * r.norm_squared();
        n.pose_diag[*a] += Matrix3::from_diagonal(&inv.component_mul(&inv));
        add3(&mut n.grad, 3 * a, &r.component_mul(&inv));
    }
    for (l, prior, s) in &p.led_priors {
        let r = (p.leds[*l] - prior).component_div(s);
        let inv = s.map(|v| 1.0 / v);
        n.cost += 0.5 * r.norm_squared();
        let mut block = n.far.fixed_view_mut::<3, 3>(3 * l, 3 * l);
        block += Matrix3::from_diagonal(&inv.component_mul(&inv));
        add3(&mut n.grad, 3 * (k + l), &r.component_mul(&inv));
    }
    let w = 1.0 / p.tilt_sigma_rad.powi(2);
    for (r, t) in p.tilts.iter().enumerate() {
        let at = 3 * j + 2 * r;
        n.cost += 0.5 * w * t.norm_squared();
        for i in 0..2 {
            n.far[(at + i, at + i)] += w;
            n.grad[3 * k + at + i] += w * t[i];
        }
    }
    n
}

/// Adds one bearing's Huber-weighted terms (with its robot's tilt when tilts are solved).
fn add_bearing(
    n: &mut Normal,
    p: &Problem,
    (a, l, f): (usize, usize, &BearingFactor),
    params: &AdjustParams,
) {
    let k = p.poses.len();
    let robot = p.pose_robot.get(a).copied().filter(|&r| r < p.tilts.len());
    let (r, jac): (Vector2<f64>, SMatrix<f64, 2, 8>) = match robot {
        Some(rb) => f.linearize_tilted(&p.poses[a], &p.leds[l], &p.tilts[rb]),
        None => {
            let (r, j6) = f.linearize(&p.poses[a], &p.leds[l]);
            let mut j8 = SMatrix::<f64, 2, 8>::zeros();
            j8.fixed_columns_mut::<6>(0).copy_from(&j6);
            (r, j8)
        }
    };
    let norm = r.norm();
    let w = huber_weight(norm, params.huber_k);
    n.cost += rho(norm, params.huber_k);
    let (jp, jl) = (jac.fixed_columns::<3>(0), jac.fixed_columns::<3>(3));
    n.pose_diag[a] += jp.tr_mul(&jp) * w;
    let mut block = n.far.fixed_view_mut::<3, 3>(3 * l, 3 * l);
    block += jl.tr_mul(&jl) * w;
    let mut block = n.cross.fixed_view_mut::<3, 3>(3 * a, 3 * l);
    block += jp.tr_mul(&jl) * w;
    add3(&mut n.grad, 3 * a, &(jp.tr_mul(&r) * w));
    add3(&mut n.grad, 3 * (k + l), &(jl.tr_mul(&r) * w));
    let Some(rb) = robot else { return };
    let jt = jac.fixed_columns::<2>(6);
    let at = 3 * n.leds + 2 * rb;
    let mut block = n.far.fixed_view_mut::<2, 2>(at, at);
    block += jt.tr_mul(&jt) * w;
    let lt = jl.tr_mul(&jt) * w;
    let mut block = n.far.fixed_view_mut::<3, 2>(3 * l, at);
    block += lt;
    let mut block = n.far.fixed_view_mut::<2, 3>(at, 3 * l);
    block += lt.transpose();
    let mut block = n.cross.fixed_view_mut::<3, 2>(3 * a, at);
    block += jp.tr_mul(&jt) * w;
    let mut seg = n.grad.fixed_rows_mut::<2>(3 * k + at);
    seg += jt.tr_mul(&r) * w;
}

fn add3(v: &mut DVector<f64>, at: usize, x: &Vector3<f64>) {
    let mut seg = v.fixed_rows_mut::<3>(at);
    seg += x;
}

/// Marquardt damping: the diagonal scaled by 1 + λ, plus a tiny absolute term.
fn damped(m: &Matrix3<f64>, lambda: f64) -> Matrix3<f64> {
    let mut d = *m;
    for i in 0..3 {
        d[(i, i)] += lambda * m[(i, i)] + 1e-12;
    }
    d
}

/// The block-bidiagonal Cholesky factor of the pose block and `W = L⁻¹ B`.
struct PoseFactor {
    diag: Vec<Matrix3<f64>>,
    /// `sub[k]` = L(k + 1, k).
    sub: Vec<Matrix3<f64>>,
    w: DMatrix<f64>,
}

fn factor_poses(n: &Normal, lambda: f64) -> Option<PoseFactor> {
    let k = n.pose_diag.len();
    let cols = n.cross.ncols();
    let mut diag = Vec::with_capacity(k);
    let mut sub: Vec<Matrix3<f64>> = Vec::with_capacity(k.saturating_sub(1));
    let mut w = DMatrix::zeros(3 * k, cols);
    let mut prev_w: Option<Matrix3xX<f64>> = None;
    for i in 0..k {
        let mut d = damped(&n.pose_diag[i], lambda);
        if i > 0 {
            d -= sub[i - 1] * sub[i - 1].transpose();
        }
        let l = d.cholesky()?.l();
        // W_i = L_ii⁻¹ (B_i − L(i, i−1) W_(i−1)).
        let mut rhs: Matrix3xX<f64> = n.cross.fixed_rows::<3>(3 * i).into_owned();
        if let Some(pw) = &prev_w {
            rhs -= sub[i - 1] * pw;
        }
        let wi = l.solve_lower_triangular(&rhs)?;
        w.fixed_rows_mut::<3>(3 * i).copy_from(&wi);
        prev_w = Some(wi);
        if i + 1 < k {
            // L(i+1, i) = H(i+1, i) L_iiᵀ⁻¹, i.e. its transpose is L_ii⁻¹ H(i+1, i)ᵀ.
            let m = l.solve_lower_triangular(&n.pose_off[i].transpose())?;
            sub.push(m.transpose());
        }
        diag.push(l);
    }
    Some(PoseFactor { diag, sub, w })
}

/// `S = C − Wᵀ W` over the far side (LEDs and tilts), `C`'s diagonal damped.
fn schur(n: &Normal, f: &PoseFactor, lambda: f64) -> DMatrix<f64> {
    let mut s = &n.far - f.w.tr_mul(&f.w);
    for i in 0..n.far.nrows() {
        s[(i, i)] += lambda * n.far[(i, i)] + 1e-12;
    }
    s
}

/// Solves (H + damping) δ = −g.
fn solve(n: &Normal, lambda: f64) -> Option<DVector<f64>> {
    let k = n.pose_diag.len();
    let f = factor_poses(n, lambda)?;
    let s = schur(n, &f, lambda).cholesky()?;
    let b = -&n.grad;
    // u_p = L⁻¹ b_p (forward over the bidiagonal).
    let mut u = DVector::zeros(3 * k);
    for i in 0..k {
        let mut r: Vector3<f64> = b.fixed_rows::<3>(3 * i).into_owned();
        if i > 0 {
            r -= f.sub[i - 1] * u.fixed_rows::<3>(3 * (i - 1));
        }
        u.fixed_rows_mut::<3>(3 * i)
            .copy_from(&f.diag[i].solve_lower_triangular(&r)?);
    }
    let rhs_l = b.rows(3 * k, b.len() - 3 * k) - f.w.tr_mul(&u);
    let x_l = s.solve(&rhs_l);
    // x_p = L⁻ᵀ (u − W x_l) (backward).
    let v = u - &f.w * &x_l;
    let mut x_p = DVector::zeros(3 * k);
    for i in (0..k).rev() {
        let mut r: Vector3<f64> = v.fixed_rows::<3>(3 * i).into_owned();
        if i + 1 < k {
            r -= f.sub[i].transpose() * x_p.fixed_rows::<3>(3 * (i + 1));
        }
        x_p.fixed_rows_mut::<3>(3 * i)
            .copy_from(&f.diag[i].transpose().solve_upper_triangular(&r)?);
    }
    let mut step = DVector::zeros(b.len());
    step.rows_mut(0, 3 * k).copy_from(&x_p);
    step.rows_mut(3 * k, x_l.len()).copy_from(&x_l);
    step.iter().all(|v| v.is_finite()).then_some(step)
}

fn stepped(p: &Problem, step: &DVector<f64>) -> Problem {
    let mut out = p.clone();
    let k = p.poses.len();
    for (i, pose) in out.poses.iter_mut().enumerate() {
        pose.x += step[3 * i];
        pose.y += step[3 * i + 1];
        pose.theta = asterism_model::wrap_angle(pose.theta + step[3 * i + 2]);
    }
    for (l, led) in out.leds.iter_mut().enumerate() {
        *led += step.fixed_rows::<3>(3 * (k + l));
    }
    let j = p.leds.len();
    for (r, tilt) in out.tilts.iter_mut().enumerate() {
        *tilt += step.fixed_rows::<2>(3 * (k + j) + 2 * r);
    }
    out
}

/// Each LED's 3 × 3 block and each tilt's 2 × 2 block of S⁻¹, undamped.
type Marginals = (Vec<Matrix3<f64>>, Vec<Matrix2<f64>>);

fn marginals(n: &Normal) -> Option<Marginals> {
    let f = factor_poses(n, 0.0)?;
    let inv = schur(n, &f, 0.0).cholesky()?.inverse();
    let leds = (0..n.leds)
        .map(|l| inv.fixed_view::<3, 3>(3 * l, 3 * l).into_owned())
        .collect();
    let tilts = (3 * n.leds..inv.nrows())
        .step_by(2)
        .map(|at| inv.fixed_view::<2, 2>(at, at).into_owned())
        .collect();
    Some((leds, tilts))
}

fn bearing_stats(p: &Problem) -> (f64, usize) {
    if p.bearings.is_empty() {
        return (0.0, 0);
    }
    let norms: Vec<f64> = p
        .bearings
        .iter()
        .map(|(a, l, f)| bearing_residual(p, *a, *l, f).norm())
        .collect();
    // Each bearing residual has two components.
    let rms = (norms.iter().map(|r| r * r).sum::<f64>() / (2.0 * norms.len() as f64)).sqrt();
    (rms, norms.iter().filter(|r| **r > 3.0).count())
}
