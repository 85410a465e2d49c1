//! The few small dense routines the kernels need, generic over [`Real`] (so the
//! double-double precision mode can run them) and allocation-free. The Cholesky factor is
//! kept column by column (column-major): then the inner loops of the factorisation, the
//! solves and the products run over contiguous memory in independent steps, which the
//! compiler turns into vector instructions for `f32`/`f64`.
//! nalgebra provides these for its own scalar types (and the Schur and KKT methods use it);
//! these exist because the reflection kernel must also run on double-double and must not
//! allocate per impact.

use crate::scalar::real::{dot, Real};

/// `max |xᵢ|` (0 for an empty slice; NaN entries are passed over), in eight interleaved
/// lanes so that it vectorises; the maximum is exact, so the lanes change no bit.
#[inline]
pub fn max_abs<T: Real>(x: &[T]) -> T {
    const LANES: usize = 8;
    let mut mx = [T::ZERO; LANES];
    let mut c = x.chunks_exact(LANES);
    for y in &mut c {
        for l in 0..LANES {
            let a = y[l].abs();
            if a > mx[l] {
                mx[l] = a;
            }
        }
    }
    for &y in c.remainder() {
        let a = y.abs();
        if a > mx[0] {
            mx[0] = a;
        }
    }
    mx.iter().fold(T::ZERO, |a, &b| a.max(b))
}

/// Euclidean norm without overflow or harmful underflow: the plain sum of squares when it
/// is safely in range (then no square can have overflowed, and those that underflowed are
/// far below its last bit), else the entries scaled by a power of two first (exact).
#[inline]
pub fn norm2<T: Real>(x: &[T]) -> T {
    let s = dot(x, x);
    let lo = T::ONE.ldexp(-T::MAX_EXP / 2);
    let hi = T::ONE.ldexp(T::MAX_EXP / 2);
    if s > lo && s < hi {
        return s.sqrt();
    }
    let mx = max_abs(x);
    if mx == T::ZERO {
        return T::ZERO;
    }
    let e = mx.exponent();
    let mut s = T::ZERO;
    for &xi in x {
        let y = xi.ldexp(-e);
        s += y * y;
    }
    s.sqrt().ldexp(e)
}

/// The lower triangle of `a` (m × m, row-major) into `l` column by column (column `j`,
/// rows `j..m`, at `l[j*ld + j..j*ld + m]`; the rest of `l` is left alone), the form
/// [`cholesky`] factors in place. `false` unless `a` is symmetric to `tol` relative to its
/// largest entry. One pass: row `j` of `a` is the mirror of column `j`.
pub fn lower_columns<T: Real>(a: &[T], m: usize, tol: T, l: &mut [T], ld: usize) -> bool {
    let lim = tol * max_abs(a);
    let mut symmetric = true;
    for j in 0..m {
        let mirror = &a[j * m + j..(j + 1) * m];
        let col = &mut l[j * ld + j..j * ld + m];
        let rows = a[j * m..].chunks_exact(m);
        for ((c, &y), row) in col.iter_mut().zip(mirror).zip(rows) {
            let x = row[j];
            *c = x;
            symmetric &= !((x - y).abs() > lim);
        }
    }
    symmetric
}

/// In-place Cholesky `A = L Lᵀ` of the lower triangle stored column by column in `l`
/// (column `j` at `l[j*ld..]`, see [`lower_columns`]); entries above the diagonal are left
/// alone. The columns may go on below row `m` (`ld > m`): rows `B` bordering `A` there
/// become `B L⁻ᵀ`, i.e. `L⁻¹Bᵀ` is solved with the factorisation, in its vectorised loops.
/// Left-looking: column `j` is reduced by the `j` finished columns, eight rows at a time
/// held in registers across them, the even and the odd columns summed apart (two chains of
/// additions, half as long: `(a_ij − L_j0 L_i0 − L_j2 L_i2 − …) − (L_j1 L_i1 + …)`), then
/// scaled. `None` when a pivot is not positive relative to its diagonal entry
/// (`d_j ≤ tol · A_jj`): the matrix is not positive definite to working precision. Else
/// `max_j A_jj / d_j` (at least 1): `(max L̃_jj / min L̃_jj)²` for the factor `L̃` of
/// `D^-½ A D^-½` (`D` the diagonal of `A`), an estimate of the condition of `A` scaled to
/// unit diagonal, the one that bounds the factorisation's errors (van der Sluis): a
/// diagonal `A`, however its entries differ, gives exactly 1.
pub fn cholesky<T: Real>(l: &mut [T], m: usize, ld: usize, tol: T) -> Option<T> {
    let mut scaled_cond = T::ONE;
    for j in 0..m {
        let (done, rest) = l.split_at_mut(j * ld);
        let col = &mut rest[j..ld];
        let ajj = col[0];
        // Eight rows at a time, then four, then one (the same arithmetic for every row).
        let mut r = j;
        let mut eights = col.chunks_exact_mut(8);
        for c in &mut eights {
            reduce_rows::<T, 8>(c, done, ld, j, r);
            r += 8;
        }
        let mut fours = eights.into_remainder().chunks_exact_mut(4);
        for c in &mut fours {
            reduce_rows::<T, 4>(c, done, ld, j, r);
            r += 4;
        }
        for c in fours.into_remainder().chunks_exact_mut(1) {
            reduce_rows::<T, 1>(c, done, ld, j, r);
            r += 1;
        }
        let d = col[0];
        if !(d > tol * ajj) || !(ajj > T::ZERO) {
            return None;
        }
        scaled_cond = scaled_cond.max(ajj / d);
        let d = d.sqrt();
        col[0] = d;
        let dinv = T::ONE / d;
        for c in col[1..].iter_mut() {
            *c *= dinv;
        }
    }
    Some(scaled_cond)
}

/// Rows `r..r+R` of column `j` (`c`, held in registers) less the finished columns' share
/// (`done`, columns of `ld`): `(c − Σ_even L_jp L_rp) − Σ_odd L_jp L_rp`.
#[inline(always)]
fn reduce_rows<T: Real, const R: usize>(c: &mut [T], done: &[T], ld: usize, j: usize, r: usize) {
    let mut even = [T::ZERO; R];
    even.copy_from_slice(&c[..R]);
    let mut odd = [T::ZERO; R];
    let mut pairs = done.chunks_exact(2 * ld);
    for lpq in &mut pairs {
        let (lp, lq) = lpq.split_at(ld);
        let (f, x) = (lp[j], &lp[r..r + R]);
        let (g, y) = (lq[j], &lq[r..r + R]);
        for t in 0..R {
            even[t] -= f * x[t];
            odd[t] += g * y[t];
        }
    }
    for lp in pairs.remainder().chunks_exact(ld) {
        let (f, x) = (lp[j], &lp[r..r + R]);
        for t in 0..R {
            even[t] -= f * x[t];
        }
    }
    for t in 0..R {
        c[t] = even[t] - odd[t];
    }
}

/// Solve `Lᵀ x = b` in place, row by row from the bottom, each solved entry removed from
/// the rest at once (`L[p, ..p]`, a row of `L`: strided, but the steps are independent,
/// where the dot-product form would chain `m` reductions).
#[inline]
pub fn solve_lower_t<T: Real>(l: &[T], ld: usize, dinv: &[T], m: usize, x: &mut [T]) {
    for p in (0..m).rev() {
        let xp = x[p] * dinv[p];
        x[p] = xp;
        for (i, xi) in x[..p].iter_mut().enumerate() {
            *xi -= xp * l[i * ld + p];
        }
    }
}

/// `y ← L x`, column by column.
#[inline]
pub fn mul_lower<T: Real>(l: &[T], ld: usize, m: usize, x: &[T], y: &mut [T]) {
    y.fill(T::ZERO);
    for p in 0..m {
        let xp = x[p];
        for (yi, &li) in y[p..m].iter_mut().zip(&l[p * ld + p..p * ld + m]) {
            *yi += li * xp;
        }
    }
}

/// The reciprocals of the diagonal of `l` (m columns of `ld`).
#[inline]
pub fn inv_diag<T: Real>(l: &[T], ld: usize, m: usize, dinv: &mut [T]) {
    for i in 0..m {
        dinv[i] = T::ONE / l[i * ld + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn norm2_does_not_overflow() {
        let x = [3e300f64, 4e300];
        assert!((norm2(&x) / 5e300 - 1.0).abs() < 1e-15);
        let y = [3e-310f64, 4e-310];
        assert!((norm2(&y) / 5e-310 - 1.0).abs() < 1e-10);
        assert_eq!(norm2::<f64>(&[0.0, 0.0]), 0.0);
    }

    #[test]
    fn cholesky_solves() {
        // A = [[4, 2], [2, 3]] bordered by b = [2, 5]: L⁻¹b comes out in the last row.
        let a = [4.0f64, 2.0, 2.0, 3.0];
        let mut l = [0.0; 6];
        assert!(lower_columns(&a, 2, 1e-14, &mut l, 3));
        l[2] = 2.0;
        l[5] = 5.0;
        // A_11 / d_1 = 1, A_22 / d_2 = 3 / (3 − 1).
        assert_eq!(cholesky(&mut l, 2, 3, 1e-14), Some(1.5));
        let mut dinv = [0.0; 2];
        inv_diag(&l, 3, 2, &mut dinv);
        let mut x = [l[2], l[5]];
        solve_lower_t(&l, 3, &dinv, 2, &mut x);
        // A x = [2, 5] -> x = [-0.5, 2]
        assert!((x[0] + 0.5).abs() < 1e-15 && (x[1] - 2.0).abs() < 1e-15);
        let mut y = [0.0; 2];
        mul_lower(&l, 3, 2, &[l[2], l[5]], &mut y);
        // L (L⁻¹b) = b
        assert!((y[0] - 2.0).abs() < 1e-15 && (y[1] - 5.0).abs() < 1e-15);
        let mut bad = [1.0f64, 2.0, 2.0, 1.0];
        assert_eq!(cholesky(&mut bad, 2, 2, 1e-14), None);
        assert!(!lower_columns(&[1.0f64, 2.0, 2.1, 1.0], 2, 1e-8, &mut l, 3));
    }

    /// The condition estimate is that of `A` scaled to unit diagonal: 1 for any diagonal
    /// `A`, and unchanged by a diagonal scaling `D A D`.
    #[test]
    fn cholesky_condition_ignores_diagonal_scaling() {
        let factor = |a: &[f64], m: usize| {
            let mut l = vec![0.0; m * m];
            assert!(lower_columns(a, m, 1e-14, &mut l, m));
            cholesky(&mut l, m, m, 1e-14)
        };
        assert_eq!(
            factor(&[1.0, 0.0, 0.0, 0.0, 1e9, 0.0, 0.0, 0.0, 3e-9], 3),
            Some(1.0)
        );
        let c = 0.9;
        let plain = factor(&[1.0, c, c, 1.0], 2).unwrap();
        assert!((plain - 1.0 / (1.0 - c * c)).abs() < 1e-14 * plain);
        // D = diag(2^20, 2^-20): the same pivots relative to the diagonal, bit for bit.
        let (s, t) = (2f64.powi(20), 2f64.powi(-20));
        assert_eq!(
            factor(&[s * s, c * s * t, c * s * t, t * t], 2),
            Some(plain)
        );
    }
}
