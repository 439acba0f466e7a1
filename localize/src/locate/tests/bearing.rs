use nalgebra::{Matrix2, Vector3};

use super::sim;
use crate::locate::bearing::{
    BearingError, BearingParams, Ray, intersect_horizontal, intersection_jacobian,
};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn slanted_bearing_hand_case() {
    // Camera at (0.1, 0, 0.3); bearing 45° up along +x; plane 2.3 m → 2 m above the camera, so the
    // point is 2 m ahead of the camera: (2.1, 0). Range 2√2 m. Across the ray (y): σ_y = 2√2 · 0.01,
    // σ_y² = 8e-4. In the ray's vertical plane the perpendicular error 2√2 · 0.01 projects onto the
    // floor through sin 45°: σ_x = 0.04, σ_x² = 1.6e-3.
    let p = BearingParams::default();
    let u = Vector3::new(1.0, 0.0, 1.0).normalize();
    let q = intersect_horizontal(&u, 0.01, &Vector3::new(0.1, 0.0, 0.3), 2.3, &p).unwrap();
    assert!(
        close(q.xy.x, 2.1, 1e-12) && close(q.xy.y, 0.0, 1e-12),
        "{:?}",
        q.xy
    );
    let expected = Matrix2::new(1.6e-3, 0.0, 0.0, 8e-4);
    assert!((q.cov - expected).abs().max() < 1e-15, "{:?}", q.cov);
}

#[test]
fn vertical_and_general_hand_cases() {
    let p = BearingParams::default();
    // Straight up from (0.2, −0.1, 0.5) to z = 3: the point is under nothing but the camera, and
    // Σ = σ² d² I = (0.002)² · 2.5² I = 2.5e-5 I.
    let q =
        intersect_horizontal(&Vector3::z(), 0.002, &Vector3::new(0.2, -0.1, 0.5), 3.0, &p).unwrap();
    assert!(close(q.xy.x, 0.2, 1e-12) && close(q.xy.y, -0.1, 1e-12));
    assert!((q.cov - Matrix2::identity() * 2.5e-5).abs().max() < 1e-15);
    // u ∝ (0.3, −0.4, 1): a = 0.3, b = −0.4, 1/u_z² = 1.25; camera z 0.5, plane 2.5 → d = 2.
    // xy = 2 · (0.3, −0.4) = (0.6, −0.8); Σ = 1e-6 · 4 · 1.25 · [[1.09, −0.12], [−0.12, 1.16]].
    let u = Vector3::new(0.3, -0.4, 1.0).normalize();
    let q = intersect_horizontal(&u, 0.001, &Vector3::new(0.0, 0.0, 0.5), 2.5, &p).unwrap();
    assert!(close(q.xy.x, 0.6, 1e-12) && close(q.xy.y, -0.8, 1e-12));
    let expected = Matrix2::new(5.45e-6, -6e-7, -6e-7, 5.8e-6);
    assert!((q.cov - expected).abs().max() < 1e-18, "{:?}", q.cov);
}

#[test]
fn refuses_floor_pointing_flat_and_malformed_bearings() {
    let p = BearingParams::default();
    let cam = Vector3::new(0.0, 0.0, 0.3);
    let ray = |u: Vector3<f64>, s: f64| Ray::new(&u, s, &cam, &p);
    assert!(matches!(
        ray(-Vector3::z(), 0.01),
        Err(BearingError::NotUpward { .. })
    ));
    assert!(matches!(
        ray(Vector3::x(), 0.01),
        Err(BearingError::NotUpward { .. })
    ));
    let flat = Vector3::new(1.0, 0.0, 0.09).normalize();
    assert!(matches!(
        ray(flat, 0.01),
        Err(BearingError::NotUpward { .. })
    ));
    let just_enough = Vector3::new(1.0, 0.0, 0.11).normalize();
    assert!(ray(just_enough, 0.01).is_ok());
    assert!(matches!(
        ray(Vector3::new(0.0, 0.0, 2.0), 0.01),
        Err(BearingError::NotUnit { .. })
    ));
    assert_eq!(
        ray(Vector3::new(f64::NAN, 0.0, 1.0), 0.01),
        Err(BearingError::NonFinite)
    );
    assert!(matches!(
        ray(Vector3::z(), 0.0),
        Err(BearingError::BadSigma { .. })
    ));
    assert!(matches!(
        ray(Vector3::z(), 0.5),
        Err(BearingError::BadSigma { .. })
    ));
}

#[test]
fn refuses_planes_below_or_at_the_camera() {
    let p = BearingParams::default();
    let r = Ray::new(&Vector3::z(), 0.01, &Vector3::new(0.0, 0.0, 0.3), &p).unwrap();
    for z in [0.0, 0.2, 0.3, 0.35, f64::NAN] {
        assert!(
            matches!(
                r.at_height(z, &p),
                Err(BearingError::PlaneNotAboveCamera { .. })
            ),
            "z = {z}"
        );
    }
    assert!(r.at_height(0.41, &p).is_ok());
}

#[test]
fn sigma_is_floored() {
    let p = BearingParams::default();
    let u = Vector3::new(0.2, 0.1, 1.0).normalize();
    let cam = Vector3::new(0.0, 0.0, 0.3);
    let tiny = intersect_horizontal(&u, 1e-7, &cam, 2.5, &p).unwrap();
    let floor = intersect_horizontal(&u, p.min_sigma_rad, &cam, 2.5, &p).unwrap();
    assert_eq!(tiny, floor);
}

#[test]
fn jacobian_matches_central_differences() {
    let u = Vector3::new(-0.35, 0.5, 0.8);
    let d = 1.7;
    let f = |v: Vector3<f64>| v.xy() * (d / v.z);
    let j = intersection_jacobian(&u, d);
    let h = 1e-6;
    for k in 0..3 {
        let mut e = Vector3::zeros();
        e[k] = h;
        let numeric = (f(u + e) - f(u - e)) / (2.0 * h);
        assert!((j.column(k) - numeric).norm() < 1e-7, "column {k}");
    }
}

#[test]
fn covariance_matches_monte_carlo() {
    // 20 000 seeded samples of a bearing perturbed by σ = 5 mrad in its tangent plane. The sampling
    // error of a variance is √(2/N) ≈ 1 %; tolerance 5 % on variances and 0.03 on the correlation.
    let p = BearingParams::default();
    let cam = Vector3::new(0.15, -0.05, 0.4);
    let u = Vector3::new(0.6, -0.3, 0.7).normalize();
    let sigma = 0.005;
    let exact = intersect_horizontal(&u, sigma, &cam, 3.1, &p).unwrap();
    let mut rng = sim::rng(11);
    let n = 20_000;
    let samples: Vec<_> = (0..n)
        .map(|_| {
            intersect_horizontal(&sim::perturb(&mut rng, &u, sigma), sigma, &cam, 3.1, &p)
                .unwrap()
                .xy
        })
        .collect();
    let mean = samples.iter().sum::<nalgebra::Vector2<f64>>() / n as f64;
    let cov = samples
        .iter()
        .map(|s| (s - mean) * (s - mean).transpose())
        .sum::<Matrix2<f64>>()
        / (n - 1) as f64;
    for k in 0..2 {
        let rel = cov[(k, k)] / exact.cov[(k, k)] - 1.0;
        assert!(
            rel.abs() < 0.05,
            "variance {k}: MC {} vs {}",
            cov[(k, k)],
            exact.cov[(k, k)]
        );
    }
    let corr = |c: &Matrix2<f64>| c[(0, 1)] / (c[(0, 0)] * c[(1, 1)]).sqrt();
    assert!((corr(&cov) - corr(&exact.cov)).abs() < 0.03);
    assert!(
        (mean - exact.xy).norm() < 0.01,
        "bias {:?}",
        mean - exact.xy
    );
}
