//! Small dense kernels on symmetric 5×5 matrices stored packed (upper triangle, row by row, padded
//! to 16 entries) for the planner's inner loops. They allocate nothing.

use crate::model::PARAMS;

/// Packed symmetric 5×5 matrix: 15 entries of the upper triangle and one zero pad.
pub type Packed = [f64; 16];

/// Packed index of (a, b), a ≤ b or not.
pub const fn idx(a: usize, b: usize) -> usize {
    let (a, b) = if a <= b { (a, b) } else { (b, a) };
    // rows 0..a hold 5 + 4 + … entries
    a * PARAMS - a * (a.saturating_sub(1)) / 2 + (b - a)
}

/// Packed indices of the diagonal.
pub const DIAG: [usize; PARAMS] = [idx(0, 0), idx(1, 1), idx(2, 2), idx(3, 3), idx(4, 4)];

/// Row/column of each packed entry.
pub const UNPACK: [(usize, usize); 15] = {
    let mut t = [(0, 0); 15];
    let mut a = 0;
    while a < PARAMS {
        let mut b = a;
        while b < PARAMS {
            t[idx(a, b)] = (a, b);
            b += 1;
        }
        a += 1;
    }
    t
};

/// Pack a symmetric matrix given as rows.
pub fn pack(m: &[[f64; PARAMS]; PARAMS]) -> Packed {
    let mut p = [0.0; 16];
    for (k, &(a, b)) in UNPACK.iter().enumerate() {
        p[k] = m[a][b];
    }
    p
}

/// Unpack into a full symmetric matrix.
pub fn unpack(p: &Packed) -> [[f64; PARAMS]; PARAMS] {
    let mut m = [[0.0; PARAMS]; PARAMS];
    for (k, &(a, b)) in UNPACK.iter().enumerate() {
        m[a][b] = p[k];
        m[b][a] = p[k];
    }
    m
}

/// Packed outer product h hᵀ.
pub fn outer(h: &[f64; PARAMS]) -> Packed {
    let mut p = [0.0; 16];
    for (k, &(a, b)) in UNPACK.iter().enumerate() {
        p[k] = h[a] * h[b];
    }
    p
}

/// `acc += w · p`, entry by entry.
#[inline]
pub fn add_scaled(acc: &mut Packed, p: &Packed, w: f64) {
    for k in 0..16 {
        acc[k] += w * p[k];
    }
}

/// Σ_k a_k b_k over the 16 packed slots.
#[inline]
pub fn dot(a: &Packed, b: &Packed) -> f64 {
    // Four independent partial sums let the compiler keep one vector register per lane group.
    let mut s = [0.0; 4];
    for k in 0..4 {
        s[0] += a[k] * b[k];
        s[1] += a[k + 4] * b[k + 4];
        s[2] += a[k + 8] * b[k + 8];
        s[3] += a[k + 12] * b[k + 12];
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// Relative pivot below which a matrix counts as singular: a pivot is the part of a diagonal
/// entry not explained by the earlier rows, so a pivot under this fraction of its entry means a
/// parameter is a linear combination of the others to within rounding.
pub const PIVOT_TOLERANCE: f64 = 1e-9;

/// Cholesky factor L (lower, row-major) of the packed matrix `s + shift · I`; `None` unless
/// positive definite (every pivot above [`PIVOT_TOLERANCE`] times its diagonal entry).
#[inline]
pub fn cholesky(s: &Packed, shift: f64) -> Option<[[f64; PARAMS]; PARAMS]> {
    let mut l = [[0.0; PARAMS]; PARAMS];
    for i in 0..PARAMS {
        for j in 0..=i {
            let mut v = s[idx(j, i)];
            if i == j {
                v += shift;
            }
            for k in 0..j {
                v -= l[i][k] * l[j][k];
            }
            if i == j {
                if v <= PIVOT_TOLERANCE * (s[idx(i, i)] + shift) || !v.is_finite() {
                    return None;
                }
                l[i][i] = v.sqrt();
            } else {
                l[i][j] = v / l[j][j];
            }
        }
    }
    Some(l)
}

/// Inverse of a lower-triangular factor.
#[inline]
pub fn invert_lower(l: &[[f64; PARAMS]; PARAMS]) -> [[f64; PARAMS]; PARAMS] {
    let mut x = [[0.0; PARAMS]; PARAMS];
    for j in 0..PARAMS {
        x[j][j] = 1.0 / l[j][j];
        for i in j + 1..PARAMS {
            let mut v = 0.0;
            for k in j..i {
                v -= l[i][k] * x[k][j];
            }
            x[i][j] = v / l[i][i];
        }
    }
    x
}

/// tr((s + shift·I)⁻¹) = ‖L⁻¹‖²_F, `None` unless positive definite.
#[inline]
pub fn trace_inverse(s: &Packed, shift: f64) -> Option<f64> {
    let l = cholesky(s, shift)?;
    let x = invert_lower(&l);
    let mut t = 0.0;
    for (i, row) in x.iter().enumerate() {
        for v in &row[..=i] {
            t += v * v;
        }
    }
    Some(t)
}

/// log det(s + shift·I), `None` unless positive definite.
#[inline]
pub fn log_det(s: &Packed, shift: f64) -> Option<f64> {
    let l = cholesky(s, shift)?;
    Some(2.0 * (0..PARAMS).map(|i| l[i][i].ln()).sum::<f64>())
}

/// Full inverse B = L⁻ᵀ L⁻¹ (packed) of a positive definite packed matrix, `None` otherwise.
#[inline]
pub fn inverse(s: &Packed) -> Option<Packed> {
    let l = cholesky(s, 0.0)?;
    let x = invert_lower(&l);
    let mut b = [0.0; 16];
    for (k, &(a, c)) in UNPACK.iter().enumerate() {
        // (Xᵀ X)_ac = Σ_i X_ia X_ic over i ≥ max(a, c)
        let mut v = 0.0;
        for row in x.iter().skip(a.max(c)) {
            v += row[a] * row[c];
        }
        b[k] = v;
    }
    Some(b)
}

/// Square of a packed symmetric matrix.
#[inline]
pub fn square(b: &Packed) -> Packed {
    let m = unpack(b);
    let mut out = [0.0; 16];
    for (k, &(a, c)) in UNPACK.iter().enumerate() {
        let mut v = 0.0;
        for i in 0..PARAMS {
            v += m[a][i] * m[i][c];
        }
        out[k] = v;
    }
    out
}

/// Double the off-diagonal entries so that `dot(doubled(B), outer(h)) = hᵀ B h`.
#[inline]
pub fn doubled(b: &Packed) -> Packed {
    let mut d = *b;
    for (k, &(a, c)) in UNPACK.iter().enumerate() {
        if a != c {
            d[k] *= 2.0;
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix5;

    fn spd() -> [[f64; PARAMS]; PARAMS] {
        let a = Matrix5::from_fn(|i, j| {
            ((i * 7 + j * 3) % 5) as f64 - 1.5 + if i == j { 0.3 } else { 0.0 }
        });
        let s = a * a.transpose() + Matrix5::identity() * 0.5;
        let mut m = [[0.0; PARAMS]; PARAMS];
        for i in 0..PARAMS {
            for j in 0..PARAMS {
                m[i][j] = s[(i, j)];
            }
        }
        m
    }

    #[test]
    fn packing_round_trips_and_indices_are_distinct() {
        let mut seen = [false; 15];
        for &(a, b) in &UNPACK {
            assert!(!seen[idx(a, b)]);
            seen[idx(a, b)] = true;
        }
        let m = spd();
        assert_eq!(unpack(&pack(&m)), m);
    }

    #[test]
    fn inverse_and_trace_agree_with_nalgebra() {
        let m = spd();
        let n = Matrix5::from_fn(|i, j| m[i][j]);
        let inv = n.try_inverse().expect("invertible");
        let b = unpack(&inverse(&pack(&m)).expect("spd"));
        for i in 0..PARAMS {
            for j in 0..PARAMS {
                assert!((b[i][j] - inv[(i, j)]).abs() < 1e-10 * (1.0 + inv[(i, j)].abs()));
            }
        }
        let shifted = (n + Matrix5::identity() * 2.0)
            .try_inverse()
            .expect("invertible")
            .trace();
        let t = trace_inverse(&pack(&m), 2.0).expect("spd");
        assert!((t - shifted).abs() < 1e-12 * shifted);
        let ld = n.determinant().ln();
        assert!((log_det(&pack(&m), 0.0).expect("spd") - ld).abs() < 1e-10);
        let h = [0.3, 1.0, -0.2, 0.05, 0.7];
        let hv = nalgebra::Vector5::from_column_slice(&h);
        let quad = (hv.transpose() * inv * hv)[(0, 0)];
        assert!(
            (dot(
                &doubled(&pack(&unpack(&inverse(&pack(&m)).expect("spd")))),
                &outer(&h)
            ) - quad)
                .abs()
                < 1e-10
        );
        let sq = unpack(&square(&pack(&m)));
        let nsq = n * n;
        for i in 0..PARAMS {
            for j in 0..PARAMS {
                assert!((sq[i][j] - nsq[(i, j)]).abs() < 1e-9 * (1.0 + nsq[(i, j)].abs()));
            }
        }
    }
}
