//! `solve` against the independent dense formula: random problems (proptest), batches of
//! mixed kinds, the extended precision, float32.

use carom::{solve, Batch, Mass, Method, Operand, Options, Outcome, Precision, Status};
use nalgebra::DVector;
use proptest::prelude::*;

// `Rng` named: ours, not proptest's.
use super::common::{Rng, *};

/// Check impact `i` of `out` against the oracle for `p`.
fn check_against_oracle(out: &Outcome<f64>, i: usize, p: &Problem, tol: f64) -> Result<(), String> {
    let (m, k) = (p.m, p.k);
    let o = oracle(p);
    let bound = tol * o.cond.max(1.0);
    if out.status[i] != Status::Ok as u8 {
        return Err(format!("status {} for a benign impact", out.status[i]));
    }
    let dv = &out.dv[i * m..(i + 1) * m];
    let e_dv = rel(dv, o.dv.as_slice());
    if e_dv > bound {
        return Err(format!("dv error {e_dv:e}"));
    }
    // v⁺ = v + Δv may cancel to zero (e = 0 with one free direction): its error is
    // relative to the larger of ‖v⁺‖ and ‖v‖
    let vp: Vec<f64> = p.v.iter().zip(o.dv.iter()).map(|(a, b)| a + b).collect();
    let norm = |x: &[f64]| x.iter().map(|y| y * y).sum::<f64>().sqrt();
    let miss: Vec<f64> = out.v[i * m..(i + 1) * m]
        .iter()
        .zip(&vp)
        .map(|(a, b)| a - b)
        .collect();
    let e_v = norm(&miss) / norm(&vp).max(norm(&p.v));
    if e_v > bound {
        return Err(format!("v error {e_v:e}"));
    }
    let e_mu = (out.mu[i] - o.mu).abs() / o.mu.abs();
    if e_mu > bound {
        return Err(format!("mu error {e_mu:e}"));
    }
    if k > 0 {
        let lam = &out.lam[i * k..(i + 1) * k];
        let diff: f64 = lam
            .iter()
            .zip(o.lam.iter())
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        let e_lam = diff.sqrt() / (o.lam.norm() + o.mu.abs());
        if e_lam > bound {
            return Err(format!("lam error {e_lam:e}"));
        }
    }
    if !(out.cond[i] >= 1.0 - 1e-12) || !out.cond[i].is_finite() {
        return Err(format!("cond {}", out.cond[i]));
    }
    if out.energy_error[i].abs() > 1e-11 {
        return Err(format!("energy_error {:e}", out.energy_error[i]));
    }
    Ok(())
}

fn problem_strategy() -> impl Strategy<Value = Problem> {
    (1usize..=8, 0usize..=4, any::<bool>(), 0.0f64..=1.0)
        .prop_flat_map(|(m, k, dense, e)| {
            let k = k.min(m - 1);
            let len = m * m + k * m + 3 * m;
            (
                Just(m),
                Just(k),
                Just(dense),
                Just(e),
                proptest::collection::vec(-1.0f64..1.0, len),
            )
        })
        .prop_filter_map("ill-conditioned draw", |(m, k, dense, e, raw)| {
            build(m, k, dense, &raw, e)
        })
}

proptest! {
    // no regression files written into the tree: the strategies are seeded by proptest
    #![proptest_config(ProptestConfig {
        cases: 96,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn reflect_matches_dense_formula(p in problem_strategy()) {
        let out = Owned::of(std::slice::from_ref(&p)).solve(&Options::default());
        prop_assert!(check_against_oracle(&out, 0, &p, 1e-11).is_ok(),
            "{:?}", check_against_oracle(&out, 0, &p, 1e-11));
    }

    #[test]
    fn every_method_and_precision_matches_dense_formula(p in problem_strategy()) {
        let b = Owned::of(std::slice::from_ref(&p));
        for (method, precision) in [
            (Method::Schur, Precision::Working),
            (Method::Kkt, Precision::Working),
            (Method::Reflect, Precision::Extended),
        ] {
            let out = b.solve(&opts(method, precision));
            let res = check_against_oracle(&out, 0, &p, 1e-10);
            prop_assert!(res.is_ok(), "{:?} {:?}: {:?}", method, precision, res);
        }
    }

    #[test]
    fn invariants_hold(p in problem_strategy()) {
        let out = Owned::of(std::slice::from_ref(&p)).solve(&Options::default());
        prop_assert_eq!(out.status[0], Status::Ok as u8);
        let m = p.m;
        let mm = mass_matrix(&p);
        let v = DVector::from_column_slice(&p.v);
        let vp = DVector::from_column_slice(&out.v);
        let dv = DVector::from_column_slice(&out.dv);
        let n = DVector::from_column_slice(&p.n);
        let scale = n.norm() * v.norm();
        // n·v⁺ = −e n·v
        prop_assert!((n.dot(&vp) + p.e * n.dot(&v)).abs() <= 1e-13 * scale);
        // G v⁺ = 0
        if p.k > 0 {
            let gv = g_matrix(&p) * &vp;
            prop_assert!(gv.amax() <= 1e-13 * g_matrix(&p).amax() * v.norm() * m as f64);
        }
        // energy: T⁺ − T = −½(1−e) μ n·v
        let t0 = v.dot(&(&mm * &v));
        let t1 = vp.dot(&(&mm * &vp));
        let loss = -(1.0 - p.e) * out.mu[0] * n.dot(&v);
        prop_assert!((t1 - t0 - loss).abs() <= 1e-13 * t0);
        // M Δv + Gᵀ λ + n μ = 0
        let mut res = &mm * &dv + &n * out.mu[0];
        if p.k > 0 {
            res += g_matrix(&p).transpose() * DVector::from_column_slice(&out.lam);
        }
        let size = (&mm * &dv).amax().max(n.amax() * out.mu[0].abs());
        prop_assert!(res.amax() <= 1e-13 * size);
        prop_assert!(out.mu[0] < 0.0);
    }

    #[test]
    fn shared_operands_give_the_same_bits_as_per_impact(
        p in problem_strategy(),
        extra in proptest::collection::vec(-1.0f64..1.0, 8 * 4),
    ) {
        // several velocities for one batch: v_j = v + c_j z with z in null(G) too
        let m = p.m;
        let count = 19; // two blocks of eight lanes and a tail
        let mut vs = Vec::with_capacity(count * m);
        for j in 0..count {
            let c = extra[j];
            for t in 0..m {
                vs.push(p.v[t] * (1.0 + 0.5 * c) * if j % 2 == 0 { 1.0 } else { -1.0 });
            }
        }
        let e = [p.e];
        let shared = Batch {
            m,
            k: p.k,
            mass: if p.dense { Mass::Dense(Operand::shared(&p.mass)) }
                  else { Mass::Diagonal(Operand::shared(&p.mass)) },
            bilateral: if p.k > 0 { Some(Operand::shared(&p.g)) } else { None },
            normal: Operand::shared(&p.n),
            restitution: Operand::shared(&e),
        };
        let rep = |x: &[f64]| -> Vec<f64> { (0..count).flat_map(|_| x.iter().copied()).collect() };
        let (mass, g, n, es) = (rep(&p.mass), rep(&p.g), rep(&p.n), rep(&e));
        let per = borrowed(m, p.k, p.dense, &mass, &g, &n, &es);
        let vo = operand(&vs, m);
        for o in [
            Options::default(),
            opts(Method::Reflect, Precision::Extended),
            opts(Method::Schur, Precision::Working),
            opts(Method::Kkt, Precision::Working),
        ] {
            let a = solve(&shared, &vo, &o).unwrap();
            let b = solve(&per, &vo, &o).unwrap();
            assert_same_bits(&a, &b, &format!("{:?} {:?} shared vs per-impact", o.method, o.precision));
            // and each impact as solved alone
            for j in 0..count {
                let one = solve(&shared, &operand(&vs[j * m..(j + 1) * m], m), &o).unwrap();
                assert_same_bits(&row(&a, j, m, p.k), &one, &format!("{:?} impact {j} alone", o.method));
            }
        }
    }
}

#[test]
fn a_plastic_stop_in_the_last_free_direction_leaves_the_system_at_rest() {
    // k = m − 1 and e = 0: the impact takes the one velocity G leaves free, v⁺ = 0
    let p = Problem {
        m: 2,
        k: 1,
        dense: false,
        mass: vec![1.0, 1.0],
        g: vec![0.34447638656019, -0.2858185840220321],
        n: vec![0.19330361005966257, -0.7001923752427442],
        v: vec![0.4518628468401152, 0.544597480366374],
        e: 0.0,
    };
    let out = Owned::of(std::slice::from_ref(&p)).solve(&Options::default());
    check_against_oracle(&out, 0, &p, 1e-11).unwrap();
    assert!(out.v.iter().all(|x| x.abs() <= 1e-15), "{:?}", out.v);
}

#[test]
fn batches_of_mixed_kinds_match_the_formula() {
    let mut rng = Rng(7);
    for m in 1..=8 {
        for k in 0..=(m - 1).min(4) {
            for dense in [false, true] {
                let ps: Vec<Problem> = (0..40)
                    .map(|_| random_problem(&mut rng, m, k, dense))
                    .collect();
                let b = Owned::of(&ps);
                for (method, precision, tol) in [
                    (Method::Reflect, Precision::Working, 1e-11),
                    (Method::Reflect, Precision::Extended, 1e-11),
                    (Method::Schur, Precision::Working, 1e-10),
                    (Method::Kkt, Precision::Working, 1e-10),
                ] {
                    let out = b.solve(&opts(method, precision));
                    for (i, p) in ps.iter().enumerate() {
                        if let Err(msg) = check_against_oracle(&out, i, p, tol) {
                            panic!(
                                "m={m} k={k} dense={dense} {method:?} {precision:?} #{i}: {msg}"
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn extended_is_closer_to_the_formula() {
    // on benign problems both are accurate; extended agrees with working to ~cond·eps
    let mut rng = Rng(11);
    for _ in 0..200 {
        let p = random_problem(&mut rng, 6, 3, true);
        let b = Owned::of(std::slice::from_ref(&p));
        let w = b.solve(&Options::default());
        let x = b.solve(&opts(Method::Reflect, Precision::Extended));
        assert!(
            rel(&w.dv, &x.dv) <= 1e-13 * oracle(&p).cond,
            "{}",
            rel(&w.dv, &x.dv)
        );
        assert!((w.mu[0] - x.mu[0]).abs() <= 1e-13 * x.mu[0].abs() * oracle(&p).cond);
        assert!(x.energy_error[0].abs() <= 4e-16 * 8.0);
    }
}

#[test]
fn float32_matches_the_formula() {
    let mut rng = Rng(13);
    for (m, k) in [(1, 0), (3, 1), (5, 2), (8, 4)] {
        for dense in [false, true] {
            let ps: Vec<Problem> = (0..30)
                .map(|_| random_problem(&mut rng, m, k, dense))
                .collect();
            let b = Owned::of(&ps);
            let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
            let (v, n, mass, g, e) = (f(&b.v), f(&b.n), f(&b.mass), f(&b.g), f(&b.e));
            let batch = borrowed(m, k, dense, &mass, &g, &n, &e);
            for (method, precision, tol) in [
                (Method::Reflect, Precision::Working, 1e-4),
                (Method::Reflect, Precision::Extended, 1e-6),
                (Method::Schur, Precision::Extended, 1e-6),
                (Method::Kkt, Precision::Extended, 1e-6),
            ] {
                let out = solve(&batch, &operand(&v, m), &opts(method, precision)).unwrap();
                for (i, p) in ps.iter().enumerate() {
                    // the f32 inputs, exactly, as the problem
                    let q = Problem {
                        mass: f(&p.mass).iter().map(|&x| x as f64).collect(),
                        g: f(&p.g).iter().map(|&x| x as f64).collect(),
                        n: f(&p.n).iter().map(|&x| x as f64).collect(),
                        v: f(&p.v).iter().map(|&x| x as f64).collect(),
                        e: p.e as f32 as f64,
                        ..p.clone()
                    };
                    let o = oracle(&q);
                    assert_eq!(out.status[i], Status::Ok as u8, "{method:?} {precision:?}");
                    let dv: Vec<f64> = out.dv[i * m..(i + 1) * m]
                        .iter()
                        .map(|&x| x as f64)
                        .collect();
                    let err = rel(&dv, o.dv.as_slice());
                    assert!(
                        err <= tol * o.cond.max(1.0),
                        "{method:?} {precision:?} m={m} k={k}: {err:e}"
                    );
                }
            }
        }
    }
}
