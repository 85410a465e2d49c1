//! Every per-impact status code, for every method: a spoiled impact in a batch is flagged
//! and the others keep the bits they have alone; the admissibility tolerance option.

use carom::{solve, Method, Options, Precision, Status};

use super::common::*;

/// Spoil impact 1 of a batch of three benign impacts with `f`; check the code and that the
/// others are the bits of the same impacts solved alone.
fn check_status(dense: bool, method: Method, expected: Status, f: fn(&mut Problem)) {
    let mut rng = Rng(99 + expected as u64);
    let m = 5;
    let k = 2;
    let mut ps: Vec<Problem> = (0..3)
        .map(|_| random_problem(&mut rng, m, k, dense))
        .collect();
    f(&mut ps[1]);
    let b = Owned::of(&ps);
    let o = opts(method, Precision::Working);
    let out = b.solve(&o);
    assert_eq!(
        out.status[1], expected as u8,
        "{method:?} dense={dense}: got {} want {expected:?}",
        out.status[1]
    );
    // flagged: v unchanged (bits, NaN too), the rest zero
    for t in 0..m {
        assert_eq!(out.v[m + t].to_bits(), ps[1].v[t].to_bits());
        assert_eq!(out.dv[m + t], 0.0);
    }
    assert_eq!(out.mu[1], 0.0);
    assert!(out.lam[k..2 * k].iter().all(|&x| x == 0.0));
    assert_eq!(out.energy_error[1], 0.0);
    assert_eq!(out.cond[1], 0.0);
    for i in [0, 2] {
        assert_eq!(out.status[i], Status::Ok as u8);
        let alone = Owned::of(std::slice::from_ref(&ps[i])).solve(&o);
        assert_same_bits(
            &row(&out, i, m, k),
            &alone,
            &format!("{method:?} impact {i}"),
        );
    }
}

fn nonfinite(method: Method) {
    for dense in [false, true] {
        let c = |f: fn(&mut Problem)| check_status(dense, method, Status::NonFinite, f);
        c(|p| p.v[2] = f64::NAN);
        c(|p| p.v[0] = f64::INFINITY);
        c(|p| p.n[4] = f64::NEG_INFINITY);
        c(|p| p.mass[0] = f64::NAN);
        c(|p| p.g[3] = f64::INFINITY);
        // the core takes any restitution; a NaN one is a non-finite input
        c(|p| p.e = f64::NAN);
    }
}

fn bad_mass(method: Method) {
    let diag = |f: fn(&mut Problem)| check_status(false, method, Status::BadMass, f);
    diag(|p| p.mass[1] = 0.0);
    diag(|p| p.mass[1] = -0.0);
    diag(|p| p.mass[3] = -2.0);
    let dense = |f: fn(&mut Problem)| check_status(true, method, Status::BadMass, f);
    dense(|p| p.mass.iter_mut().for_each(|x| *x = -*x));
    dense(|p| p.mass[6] = -100.0); // M[1][1] < 0
    dense(|p| {
        // M − c I with c the largest of some diagonal entries: not positive definite
        let c = p.mass[0].max(p.mass[6]).max(p.mass[12]);
        for i in 0..5 {
            p.mass[i * 5 + i] -= c;
        }
    });
    dense(|p| p.mass[1] += 0.5); // not symmetric
    dense(|p| p.mass.iter_mut().for_each(|x| *x = 1.0)); // rank 1
}

fn dependent(method: Method) {
    for dense in [false, true] {
        let c = |f: fn(&mut Problem)| check_status(dense, method, Status::Dependent, f);
        c(|p| {
            let (a, b) = p.g.split_at_mut(5);
            b.copy_from_slice(a);
        });
        c(|p| p.g[5..].iter_mut().for_each(|x| *x = 0.0));
        c(|p| {
            let (a, b) = p.g.split_at_mut(5);
            b.iter_mut().zip(a.iter()).for_each(|(y, x)| *y = -3.0 * x);
        });
    }
}

fn degenerate(method: Method) {
    for dense in [false, true] {
        let c = |f: fn(&mut Problem)| check_status(dense, method, Status::Degenerate, f);
        c(|p| p.n.iter_mut().for_each(|x| *x = 0.0));
        c(|p| p.n = p.g[5..].iter().map(|x| 2.0 * x).collect());
        c(|p| p.n = (0..5).map(|t| 0.75 * p.g[t] - 1.25 * p.g[5 + t]).collect());
    }
}

fn inadmissible_and_separating(method: Method) {
    for dense in [false, true] {
        check_status(dense, method, Status::Inadmissible, |p| {
            for t in 0..5 {
                p.v[t] += 0.1 * p.g[t];
            }
        });
        let c = |f: fn(&mut Problem)| check_status(dense, method, Status::Separating, f);
        c(|p| p.n.iter_mut().for_each(|x| *x = -*x));
        c(|p| p.v.iter_mut().for_each(|x| *x = 0.0));
        c(|p| {
            // n·v = 0 exactly: disjoint supports, G with a zero first column
            p.v = vec![1.5, 0.0, 0.0, 0.0, 0.0];
            p.g[0] = 0.0;
            p.g[5] = 0.0;
            p.n[0] = 0.0;
        });
    }
}

macro_rules! status_tests {
    ($($name:ident: $f:ident, $method:expr;)*) => {
        $(
            #[test]
            fn $name() {
                $f($method);
            }
        )*
    };
}

status_tests! {
    status_nonfinite_reflect: nonfinite, Method::Reflect;
    status_nonfinite_schur: nonfinite, Method::Schur;
    status_nonfinite_kkt: nonfinite, Method::Kkt;
    status_bad_mass_reflect: bad_mass, Method::Reflect;
    status_bad_mass_schur: bad_mass, Method::Schur;
    status_bad_mass_kkt: bad_mass, Method::Kkt;
    status_dependent_reflect: dependent, Method::Reflect;
    status_dependent_schur: dependent, Method::Schur;
    status_dependent_kkt: dependent, Method::Kkt;
    status_degenerate_reflect: degenerate, Method::Reflect;
    status_degenerate_schur: degenerate, Method::Schur;
    status_degenerate_kkt: degenerate, Method::Kkt;
    status_inadmissible_and_separating_reflect: inadmissible_and_separating, Method::Reflect;
    status_inadmissible_and_separating_schur: inadmissible_and_separating, Method::Schur;
    status_inadmissible_and_separating_kkt: inadmissible_and_separating, Method::Kkt;
}

#[test]
fn status_degenerate_without_bilateral_rows() {
    for method in [Method::Reflect, Method::Schur, Method::Kkt] {
        let (v, n, mass, e) = ([1.0, -1.0, 0.5], [0.0; 3], [1.0, 2.0, 3.0], [1.0]);
        let batch = borrowed(3, 0, false, &mass, &[], &n, &e);
        let out = solve(&batch, &operand(&v, 3), &opts(method, Precision::Working)).unwrap();
        assert_eq!(out.status[0], Status::Degenerate as u8, "{method:?}");
    }
}

#[test]
fn admissible_tol_option() {
    let mut rng = Rng(3);
    let mut p = random_problem(&mut rng, 5, 2, true);
    let gn: f64 = p.g[..5].iter().map(|x| x * x).sum::<f64>().sqrt();
    let vn: f64 = p.v.iter().map(|x| x * x).sum::<f64>().sqrt();
    for t in 0..5 {
        p.v[t] += 1e-4 * vn * p.g[t] / gn;
    }
    let b = Owned::of(std::slice::from_ref(&p));
    assert_eq!(
        b.solve(&Options::default()).status[0],
        Status::Inadmissible as u8
    );
    let lax = Options {
        admissible_tol: 0.1,
        ..Options::default()
    };
    assert_eq!(b.solve(&lax).status[0], Status::Ok as u8);
}
