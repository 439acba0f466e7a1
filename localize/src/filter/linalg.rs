//! Small numerical guards shared by the filter: symmetrizing, clamping eigenvalues, flooring and
//! capping variances. Everything here keeps a covariance symmetric positive (semi-)definite.

use nalgebra::{Matrix2, Matrix3, SMatrix, SymmetricEigen};

/// `(M + Mᵀ) / 2`: exactly symmetric (IEEE addition is commutative).
pub(crate) fn symmetrize<const D: usize>(m: &SMatrix<f64, D, D>) -> SMatrix<f64, D, D> {
    (m + m.transpose()) * 0.5
}

/// True when every entry is finite.
pub(crate) fn all_finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// Symmetrizes `m` and raises every eigenvalue below `floor` to `floor`
/// (`M = V Λ Vᵀ → V max(Λ, floor) Vᵀ`). A matrix already above the floor is returned symmetrized but
/// otherwise bit-for-bit unchanged.
pub(crate) fn clamp_eigenvalues3(m: &Matrix3<f64>, floor: f64) -> Matrix3<f64> {
    let m = symmetrize(m);
    let eig = SymmetricEigen::new(m);
    if eig.eigenvalues.iter().all(|&l| l >= floor) {
        return m;
    }
    let lambda = eig.eigenvalues.map(|l| l.max(floor));
    let v = eig.eigenvectors;
    symmetrize(&(v * Matrix3::from_diagonal(&lambda) * v.transpose()))
}

/// [`clamp_eigenvalues3`] for 2×2 matrices.
pub(crate) fn clamp_eigenvalues2(m: &Matrix2<f64>, floor: f64) -> Matrix2<f64> {
    let m = symmetrize(m);
    let eig = SymmetricEigen::new(m);
    if eig.eigenvalues.iter().all(|&l| l >= floor) {
        return m;
    }
    let lambda = eig.eigenvalues.map(|l| l.max(floor));
    let v = eig.eigenvectors;
    symmetrize(&(v * Matrix2::from_diagonal(&lambda) * v.transpose()))
}

/// Floors and caps the diagonal of a symmetric PSD matrix while keeping it PSD:
/// a variance below `floor[i]` is raised by adding to the diagonal (adding a PSD matrix), a variance
/// above `cap[i]` is lowered by scaling row and column i by `sqrt(cap[i] / m[i][i])`
/// (a congruence `D M D`, which keeps the correlations).
pub(crate) fn floor_and_cap_diagonal<const D: usize>(
    m: &SMatrix<f64, D, D>,
    floor: &[f64; D],
    cap: &[f64; D],
) -> SMatrix<f64, D, D> {
    let mut out = *m;
    for i in 0..D {
        if out[(i, i)] < floor[i] {
            out[(i, i)] = floor[i];
        }
    }
    for i in 0..D {
        if out[(i, i)] > cap[i] {
            let scale = (cap[i] / out[(i, i)]).sqrt();
            for j in 0..D {
                out[(i, j)] *= scale;
                out[(j, i)] *= scale;
            }
            // The diagonal was scaled twice (scale² · m_ii = cap); make it exact.
            out[(i, i)] = cap[i];
        }
    }
    symmetrize(&out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamp_raises_negative_eigenvalue_and_keeps_eigenvectors() {
        // eigenvalues of [[1, 2], [2, 1]] are 3 (along (1,1)/√2) and −1 (along (1,−1)/√2)
        let m = Matrix2::new(1.0, 2.0, 2.0, 1.0);
        let c = clamp_eigenvalues2(&m, 0.0);
        // 3 · (1,1)(1,1)ᵀ/2 = [[1.5, 1.5], [1.5, 1.5]]
        for v in c.iter() {
            assert!((v - 1.5).abs() < 1e-12, "{c}");
        }
    }

    #[test]
    fn clamp_leaves_positive_definite_matrix_unchanged() {
        let m = Matrix3::new(2.0, 0.1, 0.0, 0.1, 3.0, 0.2, 0.0, 0.2, 1.0);
        assert_eq!(clamp_eigenvalues3(&m, 1e-9), m);
    }

    #[test]
    fn floor_and_cap_diagonal_keeps_correlation() {
        // PSD input: det = 100 · 0.01 − 0.25 > 0
        let m = Matrix2::new(100.0, 0.5, 0.5, 0.01);
        let c = floor_and_cap_diagonal(&m, &[1e-6, 0.02], &[4.0, 10.0]);
        assert_eq!(c[(0, 0)], 4.0);
        assert_eq!(c[(1, 1)], 0.02);
        // row/column 0 scaled by sqrt(4/100) = 0.2
        assert!((c[(0, 1)] - 0.1).abs() < 1e-12);
        assert_eq!(c[(0, 1)], c[(1, 0)]);
    }
}
