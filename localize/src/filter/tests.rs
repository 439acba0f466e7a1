//! Scenario tests of the whole filter on simulated robots (all seeded, so deterministic).

use super::*;
use asterism_model::wrap_angle;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};

#[test]
fn state_indices_are_x_y_theta() {
    assert_eq!(StateIndex::X.idx(), 0);
    assert_eq!(StateIndex::Theta.idx(), 2);
}

/// A robot driving with eq. 11, noisy biased wheel odometry, and landmark fixes.
struct Sim {
    rng: ChaCha8Rng,
    truth: State,
    odom: OdomReading,
}

/// Per-step standard deviations the simulated odometry claims (and uses as its noise).
const ODOM_SIGMA_S: f64 = 0.002;
const ODOM_SIGMA_W: f64 = 0.002;
/// Unmodelled heading bias of the odometry, rad per step (a wheel-diameter mismatch).
const ODOM_BIAS_W: f64 = 0.001;
const FIX_SIGMA: [f64; 3] = [0.03, 0.03, 0.02];

impl Sim {
    fn new(seed: u64, truth: State) -> Self {
        let odom = OdomReading {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            cov: Matrix3::zeros(),
        };
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            truth,
            odom,
        }
    }

    /// Standard normal sample (Box–Muller).
    fn gauss(&mut self) -> f64 {
        let u1: f64 = self.rng.random::<f64>().max(1e-300);
        let u2: f64 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }

    /// Moves the truth by (s, ω) and the odometry by a noisy, biased version; returns the increment.
    fn step(&mut self, s: f64, w: f64) -> MotionInput {
        let phi = self.truth[2] + w;
        self.truth = State::new(
            self.truth[0] + s * phi.cos(),
            self.truth[1] + s * phi.sin(),
            wrap_angle(phi),
        );
        let s_m = s + ODOM_SIGMA_S * self.gauss();
        let w_m = w + ODOM_BIAS_W + ODOM_SIGMA_W * self.gauss();
        let prev = self.odom;
        let psi = prev.theta + w_m;
        let (sp, cp) = psi.sin_cos();
        // the odometry propagates its covariance with the same model: Σ = F Σ Fᵀ + B Σu Bᵀ
        let f = Matrix3::new(1.0, 0.0, -s_m * sp, 0.0, 1.0, s_m * cp, 0.0, 0.0, 1.0);
        let b = nalgebra::Matrix3x2::new(cp, -s_m * sp, sp, s_m * cp, 0.0, 1.0);
        let su = Matrix2::new(ODOM_SIGMA_S.powi(2), 0.0, 0.0, ODOM_SIGMA_W.powi(2));
        self.odom = OdomReading {
            x: prev.x + s_m * cp,
            y: prev.y + s_m * sp,
            theta: psi,
            cov: f * prev.cov * f.transpose() + b * su * b.transpose(),
        };
        MotionInput::from_odometry(&prev, &self.odom).unwrap()
    }

    fn pose_fix(&mut self) -> (Vector3<f64>, Matrix3<f64>) {
        let n = Vector3::new(self.gauss(), self.gauss(), self.gauss());
        let sigma = Vector3::from(FIX_SIGMA);
        let z = self.truth + n.component_mul(&sigma);
        (z, Matrix3::from_diagonal(&sigma.component_mul(&sigma)))
    }

    /// One LED at `l` (map frame) seen from the true pose, with σ per axis (m).
    fn led_fix(&mut self, l: &Vector2<f64>, sigma: f64) -> Vector2<f64> {
        let (st, ct) = self.truth[2].sin_cos();
        let (dx, dy) = (l.x - self.truth[0], l.y - self.truth[1]);
        let clean = Vector2::new(ct * dx + st * dy, -st * dx + ct * dy);
        clean + Vector2::new(self.gauss(), self.gauss()) * sigma
    }

    /// A smooth drive: 0.05 m per step with a slowly varying turn rate.
    fn control(k: usize) -> (f64, f64) {
        (0.05, 0.03 * (k as f64 / 60.0).sin())
    }
}

fn pose_error(ekf: &Ekf, truth: &State) -> (f64, f64) {
    let x = ekf.state();
    let pos = ((x[0] - truth[0]).powi(2) + (x[1] - truth[1]).powi(2)).sqrt();
    (pos, wrap_angle(x[2] - truth[2]).abs())
}

/// NEES = eᵀ P⁻¹ e of the current estimate.
fn nees(ekf: &Ekf, truth: &State) -> f64 {
    let mut e = ekf.state() - truth;
    e[2] = wrap_angle(e[2]);
    let p_inv = ekf.covariance().try_inverse().unwrap();
    (e.transpose() * p_inv * e)[(0, 0)]
}

#[test]
fn converges_to_truth_with_noisy_odometry_and_fixes() {
    let mut sim = Sim::new(7, State::new(2.0, 1.0, 0.7));
    let p0 = Cov::from_diagonal(&Vector3::new(1.0, 1.0, 0.5));
    let mut ekf = Ekf::new(State::new(2.5, 0.6, 0.4), p0, EkfParams::default()).unwrap();
    let mut dead_reckoning = ekf.clone();
    let (mut sq_pos, mut sq_th, mut sum_nees, mut n) = (0.0, 0.0, 0.0, 0.0);
    let (mut outliers, mut genuine_gated) = (0, 0);
    for k in 0..2000 {
        let (s, w) = Sim::control(k);
        let u = sim.step(s, w);
        ekf.predict(&u).unwrap();
        dead_reckoning.predict(&u).unwrap();
        if k % 10 == 9 {
            let (mut z, r) = sim.pose_fix();
            if k % 370 == 369 {
                // a misidentified landmark: 1 m off
                z[0] += 1.0;
                let before = ekf.state();
                assert!(ekf.update_pose(&z, &r).is_gated(), "outlier at step {k}");
                assert_eq!(ekf.state(), before);
                outliers += 1;
            } else {
                let out = ekf.update_pose(&z, &r);
                assert!(
                    !matches!(out, UpdateOutcome::Rejected(_)),
                    "step {k}: {out:?}"
                );
                genuine_gated += usize::from(out.is_gated());
            }
        }
        if k >= 500 {
            let (ep, et) = pose_error(&ekf, &sim.truth);
            sq_pos += ep * ep;
            sq_th += et * et;
            sum_nees += nees(&ekf, &sim.truth);
            n += 1.0;
        }
    }
    let (rms_pos, rms_th) = ((sq_pos / n).sqrt(), (sq_th / n).sqrt());
    let mean_nees = sum_nees / n;
    assert_eq!(outliers, 5);
    // a consistent filter gates 0.1 % of genuine fixes (about 0.2 of these 195)
    assert!(genuine_gated <= 2, "{genuine_gated} genuine fixes gated");
    // fixes alone: 2-D rms 4.2 cm, 0.02 rad
    assert!(rms_pos < 0.035, "rms position error {rms_pos}");
    assert!(rms_th < 0.025, "rms heading error {rms_th}");
    // consistent (3 dof → mean 3), allowing for the unmodelled odometry bias
    assert!(mean_nees < 5.0, "mean NEES {mean_nees}");
    // the fixes matter: odometry alone has drifted far
    assert!(pose_error(&dead_reckoning, &sim.truth).0 > 1.0);
}

/// Feeds one fix to the main filter and the relocalizer; true when the main filter was reset.
fn fix_with_relocalizer(
    ekf: &mut Ekf,
    rl: &mut Relocalizer,
    z: &Vector3<f64>,
    r: &Matrix3<f64>,
) -> bool {
    match ekf.update_pose(z, r) {
        UpdateOutcome::Accepted { .. } => rl.on_accepted_fix(),
        UpdateOutcome::Gated { .. } => {
            if let Some((x, p)) = rl.on_gated_fix(z, r) {
                ekf.reset(x, p).unwrap();
                return true;
            }
        }
        UpdateOutcome::Rejected(e) => panic!("{e}"),
    }
    false
}

#[test]
fn relocalizes_after_a_kidnap() {
    let mut sim = Sim::new(11, State::new(1.0, 1.0, 0.0));
    let p0 = Cov::from_diagonal(&Vector3::new(0.01, 0.01, 0.01));
    let mut ekf = Ekf::new(sim.truth, p0, EkfParams::default()).unwrap();
    let mut rl = Relocalizer::new(RelocalizerParams::default(), EkfParams::default()).unwrap();
    let (mut fixes_after_kidnap, mut gated_after_reset) = (0, 0);
    let mut reset_at = None;
    for k in 0..1200 {
        if k == 400 {
            // picked up and put down 3 m away, turned by 0.5 rad; odometry notices nothing
            sim.truth += Vector3::new(3.0, 0.0, 0.5);
            assert!(pose_error(&ekf, &sim.truth).0 > 2.9);
        }
        let (s, w) = Sim::control(k);
        let u = sim.step(s, w);
        ekf.predict(&u).unwrap();
        rl.predict(&u);
        if k % 10 != 9 {
            continue;
        }
        let (z, r) = sim.pose_fix();
        let gated_by_main = ekf.mahalanobis2_pose(&z, &r) > ekf.params().gate_pose_chi2;
        let reset = fix_with_relocalizer(&mut ekf, &mut rl, &z, &r);
        if k < 400 {
            assert!(
                !gated_by_main && !reset,
                "step {k}: before the kidnap every fix is accepted"
            );
            continue;
        }
        fixes_after_kidnap += 1;
        if reset_at.is_none() {
            assert!(
                gated_by_main,
                "step {k}: the main filter must gate the kidnapped fixes"
            );
            assert_eq!(reset, fixes_after_kidnap == 3, "fix {fixes_after_kidnap}");
            if reset {
                reset_at = Some(fixes_after_kidnap);
            }
        } else {
            assert!(!reset, "step {k}: a second reset");
            gated_after_reset += usize::from(gated_by_main);
        }
    }
    assert_eq!(reset_at, Some(3));
    // 77 fixes after the reset: the filter tracks (a genuine fix is gated 0.1 % of the time)
    assert!(
        gated_after_reset <= 1,
        "{gated_after_reset} fixes gated after the reset"
    );
    let (ep, et) = pose_error(&ekf, &sim.truth);
    assert!(ep < 0.05 && et < 0.03, "final error {ep} m, {et} rad");
}

#[test]
fn single_led_updates_converge() {
    // a circle of radius 2.5 m around (4, 4) under a 5 × 5 grid of LEDs 2 m apart
    let mut sim = Sim::new(23, State::new(6.5, 4.0, FRAC_PI_2));
    let leds: Vec<Vector2<f64>> = (0..5)
        .flat_map(|i| (0..5).map(move |j| Vector2::new(2.0 * i as f64, 2.0 * j as f64)))
        .collect();
    // started from a pose fix: 10 cm and 0.05 rad off (a single LED cannot recover a large heading
    // error: the first linearization would be too far off)
    let p0 = Cov::from_diagonal(&Vector3::new(0.01, 0.01, 0.0025));
    let mut ekf = Ekf::new(
        State::new(6.58, 3.94, FRAC_PI_2 + 0.05),
        p0,
        EkfParams::default(),
    )
    .unwrap();
    let mut dead_reckoning = ekf.clone();
    let r = Matrix2::identity() * 0.01_f64.powi(2);
    let (mut sq_pos, mut sq_th, mut n, mut gated) = (0.0, 0.0, 0.0, 0);
    for k in 0..1500 {
        let u = sim.step(0.05, 0.02);
        dead_reckoning.predict(&u).unwrap();
        ekf.predict(&u).unwrap();
        if k % 5 == 4 {
            // the LED nearest to the robot, one at a time
            let t = Vector2::new(sim.truth[0], sim.truth[1]);
            let l = *leds
                .iter()
                .min_by(|a, b| (*a - t).norm().total_cmp(&(*b - t).norm()))
                .unwrap();
            let m = sim.led_fix(&l, 0.01);
            let out = ekf.update_point(&l, &m, &r);
            gated += usize::from(out.is_gated());
        }
        if k >= 750 {
            let (ep, et) = pose_error(&ekf, &sim.truth);
            sq_pos += ep * ep;
            sq_th += et * et;
            n += 1.0;
        }
    }
    let (rms_pos, rms_th) = ((sq_pos / n).sqrt(), (sq_th / n).sqrt());
    assert!(rms_pos < 0.03, "rms position error {rms_pos}");
    assert!(rms_th < 0.02, "rms heading error {rms_th}");
    assert!(gated <= 2, "{gated} of 300 genuine LED fixes gated");
    assert!(pose_error(&dead_reckoning, &sim.truth).0 > 0.5);
}

/// One step of a random filter workload.
#[derive(Debug, Clone)]
enum Op {
    Predict {
        s: f64,
        omega: f64,
        log_var: [f64; 3],
    },
    Pose {
        offset: [f64; 3],
        log_var: [f64; 3],
        rho: f64,
    },
    Point {
        offset: [f64; 2],
        meas: [f64; 2],
        log_var: f64,
    },
}

fn op() -> impl Strategy<Value = Op> {
    let lv = -12.0..2.0f64;
    prop_oneof![
        (
            -3.0..3.0f64,
            -3.2..3.2f64,
            [lv.clone(), lv.clone(), lv.clone()]
        )
            .prop_map(|(s, omega, log_var)| Op::Predict { s, omega, log_var }),
        (
            [-5.0..5.0f64, -5.0..5.0f64, -4.0..4.0f64],
            [lv.clone(), lv.clone(), lv.clone()],
            -0.99..0.99f64
        )
            .prop_map(|(offset, log_var, rho)| Op::Pose {
                offset,
                log_var,
                rho
            }),
        (
            [-4.0..4.0f64, -4.0..4.0f64],
            [-4.0..4.0f64, -4.0..4.0f64],
            lv
        )
            .prop_map(|(offset, meas, log_var)| Op::Point {
                offset,
                meas,
                log_var
            }),
    ]
}

fn apply(ekf: &mut Ekf, op: &Op) {
    let x = ekf.state();
    match *op {
        Op::Predict { s, omega, log_var } => {
            let [a, b, c] = log_var.map(|e| 10f64.powf(e));
            let u = MotionInput {
                s,
                omega,
                lateral: 0.0,
                var_s: a,
                var_omega: b,
                var_lateral: c,
            };
            ekf.predict(&u).unwrap();
        }
        Op::Pose {
            offset,
            log_var,
            rho,
        } => {
            let [a, b, c] = log_var.map(|e| 10f64.powf(e));
            let cxy = rho * (a * b).sqrt();
            let r = Matrix3::new(a, cxy, 0.0, cxy, b, 0.0, 0.0, 0.0, c);
            let z = x + Vector3::from(offset);
            assert!(!matches!(
                ekf.update_pose(&z, &r),
                UpdateOutcome::Rejected(_)
            ));
        }
        Op::Point {
            offset,
            meas,
            log_var,
        } => {
            let l = Vector2::new(x[0] + offset[0], x[1] + offset[1]);
            let r = Matrix2::identity() * 10f64.powf(log_var);
            assert!(!matches!(
                ekf.update_point(&l, &Vector2::from(meas), &r),
                UpdateOutcome::Rejected(_)
            ));
        }
    }
}

fn assert_healthy(ekf: &Ekf) {
    let (x, p) = (ekf.state(), ekf.covariance());
    let prm = ekf.params();
    assert!(x.iter().all(|v| v.is_finite()), "{x}");
    assert!(x[2] > -PI && x[2] <= PI, "{x}");
    assert_eq!(p, p.transpose(), "not symmetric");
    assert!(p.cholesky().is_some(), "not positive definite: {p}");
    let min_eig = p.symmetric_eigenvalues().min();
    assert!(min_eig > 0.0, "min eigenvalue {min_eig}");
    assert!(p[(0, 0)] <= prm.max_var_xy_m2 && p[(1, 1)] <= prm.max_var_xy_m2);
    assert!(p[(2, 2)] <= prm.max_var_theta_rad2);
    assert!(p[(0, 0)] >= prm.min_var_xy_m2 && p[(2, 2)] >= prm.min_var_theta_rad2);
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 64,
        rng_seed: RngSeed::Fixed(0x5EED_A57E),
        ..ProptestConfig::default()
    })]

    #[test]
    fn covariance_stays_symmetric_positive_definite(ops in vec(op(), 100..400)) {
        let p0 = Cov::from_diagonal(&Vector3::new(0.5, 0.5, 0.2));
        let mut ekf = Ekf::new(State::new(1.0, 2.0, 0.3), p0, EkfParams::default()).unwrap();
        for op in &ops {
            apply(&mut ekf, op);
            assert_healthy(&ekf);
        }
    }
}
