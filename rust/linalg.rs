//! The few small dense routines the kernels need, on row-major slices, generic over
//! [`Real`] (so the double-double precision mode can run them) and allocation-free.
//! nalgebra provides these for its own scalar types (and the Schur and KKT methods use it);
//! these exist because the reflection kernel must also run on double-double and must not
//! allocate per impact.

use crate::real::Real;

/// Euclidean norm without overflow or harmful underflow: the plain sum of squares when it
/// is safely in range, else the entries scaled by a power of two first (exact).
#[inline]
pub fn norm2<T: Real>(x: &[T]) -> T {
    let mut mx = T::ZERO;
    let mut s = T::ZERO;
    for &xi in x {
        mx = mx.max(xi.abs());
        s += xi * xi;
    }
    let lo = T::ONE.ldexp(-T::MAX_EXP / 2);
    let hi = T::ONE.ldexp(T::MAX_EXP / 2);
    if mx == T::ZERO || (mx > lo && mx < hi && s.is_finite()) {
        return s.sqrt();
    }
    let e = mx.exponent();
    let mut s = T::ZERO;
    for &xi in x {
        let y = xi.ldexp(-e);
        s += y * y;
    }
    s.sqrt().ldexp(e)
}

/// `true` when `a` (m × m) is symmetric to `tol` relative to its largest entry.
pub fn is_symmetric<T: Real>(a: &[T], m: usize, tol: T) -> bool {
    let mut mx = T::ZERO;
    for &x in a {
        mx = mx.max(x.abs());
    }
    let lim = tol * mx;
    for i in 0..m {
        for j in 0..i {
            if (a[i * m + j] - a[j * m + i]).abs() > lim {
                return false;
            }
        }
    }
    true
}

/// In-place Cholesky `A = L Lᵀ` of the lower triangle of `a` (m × m, row-major); the strict
/// upper triangle is left alone. `false` when a pivot is not positive relative to its
/// diagonal entry (`d_j ≤ tol · A_jj`): the matrix is not positive definite to working
/// precision.
pub fn cholesky<T: Real>(a: &mut [T], m: usize, tol: T) -> bool {
    for j in 0..m {
        let ajj = a[j * m + j];
        let d = ajj - crate::real::dot(&a[j * m..j * m + j], &a[j * m..j * m + j]);
        if !(d > tol * ajj) || !(ajj > T::ZERO) {
            return false;
        }
        let d = d.sqrt();
        a[j * m + j] = d;
        let dinv = T::ONE / d;
        for i in j + 1..m {
            let (upper, lower) = a.split_at(i * m);
            let s = lower[j] - crate::real::dot(&lower[..j], &upper[j * m..j * m + j]);
            a[i * m + j] = s * dinv;
        }
    }
    true
}

/// Solve `L x = b` in place (`L` lower, row-major, from [`cholesky`]; `dinv` the
/// reciprocals of its diagonal, so that no division sits on the dependency chain).
#[inline]
pub fn solve_lower<T: Real>(l: &[T], dinv: &[T], m: usize, x: &mut [T]) {
    for i in 0..m {
        let s = x[i] - crate::real::dot(&l[i * m..i * m + i], &x[..i]);
        x[i] = s * dinv[i];
    }
}

/// Solve `Lᵀ x = b` in place.
#[inline]
pub fn solve_lower_t<T: Real>(l: &[T], dinv: &[T], m: usize, x: &mut [T]) {
    for i in (0..m).rev() {
        let mut s = x[i];
        for p in i + 1..m {
            s -= l[p * m + i] * x[p];
        }
        x[i] = s * dinv[i];
    }
}

/// The reciprocals of the diagonal of `l` (m × m).
#[inline]
pub fn inv_diag<T: Real>(l: &[T], m: usize, dinv: &mut [T]) {
    for i in 0..m {
        dinv[i] = T::ONE / l[i * m + i];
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
        // A = [[4, 2], [2, 3]]
        let mut a = [4.0f64, 2.0, 2.0, 3.0];
        assert!(cholesky(&mut a, 2, 1e-14));
        let mut x = [2.0, 5.0];
        let mut dinv = [0.0; 2];
        inv_diag(&a, 2, &mut dinv);
        solve_lower(&a, &dinv, 2, &mut x);
        solve_lower_t(&a, &dinv, 2, &mut x);
        // A x = [2, 5] -> x = [-0.5, 2]
        assert!((x[0] + 0.5).abs() < 1e-15 && (x[1] - 2.0).abs() < 1e-15);
        let mut bad = [1.0f64, 2.0, 2.0, 1.0];
        assert!(!cholesky(&mut bad, 2, 1e-14));
    }
}
