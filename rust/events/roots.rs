//! Event times: where a constraint's value along a flight, a polynomial of degree ≤ 4 in
//! the time since the flight began, first crosses zero from above — the moment the point
//! would leave its allowed region. A root where the value rises through zero (the point
//! coming back from a hair outside, as rounding leaves it right after an impact) is not an
//! event, so the impact just resolved is never found again, whatever tiny root rounding
//! puts near zero; and the direction is read from the polynomial's shape, not from a
//! tolerance on the time.

use crate::scalar::real::Real;

/// `φ(τ) = c[0] + c[1] τ + … + c[4] τ⁴`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Poly {
    pub c: [f64; 5],
}

impl Poly {
    /// The polynomial's degree, leading zeros dropped (0 for a constant).
    #[inline(always)]
    pub fn degree(&self) -> usize {
        (1..5).rev().find(|&d| self.c[d] != 0.0).unwrap_or(0)
    }

    /// `φ(τ)`, by Horner's rule.
    #[inline(always)]
    pub fn at(&self, t: f64) -> f64 {
        let c = &self.c;
        c[4].mul_add(t, c[3])
            .mul_add(t, c[2])
            .mul_add(t, c[1])
            .mul_add(t, c[0])
    }

    fn derivative(&self) -> Poly {
        let c = &self.c;
        Poly {
            c: [c[1], 2.0 * c[2], 3.0 * c[3], 4.0 * c[4], 0.0],
        }
    }

    /// The first `τ > 0` at which `φ` crosses zero from above: `φ > 0` just before, `φ ≤ 0`
    /// just after (a tangency that stays above zero is not a crossing). `None` if it never
    /// does.
    #[inline(always)]
    pub fn first_entry(&self) -> Option<f64> {
        self.entries()[0]
    }

    /// Every such crossing, ascending (a polynomial of degree ≤ 4 has at most two).
    #[inline(always)]
    pub fn entries(&self) -> [Option<f64>; 2] {
        let c = &self.c;
        match self.degree() {
            0 => [None; 2],
            1 => [(c[1] < 0.0 && c[0] > 0.0).then(|| c[0] / -c[1]), None],
            2 => [quadratic_entry(c[0], c[1], c[2]), None],
            _ => self.entries_by_isolation(),
        }
    }

    /// Degree 3 or 4: the critical points (the derivative's real roots) cut `(0, ∞)` into
    /// intervals on which `φ` is monotone; on each one where it falls from above zero to
    /// zero or below lies a crossing, found by bisection to the last bit.
    fn entries_by_isolation(&self) -> [Option<f64>; 2] {
        let mut cuts = [0.0; 5];
        let mut len = 1;
        for r in real_roots(&self.derivative()).into_iter().flatten() {
            if r > 0.0 {
                cuts[len] = r;
                len += 1;
            }
        }
        cuts[len] = self.cauchy_bound();
        len += 1;
        let cuts = &mut cuts[..len];
        cuts.sort_by(f64::total_cmp);
        let mut out = [None; 2];
        let mut n = 0;
        for w in cuts.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b > a && self.at(a) > 0.0 && self.at(b) <= 0.0 && n < 2 {
                out[n] = Some(bisect(self, a, b));
                n += 1;
            }
        }
        out
    }

    /// Every real root is at most this far from zero (Cauchy's bound).
    fn cauchy_bound(&self) -> f64 {
        let d = self.degree();
        let lead = self.c[d].abs();
        1.0 + self.c[..d]
            .iter()
            .map(|x| x.abs() / lead)
            .fold(0.0, f64::max)
    }
}

/// The root of a monotone `p` in `[a, b]` with `p(a) > 0 ≥ p(b)`: the smallest float
/// where `p ≤ 0`, to the last bit.
fn bisect(p: &Poly, mut a: f64, mut b: f64) -> f64 {
    // Enough halvings to cross the whole exponent range; adjacent floats end it sooner.
    for _ in 0..2200 {
        let mid = 0.5 * a + 0.5 * b;
        if mid <= a || mid >= b {
            break;
        }
        if p.at(mid) > 0.0 {
            a = mid;
        } else {
            b = mid;
        }
    }
    b
}

/// The first downward crossing of `c0 + c1 τ + c2 τ²` (`c2 ≠ 0`) in `τ > 0`. The roots by
/// the stable formula (the one of larger magnitude first, the other as `c0 / (c2 r)`): no
/// cancellation, so the root near zero after an impact is accurate and classified right.
/// A convex `φ` falls through zero at its smaller root, a concave one at its larger.
#[inline(always)]
fn quadratic_entry(c0: f64, c1: f64, c2: f64) -> Option<f64> {
    let (lo, hi) = quadratic_roots(c0, c1, c2)?;
    if lo == hi {
        return None; // a tangency
    }
    let down = if c2 > 0.0 { lo } else { hi };
    (down > 0.0).then_some(down)
}

/// The real roots of `c0 + c1 τ + c2 τ²` (`c2 ≠ 0`), ascending; `None` if there are none.
#[inline(always)]
fn quadratic_roots(c0: f64, c1: f64, c2: f64) -> Option<(f64, f64)> {
    // c1² − 4 c2 c0 without overflow for any coefficients the flights produce: scale by
    // the largest magnitude (an exact power of two).
    let big = c0.abs().max(c1.abs()).max(c2.abs());
    let s = if (1e-100..=1e100).contains(&big) {
        1.0 // no product of two of them can over- or underflow
    } else if big > 0.0 && big.is_finite() {
        <f64 as Real>::pow2(-Real::exponent(big))
    } else {
        1.0
    };
    let (a0, a1, a2) = (c0 * s, c1 * s, c2 * s);
    let disc = a1 * a1 - 4.0 * a2 * a0;
    if !(disc >= 0.0) {
        return None;
    }
    let q = -0.5 * (a1 + disc.sqrt().copysign(a1));
    if q == 0.0 {
        // a1 = 0 and a0·a2 = 0: a double root at zero.
        return Some((0.0, 0.0));
    }
    let (r1, r2) = (q / a2, a0 / q);
    Some(if r1 <= r2 { (r1, r2) } else { (r2, r1) })
}

/// Every real root of a polynomial of degree ≤ 3, ascending (`None` in the unused places).
fn real_roots(p: &Poly) -> [Option<f64>; 3] {
    let c = &p.c;
    let mut out = [None; 3];
    match p.degree() {
        0 => {}
        1 => out[0] = Some(-c[0] / c[1]),
        2 => {
            if let Some((a, b)) = quadratic_roots(c[0], c[1], c[2]) {
                out[0] = Some(a);
                out[1] = Some(b);
            }
        }
        _ => {
            // A cubic: monotone between its critical points; each sign change holds a root.
            let bound = p.cauchy_bound();
            let mut cuts = [-bound, 0.0, 0.0, bound];
            let mut len = 1;
            for r in real_roots(&p.derivative()).into_iter().flatten() {
                cuts[len] = r.clamp(-bound, bound);
                len += 1;
            }
            cuts[len] = bound;
            len += 1;
            let cuts = &mut cuts[..len];
            cuts.sort_by(f64::total_cmp);
            let mut n = 0;
            let windows = cuts.len() - 1;
            for (i, w) in cuts.windows(2).enumerate() {
                let (a, b) = (w[0], w[1]);
                let (fa, fb) = (p.at(a), p.at(b));
                if fa == 0.0 && (n == 0 || out[n - 1] != Some(a)) {
                    out[n] = Some(a);
                    n += 1;
                } else if fa != 0.0 && fb != 0.0 && (fa > 0.0) != (fb > 0.0) {
                    let r = if fa > 0.0 {
                        bisect(p, a, b)
                    } else {
                        bisect(&Poly { c: p.c.map(|x| -x) }, a, b)
                    };
                    out[n] = Some(r);
                    n += 1;
                }
                if n < 3 && i + 1 == windows && fb == 0.0 {
                    out[n] = Some(b);
                    n += 1;
                }
                if n == 3 {
                    break;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poly(c: &[f64]) -> Poly {
        let mut p = Poly::default();
        p.c[..c.len()].copy_from_slice(c);
        p
    }

    #[test]
    fn lines_and_quadratics() {
        assert_eq!(poly(&[2.0, -1.0]).first_entry(), Some(2.0));
        assert_eq!(poly(&[2.0, 1.0]).first_entry(), None);
        assert_eq!(poly(&[-1e-17, -1.0]).first_entry(), None); // outside already
                                                               // Inside a unit circle from the centre, speed 1: out at τ = 1.
        assert_eq!(poly(&[1.0, 0.0, -1.0]).first_entry(), Some(1.0));
        // Just reflected off the circle, a hair outside: the root near zero rises.
        let p = poly(&[-1e-17, 1.0, -1.0]);
        let t = p.first_entry().unwrap();
        assert!((t - 1.0).abs() < 1e-15, "{t}");
        // Outside a disk, approaching: the smaller root.
        assert_eq!(poly(&[3.0, -4.0, 1.0]).first_entry(), Some(1.0));
        // Outside a disk, moving away from a hair inside: no event.
        assert_eq!(poly(&[-1e-17, 1.0, 1.0]).first_entry(), None);
        // A grazing miss.
        assert_eq!(poly(&[1.0, -2.0, 2.0]).first_entry(), None);
    }

    fn near(t: Option<f64>, want: f64) -> bool {
        t.is_some_and(|t| (t - want).abs() <= 4.0 * f64::EPSILON * want)
    }

    #[test]
    fn quartics_by_isolation() {
        // (τ − 1)(τ − 2)(τ − 3)(τ − 4) = τ⁴ − 10τ³ + 35τ² − 50τ + 24: falls through zero at 1.
        let p = poly(&[24.0, -50.0, 35.0, -10.0, 1.0]);
        assert!(near(p.first_entry(), 1.0), "{:?}", p.first_entry());
        // Negated: positive on (1, 2), falls at 2.
        let n = poly(&[-24.0, 50.0, -35.0, 10.0, -1.0]);
        assert!(near(n.first_entry(), 2.0), "{:?}", n.first_entry());
        // A quartic above zero for every τ.
        assert_eq!(poly(&[1.0, 0.0, 0.0, 0.0, 1.0]).first_entry(), None);
        // (τ − 0.5)(τ² + 1) rises through its one root: no entry; negated, it falls there.
        let c = poly(&[-0.5, 1.0, -0.5, 1.0]);
        assert_eq!(c.first_entry(), None);
        let c = poly(&[0.5, -1.0, 0.5, -1.0]);
        assert!(near(c.first_entry(), 0.5), "{:?}", c.first_entry());
    }
}
