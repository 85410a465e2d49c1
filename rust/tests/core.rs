#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]
//! Integration tests of the numerical core (`cargo test --no-default-features`): the public
//! `carom::solve` / `carom::impact_map` against an independent dense formula (nalgebra
//! inverses), every status code, shared vs per-impact operands, threads and chunking,
//! the extended precision and the comparison methods.

use carom::{
    impact_map, solve, Error, Lines, Mass, Method, Operand, Options, Outcome, Outputs, Precision,
    Scene, Status,
};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

// ------------------------------------------------------------------------------------------
// Problems and an independent oracle

/// One impact problem, owned, row-major.
#[derive(Clone, Debug)]
struct Problem {
    m: usize,
    k: usize,
    dense: bool,
    /// `m` diagonal masses or `m*m` dense entries.
    mass: Vec<f64>,
    g: Vec<f64>,
    n: Vec<f64>,
    v: Vec<f64>,
    e: f64,
}

/// A small deterministic generator (SplitMix64), for the tests outside proptest.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [-1, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    fn vec(&mut self, len: usize) -> Vec<f64> {
        (0..len).map(|_| self.uniform()).collect()
    }
}

fn mass_matrix(p: &Problem) -> DMatrix<f64> {
    if p.dense {
        DMatrix::from_row_slice(p.m, p.m, &p.mass)
    } else {
        DMatrix::from_diagonal(&DVector::from_column_slice(&p.mass))
    }
}

fn g_matrix(p: &Problem) -> DMatrix<f64> {
    DMatrix::from_row_slice(p.k, p.m, &p.g)
}

/// Build a well-conditioned problem from raw numbers in [-1, 1]: SPD M = AAᵀ + mI (or masses
/// in [0.5, 1.5]), v projected onto the null space of G, n shifted so that n·v ≤ −½|n||v|.
fn build(m: usize, k: usize, dense: bool, raw: &[f64], e: f64) -> Option<Problem> {
    let mut it = raw.iter().copied();
    let mut take = |len: usize| -> Vec<f64> { (0..len).map(|_| it.next().unwrap()).collect() };
    let mass = if dense {
        let a = DMatrix::from_row_slice(m, m, &take(m * m));
        let mm = &a * a.transpose() + DMatrix::identity(m, m) * m as f64;
        // exactly symmetric
        let mut out = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..m {
                out[i * m + j] = if j <= i { mm[(i, j)] } else { mm[(j, i)] };
            }
        }
        out
    } else {
        take(m).iter().map(|x| 1.0 + 0.5 * x).collect()
    };
    let g = take(k * m);
    let v0 = DVector::from_column_slice(&take(m));
    let n0 = DVector::from_column_slice(&take(m));
    let gm = DMatrix::from_row_slice(k, m, &g);
    let mut v = v0.clone();
    if k > 0 {
        let ggt = (&gm * gm.transpose()).try_inverse()?;
        for _ in 0..3 {
            v = &v - gm.transpose() * (&ggt * (&gm * &v));
        }
        if v.norm() < 0.1 * v0.norm() || v.norm() == 0.0 {
            return None;
        }
        // rows well conditioned
        let sv = gm.clone().singular_values();
        if sv.min() < 0.05 * sv.max() {
            return None;
        }
    }
    if v.norm() < 1e-3 {
        return None;
    }
    let nv = n0.dot(&v);
    let n = &n0 - &v * (nv.abs() / v.norm_squared() + 0.5 * n0.norm() / v.norm());
    let p = Problem {
        m,
        k,
        dense,
        mass,
        g,
        n: n.as_slice().to_vec(),
        v: v.as_slice().to_vec(),
        e,
    };
    // the normal clearly off the span of G (in the kinetic metric)
    let o = oracle(&p);
    if o.cond > 20.0 {
        return None;
    }
    Some(p)
}

fn random_problem(rng: &mut Rng, m: usize, k: usize, dense: bool) -> Problem {
    loop {
        let raw = rng.vec(m * m + k * m + 3 * m);
        let e = 0.5 * (rng.uniform() + 1.0);
        if let Some(p) = build(m, k, dense, &raw, e) {
            return p;
        }
    }
}

struct Oracle {
    dv: DVector<f64>,
    mu: f64,
    lam: DVector<f64>,
    cond: f64,
}

/// The textbook formulas with dense inverses: W = M⁻¹ − M⁻¹Gᵀ(GM⁻¹Gᵀ)⁻¹GM⁻¹.
fn oracle(p: &Problem) -> Oracle {
    let minv = mass_matrix(p).try_inverse().expect("M invertible");
    let n = DVector::from_column_slice(&p.n);
    let v = DVector::from_column_slice(&p.v);
    let minv_n = &minv * &n;
    let (w_n, y) = if p.k > 0 {
        let g = g_matrix(p);
        let a_inv = (&g * &minv * g.transpose())
            .try_inverse()
            .expect("A invertible");
        let y = &a_inv * (&g * &minv_n);
        (&minv_n - &minv * g.transpose() * &y, y)
    } else {
        (minv_n.clone(), DVector::zeros(0))
    };
    let nwn = n.dot(&w_n);
    let mu = (1.0 + p.e) * n.dot(&v) / nwn;
    Oracle {
        dv: -&w_n * mu,
        mu,
        lam: -y * mu,
        cond: (n.dot(&minv_n) / nwn).sqrt(),
    }
}

/// Owned, flattened batch data for a `Scene`.
struct Batch {
    m: usize,
    k: usize,
    dense: bool,
    v: Vec<f64>,
    n: Vec<f64>,
    mass: Vec<f64>,
    g: Vec<f64>,
    e: Vec<f64>,
}

impl Batch {
    fn of(problems: &[Problem]) -> Self {
        let p0 = &problems[0];
        let cat = |f: &dyn Fn(&Problem) -> &[f64]| problems.iter().flat_map(f).copied().collect();
        Batch {
            m: p0.m,
            k: p0.k,
            dense: p0.dense,
            v: cat(&|p| &p.v),
            n: cat(&|p| &p.n),
            mass: cat(&|p| &p.mass),
            g: cat(&|p| &p.g),
            e: problems.iter().map(|p| p.e).collect(),
        }
    }

    fn scene(&self) -> Scene<'_, f64> {
        scene_of(
            self.m, self.k, self.dense, &self.mass, &self.g, &self.n, &self.e,
        )
    }

    fn solve(&self, opts: &Options) -> Outcome<f64> {
        let v = Operand::new(&self.v, self.m).unwrap();
        solve(&self.scene(), &v, opts).unwrap()
    }
}

fn operand<T>(data: &[T], len: usize) -> Operand<'_, T> {
    Operand::new(data, len).unwrap()
}

fn scene_of<'a, T>(
    m: usize,
    k: usize,
    dense: bool,
    mass: &'a [T],
    g: &'a [T],
    n: &'a [T],
    e: &'a [T],
) -> Scene<'a, T> {
    Scene {
        m,
        k,
        mass: if dense {
            Mass::Dense(operand(mass, m * m))
        } else {
            Mass::Diagonal(operand(mass, m))
        },
        bilateral: if k > 0 { Some(operand(g, k * m)) } else { None },
        normal: operand(n, m),
        restitution: operand(e, 1),
    }
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt();
    let den: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    if den == 0.0 {
        num
    } else {
        num / den
    }
}

fn opts(method: Method, precision: Precision) -> Options {
    Options {
        method,
        precision,
        ..Options::default()
    }
}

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
    let vp: Vec<f64> = p.v.iter().zip(o.dv.iter()).map(|(a, b)| a + b).collect();
    let e_v = rel(&out.v[i * m..(i + 1) * m], &vp);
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

/// The bits of a float, widened.
trait Bits: Copy {
    fn bits(self) -> u64;
}

impl Bits for f64 {
    fn bits(self) -> u64 {
        self.to_bits()
    }
}

impl Bits for f32 {
    fn bits(self) -> u64 {
        self.to_bits().into()
    }
}

fn assert_same_bits<T: Bits>(a: &Outcome<T>, b: &Outcome<T>, what: &str) {
    fn bits<T: Bits>(x: &[T]) -> Vec<u64> {
        x.iter().map(|v| v.bits()).collect()
    }
    assert_eq!(bits(&a.v), bits(&b.v), "{what}: v");
    assert_eq!(bits(&a.dv), bits(&b.dv), "{what}: dv");
    assert_eq!(bits(&a.mu), bits(&b.mu), "{what}: mu");
    assert_eq!(bits(&a.lam), bits(&b.lam), "{what}: lam");
    assert_eq!(a.status, b.status, "{what}: status");
    assert_eq!(
        bits(&a.energy_error),
        bits(&b.energy_error),
        "{what}: energy_error"
    );
    assert_eq!(bits(&a.cond), bits(&b.cond), "{what}: cond");
}

/// Impact `i` of a batch outcome as an outcome of one impact (outputs not asked for stay
/// empty).
fn row<T: Copy>(out: &Outcome<T>, i: usize, m: usize, k: usize) -> Outcome<T> {
    let part = |x: &[T], w: usize| -> Lines<T> {
        if x.is_empty() {
            Lines::default()
        } else {
            x[i * w..(i + 1) * w].to_vec().into()
        }
    };
    Outcome {
        v: part(&out.v, m),
        dv: part(&out.dv, m),
        mu: part(&out.mu, 1),
        lam: part(&out.lam, k),
        status: vec![out.status[i]].into(),
        energy_error: part(&out.energy_error, 1),
        cond: part(&out.cond, 1),
    }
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

// ------------------------------------------------------------------------------------------
// Against the dense formula

proptest! {
    // no regression files written into the tree: the strategies are seeded by proptest
    #![proptest_config(ProptestConfig {
        cases: 96,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn reflect_matches_dense_formula(p in problem_strategy()) {
        let out = Batch::of(std::slice::from_ref(&p)).solve(&Options::default());
        prop_assert!(check_against_oracle(&out, 0, &p, 1e-11).is_ok(),
            "{:?}", check_against_oracle(&out, 0, &p, 1e-11));
    }

    #[test]
    fn every_method_and_precision_matches_dense_formula(p in problem_strategy()) {
        let b = Batch::of(std::slice::from_ref(&p));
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
        let out = Batch::of(std::slice::from_ref(&p)).solve(&Options::default());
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
        // several velocities for one scene: v_j = v + c_j z with z in null(G) too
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
        let shared = Scene {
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
        let per = scene_of(m, p.k, p.dense, &mass, &g, &n, &es);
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
fn batches_of_mixed_kinds_match_the_formula() {
    let mut rng = Rng(7);
    for m in 1..=8 {
        for k in 0..=(m - 1).min(4) {
            for dense in [false, true] {
                let ps: Vec<Problem> = (0..40)
                    .map(|_| random_problem(&mut rng, m, k, dense))
                    .collect();
                let b = Batch::of(&ps);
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
        let b = Batch::of(std::slice::from_ref(&p));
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
            let b = Batch::of(&ps);
            let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
            let (v, n, mass, g, e) = (f(&b.v), f(&b.n), f(&b.mass), f(&b.g), f(&b.e));
            let scene = scene_of(m, k, dense, &mass, &g, &n, &e);
            for (method, precision, tol) in [
                (Method::Reflect, Precision::Working, 1e-4),
                (Method::Reflect, Precision::Extended, 1e-6),
                (Method::Schur, Precision::Extended, 1e-6),
                (Method::Kkt, Precision::Extended, 1e-6),
            ] {
                let out = solve(&scene, &operand(&v, m), &opts(method, precision)).unwrap();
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

// ------------------------------------------------------------------------------------------
// The paper's examples

#[test]
fn equal_masses_exchange_velocities() {
    for &mass in &[1.0f64, 3.0, 1e-200, 1e200] {
        for &u in &[1.0f64, 7.25, 1e-100, 1e100] {
            let (v, n, ms, e) = ([u, 0.0], [-1.0, 1.0], [mass, mass], [1.0]);
            let scene = scene_of(2, 0, false, &ms, &[], &n, &e);
            for o in [
                Options::default(),
                opts(Method::Reflect, Precision::Extended),
            ] {
                let out = solve(&scene, &operand(&v, 2), &o).unwrap();
                assert_eq!(out.status[0], Status::Ok as u8);
                assert!(
                    out.v[0].abs() <= f64::EPSILON * u,
                    "{mass} {u}: {:?}",
                    out.v
                );
                assert!(
                    (out.v[1] - u).abs() <= f64::EPSILON * u,
                    "{mass} {u}: {:?}",
                    out.v
                );
            }
        }
    }
}

#[test]
fn two_planar_bodies_reverse_the_normal_relative_velocity() {
    // q = (x1, y1, θ1, x2, y2, θ2), contact at the origin, normal along y
    let mut rng = Rng(5);
    for _ in 0..100 {
        let (m1, m2) = (1.5 + rng.uniform(), 1.5 + rng.uniform());
        let (c1, c2) = (0.6 + 0.5 * rng.uniform(), 0.6 + 0.5 * rng.uniform());
        let (x1, x2) = (2.0 * rng.uniform(), 2.0 * rng.uniform());
        let mass = [m1, m1, c1, m2, m2, c2];
        let n = [0.0, -1.0, x1, 0.0, 1.0, -x2];
        let mut v = rng.vec(6);
        let nv: f64 = n.iter().zip(&v).map(|(a, b)| a * b).sum();
        if nv >= 0.0 {
            v[4] -= nv + 0.5;
        }
        let e = [1.0];
        let scene = scene_of(6, 0, false, &mass, &[], &n, &e);
        let out = solve(&scene, &operand(&v, 6), &Options::default()).unwrap();
        let w = &out.v;
        let rel0 = (v[1] - x1 * v[2]) - (v[4] - x2 * v[5]);
        let rel1 = (w[1] - x1 * w[2]) - (w[4] - x2 * w[5]);
        assert!((rel1 + rel0).abs() <= 1e-14 * 10.0, "{rel0} {rel1}");
        assert_eq!(out.dv[0], 0.0);
        assert_eq!(out.dv[3], 0.0);
        assert!((m1 * out.dv[1] + m2 * out.dv[4]).abs() <= 1e-14 * 10.0);
        assert!((c1 * out.dv[2] + m1 * x1 * out.dv[1]).abs() <= 1e-14 * 10.0);
        assert!((c2 * out.dv[5] + m2 * x2 * out.dv[4]).abs() <= 1e-14 * 10.0);
    }
}

// ------------------------------------------------------------------------------------------
// Status codes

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
    let b = Batch::of(&ps);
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
        let alone = Batch::of(std::slice::from_ref(&ps[i])).solve(&o);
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
        let scene = scene_of(3, 0, false, &mass, &[], &n, &e);
        let out = solve(&scene, &operand(&v, 3), &opts(method, Precision::Working)).unwrap();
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
    let b = Batch::of(std::slice::from_ref(&p));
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

// ------------------------------------------------------------------------------------------
// Whole-call errors

#[test]
fn operand_and_scene_errors() {
    let data = [1.0f64; 6];
    assert!(matches!(Operand::new(&data, 0), Err(Error::Shape(_))));
    assert!(matches!(Operand::new(&data, 4), Err(Error::Shape(_))));
    assert!(Operand::new(&data, 3).unwrap().rows() == 2);
    assert!(Operand::new(&data, 6).unwrap().is_shared());
    assert!(Operand::shared(&data).is_shared());

    let (m, k) = (3, 1);
    let v2 = [1.0, 0.0, 0.0, 0.5, 0.0, 0.0];
    let v3 = [1.0; 9];
    let n = [-1.0, 0.0, 0.0];
    let mass = [1.0; 3];
    let g = [0.0, 0.0, 1.0];
    let e = [1.0];
    let scene = scene_of(m, k, false, &mass, &g, &n, &e);
    let o = Options::default();
    assert!(solve(&scene, &operand(&v2, m), &o).is_ok());
    // v rows of the wrong length
    assert!(matches!(
        solve(&scene, &operand(&v2, 2), &o),
        Err(Error::Shape(_))
    ));
    // batch sizes that disagree: 2 velocities, 3 normals
    let n3 = [-1.0, 0.0, 0.0, -1.0, 0.0, 0.0, -1.0, 0.0, 0.0];
    let bad = scene_of(m, k, false, &mass, &g, &n3, &e);
    assert!(matches!(
        solve(&bad, &operand(&v2, m), &o),
        Err(Error::Shape(_))
    ));
    assert!(solve(&bad, &operand(&v3, m), &o).is_ok());
    // k and the bilateral operand disagree
    let mut bad = scene_of(m, k, false, &mass, &g, &n, &e);
    bad.bilateral = None;
    assert!(matches!(
        solve(&bad, &operand(&v2, m), &o),
        Err(Error::Shape(_))
    ));
    // k >= m
    let g3 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let bad = scene_of(m, 3, false, &mass, &g3, &n, &e);
    assert!(matches!(
        solve(&bad, &operand(&v2, m), &o),
        Err(Error::Shape(_))
    ));
    // double-double is for the reflection only
    for method in [Method::Schur, Method::Kkt] {
        let r = solve(&scene, &operand(&v2, m), &opts(method, Precision::Extended));
        assert!(matches!(r, Err(Error::Unsupported(_))), "{method:?}");
    }
    // but f32 Schur/Kkt in extended (f64) precision are fine
    let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
    let (v32, n32, m32, g32, e32) = (f(&v2), f(&n), f(&mass), f(&g), f(&e));
    let s32 = scene_of(m, k, false, &m32, &g32, &n32, &e32);
    for method in [Method::Schur, Method::Kkt, Method::Reflect] {
        let r = solve(&s32, &operand(&v32, m), &opts(method, Precision::Extended)).unwrap();
        assert_eq!(*r.status, [0, 0]);
    }
}

// ------------------------------------------------------------------------------------------
// Threads, chunking, outputs, the impact map

fn big_batch(rng: &mut Rng, count: usize, m: usize, k: usize, dense: bool) -> Batch {
    let mut ps: Vec<Problem> = (0..count)
        .map(|_| random_problem(rng, m, k, dense))
        .collect();
    for (i, p) in ps.iter_mut().enumerate() {
        if i % 37 == 0 {
            p.n.iter_mut().for_each(|x| *x = -*x);
        }
        if i % 101 == 5 {
            p.v[0] = f64::NAN;
        }
    }
    Batch::of(&ps)
}

#[test]
fn same_bits_for_any_thread_count_and_chunking() {
    let mut rng = Rng(21);
    for (m, k, dense) in [(4, 0, false), (6, 1, false), (6, 3, true), (3, 2, false)] {
        let b = big_batch(&mut rng, 5000, m, k, dense);
        for (method, precision) in [
            (Method::Reflect, Precision::Working),
            (Method::Reflect, Precision::Extended),
            (Method::Schur, Precision::Working),
            (Method::Kkt, Precision::Working),
        ] {
            let base = b.solve(&Options {
                threads: 1,
                ..opts(method, precision)
            });
            for threads in [0, 2, 3] {
                let o = Options {
                    threads,
                    ..opts(method, precision)
                };
                assert_same_bits(&b.solve(&o), &base, &format!("threads={threads}"));
            }
            // sub-batches
            for (lo, hi) in [(0, 1), (17, 18), (1000, 3001), (4990, 5000)] {
                let sub = Batch {
                    v: b.v[lo * m..hi * m].to_vec(),
                    n: b.n[lo * m..hi * m].to_vec(),
                    mass: b.mass[lo * b.mass.len() / 5000..hi * b.mass.len() / 5000].to_vec(),
                    g: b.g[lo * k * m..hi * k * m].to_vec(),
                    e: b.e[lo..hi].to_vec(),
                    ..Batch {
                        v: vec![],
                        n: vec![],
                        mass: vec![],
                        g: vec![],
                        e: vec![],
                        m,
                        k,
                        dense,
                    }
                };
                let got = sub.solve(&opts(method, precision));
                for i in lo..hi {
                    assert_same_bits(
                        &row(&got, i - lo, m, k),
                        &row(&base, i, m, k),
                        &format!("{method:?} {precision:?} [{lo},{hi}) impact {i}"),
                    );
                }
            }
        }
    }
}

#[test]
fn outputs_not_asked_for_are_empty_and_change_nothing() {
    let mut rng = Rng(31);
    for (k, dense) in [(0, false), (1, false), (2, true)] {
        let b = big_batch(&mut rng, 300, 5, k, dense);
        let full = b.solve(&Options::default());
        let lean = b.solve(&Options {
            outputs: Outputs {
                dv: false,
                lam: false,
                energy_error: false,
                cond: false,
            },
            ..Options::default()
        });
        assert!(lean.dv.is_empty() && lean.lam.is_empty());
        assert!(lean.energy_error.is_empty() && lean.cond.is_empty());
        let bits = |x: &[f64]| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&lean.v), bits(&full.v));
        assert_eq!(bits(&lean.mu), bits(&full.mu));
        assert_eq!(lean.status, full.status);
    }
}

#[test]
fn impact_map_reproduces_solve_and_flags_with_identity() {
    let mut rng = Rng(41);
    for (m, k, dense) in [(1, 0, false), (4, 0, true), (5, 2, false), (6, 3, true)] {
        let mut ps: Vec<Problem> = (0..20)
            .map(|_| random_problem(&mut rng, m, k, dense))
            .collect();
        ps[3].mass[0] = -1.0; // BAD_MASS
        ps[7].n.iter_mut().for_each(|x| *x = 0.0); // DEGENERATE
        let b = Batch::of(&ps);
        let (p, st) = impact_map(&b.scene(), &Options::default()).unwrap();
        let out = b.solve(&Options::default());
        assert_eq!(p.len(), 20 * m * m);
        for i in 0..20 {
            let pm = DMatrix::from_row_slice(m, m, &p[i * m * m..(i + 1) * m * m]);
            if i == 3 || i == 7 {
                assert_eq!(
                    st[i],
                    if i == 3 {
                        Status::BadMass
                    } else {
                        Status::Degenerate
                    } as u8
                );
                assert_eq!(pm, DMatrix::identity(m, m));
                continue;
            }
            assert_eq!(st[i], Status::Ok as u8);
            let pv = &pm * DVector::from_column_slice(&ps[i].v);
            let err = rel(pv.as_slice(), &out.v[i * m..(i + 1) * m]);
            assert!(err <= 1e-12 * oracle(&ps[i]).cond, "{m} {k} {i}: {err:e}");
        }
        for threads in [1, 2] {
            let (p2, st2) = impact_map(
                &b.scene(),
                &Options {
                    threads,
                    ..Options::default()
                },
            )
            .unwrap();
            assert_eq!(st2, st);
            assert!(p2.iter().zip(&p).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }
}

#[test]
fn power_of_two_scaling_is_exact() {
    let mut rng = Rng(51);
    for (k, dense) in [(0, false), (2, false), (2, true)] {
        let ps: Vec<Problem> = (0..20)
            .map(|_| random_problem(&mut rng, 5, k, dense))
            .collect();
        let b = Batch::of(&ps);
        let base = b.solve(&Options::default());
        let (sn, sm, sv) = (2f64.powi(300), 2f64.powi(-400), 2f64.powi(200));
        let scaled = Batch {
            v: b.v.iter().map(|x| x * sv).collect(),
            n: b.n.iter().map(|x| x * sn).collect(),
            mass: b.mass.iter().map(|x| x * sm).collect(),
            g: b.g.clone(),
            e: b.e.clone(),
            ..Batch {
                v: vec![],
                n: vec![],
                mass: vec![],
                g: vec![],
                e: vec![],
                m: 5,
                k,
                dense,
            }
        };
        let out = scaled.solve(&Options::default());
        assert_eq!(out.status, base.status);
        for (a, b) in out.dv.iter().zip(&base.dv) {
            assert_eq!(*a, b * sv);
        }
        for (a, b) in out.mu.iter().zip(&base.mu) {
            assert_eq!(*a, b * sm * sv / sn);
        }
        for (a, b) in out.lam.iter().zip(&base.lam) {
            assert_eq!(*a, b * sm * sv);
        }
    }
}

// ------------------------------------------------------------------------------------------
// The batch-major particle kernel against one impact at a time

/// A particle impact (diagonal masses, `k ≤ 1`) of a kind picked by `kind`: benign, or one of
/// the cases the block kernel must flag or hand back exactly as the per-impact path does.
fn particle(rng: &mut Rng, m: usize, k: usize, kind: u64) -> Problem {
    let mut p = random_problem(rng, m, k, false);
    let tiny = |x: &mut f64| *x *= 1e-250;
    match kind {
        0..=5 => {}
        6 => p.n.iter_mut().for_each(|x| *x = -*x), // separating
        7 => p.mass[m - 1] = if rng.uniform() > 0.0 { 0.0 } else { -1.0 },
        8 => p.v[0] = f64::INFINITY,
        9 => p.e = f64::NAN,
        10 => tiny(&mut p.n[0]),   // out of the unscaled range: handed back
        11 => p.v[m - 1] *= 1e260, // too
        12 => p.mass.iter_mut().for_each(|x| *x *= 2f64.powi(-700)), // r² out of range
        13 => p.n[0] = 0.0,
        14 => p.n[m - 1] = -0.0,
        15 => {
            // grazing: n·v tiny against |n||v| (the turned reflection of `reflection_size`)
            let nv: f64 = p.n.iter().zip(&p.v).map(|(a, b)| a * b).sum();
            let vv: f64 = p.v.iter().map(|x| x * x).sum();
            let s = (nv - 1e-9 * vv.sqrt()) / vv;
            for i in 0..m {
                p.n[i] -= s * p.v[i];
            }
        }
        16 if k == 1 => {
            // normal nearly in the span of g: cond huge (Method::Auto escalates) or degenerate
            let eps = if rng.uniform() > 0.0 { 1e-9 } else { 1e-17 };
            for i in 0..m {
                p.n[i] = p.g[i] + eps * p.n[i];
            }
        }
        17 if k == 1 => p.v[0] += 1e-3, // inadmissible
        18 if k == 1 => p.g.iter_mut().for_each(|x| *x *= 1e-160), // g·g out of range
        _ => p.e = 0.0,
    }
    p
}

#[test]
fn particle_blocks_give_the_bits_of_single_impacts() {
    let mut rng = Rng(61);
    // `shared`: a particle's coordinates share its mass (each mass repeated over three
    // coordinates), but in one impact of 29: whole blocks reuse a reciprocal, some not.
    for (k, shared) in [(0, false), (1, false), (1, true)] {
        for m in ((k + 1)..=9).chain([13]) {
            let ps: Vec<Problem> = (0..203)
                .map(|i| {
                    let mut p = particle(&mut rng, m, k, (i * 7 + m as u64) % 20);
                    if shared && i % 29 != 5 {
                        for t in (1..m).filter(|t| t % 3 != 0) {
                            p.mass[t] = p.mass[t - 1];
                        }
                    }
                    p
                })
                .collect();
            let b = Batch::of(&ps);
            for method in [Method::Auto, Method::Reflect] {
                let o = opts(method, Precision::Working);
                let all = b.solve(&o);
                let mut seen = std::collections::HashSet::new();
                for (i, p) in ps.iter().enumerate() {
                    let one = Batch::of(std::slice::from_ref(p)).solve(&o);
                    let what = format!("m={m} k={k} shared={shared} #{i}");
                    assert_same_bits(&row(&all, i, m, k), &one, &what);
                    seen.insert(all.status[i]);
                }
                assert!(
                    seen.len() >= if k == 0 || shared { 4 } else { 6 },
                    "{seen:?}"
                );
                // f32: the same kernel with twice the lanes
                let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
                let (v, n, mass, g, e) = (f(&b.v), f(&b.n), f(&b.mass), f(&b.g), f(&b.e));
                let scene = scene_of(m, k, false, &mass, &g, &n, &e);
                let all = solve(&scene, &operand(&v, m), &o).unwrap();
                for i in 0..ps.len() {
                    let r = |a: &[f32], w: usize| a[i * w..(i + 1) * w].to_vec();
                    let (mi, gi, ni, ei) = (r(&mass, m), r(&g, k * m), r(&n, m), r(&e, 1));
                    let s1 = scene_of(m, k, false, &mi, &gi, &ni, &ei);
                    let one = solve(&s1, &operand(&r(&v, m), m), &o).unwrap();
                    assert_same_bits(&row(&all, i, m, k), &one, &format!("f32 #{i}"));
                }
            }
        }
    }
}

/// Results too large for the caches are streamed past them, whole lines at a time, when the
/// outputs start on lines (fresh ones do): the same bits as written with plain stores
/// (outputs a little off a line), whatever the impacts (every kind of `particle`, handed
/// back ones among them), in f64 and f32.
#[test]
fn streamed_results_are_the_plain_ones() {
    let mut rng = Rng(67);
    for (m, k) in [(6, 0), (6, 1), (3, 0), (8, 1)] {
        let kinds: Vec<Problem> = (0..211)
            .map(|i| particle(&mut rng, m, k, (i * 7 + m as u64) % 20))
            .collect();
        let per = (2 * m + 4) * 8 + 1;
        let n = carom::STREAM_BYTES / per + 1000;
        let ps: Vec<Problem> = (0..n).map(|i| kinds[i % kinds.len()].clone()).collect();
        let b = Batch::of(&ps);
        let o = opts(Method::Auto, Precision::Working);
        let fresh = b.solve(&o);
        assert_eq!(fresh.v.as_ptr() as usize % 64, 0, "fresh results on a line");
        assert_eq!(
            fresh.mu.as_ptr() as usize % 64,
            0,
            "fresh results on a line"
        );
        let v = Operand::new(&b.v, m).unwrap();
        let plain = off_lines(&b.scene(), &v, &o, n, m, k);
        assert_same_bits(&fresh, &plain, &format!("m={m} k={k}"));
        let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
        let (v, nn, mass, g, e) = (f(&b.v), f(&b.n), f(&b.mass), f(&b.g), f(&b.e));
        let scene = scene_of(m, k, false, &mass, &g, &nn, &e);
        let fresh = solve(&scene, &operand(&v, m), &o).unwrap();
        assert_eq!(fresh.v.as_ptr() as usize % 64, 0, "fresh results on a line");
        let plain = off_lines(&scene, &operand(&v, m), &o, n, m, k);
        assert_same_bits(&fresh, &plain, &format!("f32 m={m} k={k}"));
    }
}

/// A batch solved into outputs one entry off a line (written with plain stores).
fn off_lines<T: carom::Extend>(
    scene: &Scene<'_, T>,
    v: &Operand<'_, T>,
    o: &Options,
    n: usize,
    m: usize,
    k: usize,
) -> Outcome<T> {
    // Each output `len` entries of a vector, from one entry after a line on.
    let lens = [n * m, n * m, n, n * k, n, n];
    let mut backing: Vec<Vec<T>> = lens
        .iter()
        .map(|len| vec![T::default(); len + 64])
        .collect();
    let mut parts: Vec<&mut [T]> = backing
        .iter_mut()
        .zip(lens)
        .map(|(x, len)| {
            let skip = x.as_ptr().align_offset(64) + 1;
            &mut x[skip..skip + len]
        })
        .collect();
    let mut status = vec![0u8; n];
    let [pv, pdv, pmu, plam, pen, pco] = &mut parts[..] else {
        unreachable!("six outputs")
    };
    let out = carom::OutcomeMut {
        v: pv,
        dv: pdv,
        mu: pmu,
        lam: plam,
        status: &mut status,
        energy_error: pen,
        cond: pco,
    };
    assert_ne!(out.v.as_ptr() as usize % 64, 0usize);
    carom::solve_into(scene, v, o, out).unwrap();
    let [v, dv, mu, lam, energy_error, cond] = <[&mut [T]; 6]>::try_from(parts)
        .ok()
        .unwrap()
        .map(|x| Lines::from(x.to_vec()));
    Outcome {
        v,
        dv,
        mu,
        lam,
        status: status.into(),
        energy_error,
        cond,
    }
}

/// Velocities for one shared scene, of kinds picked by `kind`: benign, or the cases the
/// broadcast block must flag or hand back exactly as the per-impact path does.
fn shared_velocity(rng: &mut Rng, p: &Problem, kind: usize) -> Vec<f64> {
    let m = p.m;
    let s = 1.0 + 0.5 * rng.uniform();
    let mut v: Vec<f64> = p.v.iter().map(|x| x * s).collect();
    match kind {
        0..=4 => {}
        5 => v.iter_mut().for_each(|x| *x = -*x), // separating
        6 => v[m - 1] = f64::NAN,
        7 => v.iter_mut().for_each(|x| *x = 0.0),
        8 => v.iter_mut().for_each(|x| *x *= 2f64.powi(-1000)), // scaling handed back
        9 => v.iter_mut().for_each(|x| *x *= 2f64.powi(990)),
        10 => v.iter_mut().for_each(|x| *x *= 2f64.powi(-600)),
        11 if p.k > 0 => {
            // inadmissible: a component along the first row's metric direction
            for (t, x) in v.iter_mut().enumerate() {
                *x += 1e-3 * p.g[t];
            }
        }
        12 => {
            // grazing: n·v tiny against |n||v| (the turned reflection)
            let nv: f64 = p.n.iter().zip(&v).map(|(a, b)| a * b).sum();
            let nn: f64 = p.n.iter().map(|x| x * x).sum();
            let vv: f64 = v.iter().map(|x| x * x).sum();
            let c = (nv + 1e-9 * (nn * vv).sqrt()) / nn;
            for t in 0..m {
                v[t] -= c * p.n[t];
            }
        }
        _ => v[0] *= 1.0 + 1e-3,
    }
    v
}

#[test]
fn broadcast_blocks_give_the_bits_of_single_impacts() {
    let mut rng = Rng(71);
    for dense in [true, false] {
        for (m, k) in [
            (1, 0),
            (2, 1),
            (3, 0),
            (5, 2),
            (6, 1),
            (8, 3),
            (12, 4),
            (13, 2),
            (16, 5),
        ] {
            let p = random_problem(&mut rng, m, k, dense);
            let count = 77;
            let vs: Vec<f64> = (0..count)
                .flat_map(|j| shared_velocity(&mut rng, &p, (j * 5 + m) % 14))
                .collect();
            let es: Vec<f64> = (0..count).map(|j| (j % 5) as f64 / 4.0).collect();
            for per_impact_e in [false, true] {
                let e_shared = [p.e];
                let restitution = if per_impact_e {
                    operand(&es, 1)
                } else {
                    Operand::shared(&e_shared)
                };
                let scene = Scene {
                    m,
                    k,
                    mass: if dense {
                        Mass::Dense(Operand::shared(&p.mass))
                    } else {
                        Mass::Diagonal(Operand::shared(&p.mass))
                    },
                    bilateral: if k > 0 {
                        Some(Operand::shared(&p.g))
                    } else {
                        None
                    },
                    normal: Operand::shared(&p.n),
                    restitution,
                };
                for o in [
                    Options::default(),
                    opts(Method::Reflect, Precision::Working),
                ] {
                    let all = solve(&scene, &operand(&vs, m), &o).unwrap();
                    let mut seen = std::collections::HashSet::new();
                    for j in 0..count {
                        let e1 = [if per_impact_e { es[j] } else { p.e }];
                        let one_scene = Scene {
                            restitution: Operand::shared(&e1),
                            ..scene
                        };
                        let one =
                            solve(&one_scene, &operand(&vs[j * m..(j + 1) * m], m), &o).unwrap();
                        assert_same_bits(
                            &row(&all, j, m, k),
                            &one,
                            &format!("dense={dense} m={m} k={k} e/impact={per_impact_e} #{j}"),
                        );
                        seen.insert(all.status[j]);
                    }
                    assert!(seen.len() >= if k == 0 { 3 } else { 4 }, "{seen:?}");
                }
            }
        }
    }
}

/// Recycled output memory holds stale values: every entry of every output asked for must
/// be written, on every path (particle blocks, their tails and hand-backs, broadcast
/// blocks, the general path, the comparison methods), for solved and flagged impacts.
#[test]
fn every_output_entry_is_written_over_garbage() {
    let mut rng = Rng(81);
    let garbage = |len: usize| vec![f64::from_bits(0x7ff8_dead_beef_0001); len];
    let mut cases: Vec<(Batch, bool)> = Vec::new();
    for (m, k, dense) in [(6, 0, false), (6, 1, false), (5, 2, false), (12, 4, true)] {
        cases.push((big_batch(&mut rng, 301, m, k, dense), false));
    }
    for (m, k, dense) in [(12, 4, true), (6, 1, false), (3, 0, false)] {
        cases.push((big_batch(&mut rng, 301, m, k, dense), true));
    }
    for (b, shared) in &cases {
        let (m, k) = (b.m, b.k);
        let p0 = random_problem(&mut rng, m, k, b.dense);
        let e0 = [p0.e];
        let scene = if *shared {
            Scene {
                m,
                k,
                mass: if b.dense {
                    Mass::Dense(Operand::shared(&p0.mass))
                } else {
                    Mass::Diagonal(Operand::shared(&p0.mass))
                },
                bilateral: (k > 0).then(|| Operand::shared(&p0.g)),
                normal: Operand::shared(&p0.n),
                restitution: Operand::shared(&e0),
            }
        } else {
            b.scene()
        };
        let v = Operand::new(&b.v, m).unwrap();
        let n = b.e.len();
        for method in [Method::Auto, Method::Schur, Method::Kkt] {
            for lean in [false, true] {
                let outputs = Outputs {
                    dv: !lean,
                    lam: !lean,
                    energy_error: !lean,
                    cond: lean,
                };
                let o = Options {
                    outputs,
                    ..opts(method, Precision::Working)
                };
                let want = solve(&scene, &v, &o).unwrap();
                let size = |on: bool, len: usize| if on { len } else { 0 };
                let mut got = Outcome {
                    v: garbage(n * m).into(),
                    dv: garbage(size(!lean, n * m)).into(),
                    mu: garbage(n).into(),
                    lam: garbage(size(!lean, n * k)).into(),
                    status: vec![0xee; n].into(),
                    energy_error: garbage(size(!lean, n)).into(),
                    cond: garbage(size(lean, n)).into(),
                };
                carom::solve_into(&scene, &v, &o, got.as_mut()).unwrap();
                assert_same_bits(
                    &got,
                    &want,
                    &format!("m={m} k={k} shared={shared} {method:?}"),
                );
            }
        }
    }
}

/// Small calls reuse a spare worker per thread: alternating kinds of single impacts (masses,
/// rows, methods, precisions, dtypes of the same shape) must not see each other's state.
#[test]
fn small_calls_of_mixed_kinds_match_their_batches() {
    let mut rng = Rng(91);
    let kinds = [
        (5, 0, false),
        (5, 2, true),
        (5, 1, false),
        (3, 2, true),
        (5, 2, false),
    ];
    let batches: Vec<Batch> = kinds
        .iter()
        .map(|&(m, k, dense)| big_batch(&mut rng, 40, m, k, dense))
        .collect();
    let methods = [
        opts(Method::Auto, Precision::Working),
        opts(Method::Schur, Precision::Working),
        opts(Method::Reflect, Precision::Extended),
        opts(Method::Kkt, Precision::Working),
    ];
    let whole: Vec<Vec<Outcome<f64>>> = batches
        .iter()
        .map(|b| methods.iter().map(|o| b.solve(o)).collect())
        .collect();
    // one method at a time, so that kinds of the same size follow each other closely
    for (oi, o) in methods.iter().enumerate() {
        for i in 0..40 {
            for (bi, b) in batches.iter().enumerate() {
                let (m, k) = (b.m, b.k);
                let mass_len = b.mass.len() / 40;
                let one = Batch {
                    v: b.v[i * m..(i + 1) * m].to_vec(),
                    n: b.n[i * m..(i + 1) * m].to_vec(),
                    mass: b.mass[i * mass_len..(i + 1) * mass_len].to_vec(),
                    g: b.g[i * k * m..(i + 1) * k * m].to_vec(),
                    e: vec![b.e[i]],
                    m,
                    k,
                    dense: b.dense,
                };
                assert_same_bits(
                    &one.solve(o),
                    &row(&whole[bi][oi], i, m, k),
                    &format!("kind {bi} method {oi} impact {i}"),
                );
            }
        }
    }
}

// ------------------------------------------------------------------------------------------
// The batch-major general kernel (dense masses, point masses with k ≥ 2) against one
// impact at a time

/// An impact with a dense `M` (or point masses) of a kind picked by `kind`: benign (of
/// varied conditioning), or one of the cases the block kernel must flag or hand back exactly
/// as the per-impact path does. `big` is the exponent of the huge and tiny scalings (600 for
/// f64, 100 for f32), `edge` one near the end of the range, where scaling takes more than one
/// multiply (1010, 124).
fn block_impact(
    rng: &mut Rng,
    (m, k, dense): (usize, usize, bool),
    kind: u64,
    big: i32,
    edge: i32,
) -> Problem {
    let mut p = random_problem(rng, m, k, dense);
    let last = p.mass.len() - 1;
    let two = |e: i32| 2f64.powi(e);
    let sign = rng.uniform() > 0.0;
    let big = if sign { big } else { -big };
    let edge = if sign { edge } else { -edge };
    match kind {
        0..=3 => {}
        4 | 5 => {
            // M = D M D with D a diagonal of powers of two: exactly symmetric, conditioned
            // from mild to awful
            let span = if kind == 4 { 6.0 } else { 30.0 };
            let d: Vec<f64> = (0..m)
                .map(|_| two((span * rng.uniform()).round() as i32))
                .collect();
            for i in 0..m {
                if !dense {
                    p.mass[i] *= d[i] * d[i];
                    continue;
                }
                for j in 0..m {
                    p.mass[i * m + j] *= d[i] * d[j];
                }
            }
        }
        6 => p.n.iter_mut().for_each(|x| *x = -*x), // separating
        7 => p.mass[last] = -1.0,                   // not positive definite
        8 if m > 1 && dense => p.mass[1] += 1e-3,   // not symmetric
        8 => p.mass[0] = 0.0,
        9 => p.v[0] = f64::INFINITY,
        10 => p.e = f64::NAN,
        11 => p.mass[last / 2] = f64::NAN,
        12 => p.mass.iter_mut().for_each(|x| *x *= two(big)),
        13 => p.n.iter_mut().for_each(|x| *x *= two(big)),
        14 => p.v.iter_mut().for_each(|x| *x *= two(big)),
        15 => {
            // grazing: n·v tiny against |n||v| (the turned reflection of `reflection_size`)
            let nv: f64 = p.n.iter().zip(&p.v).map(|(a, b)| a * b).sum();
            let vv: f64 = p.v.iter().map(|x| x * x).sum();
            let s = (nv - 1e-9 * vv.sqrt()) / vv;
            for i in 0..m {
                p.n[i] -= s * p.v[i];
            }
        }
        16 => p.n.iter_mut().for_each(|x| *x = 0.0), // degenerate
        17 if !dense => p.mass[m - 1] = f64::from_bits(1), // the least subnormal mass
        17 => {
            // a zero row and column: singular M
            for i in 0..m {
                p.mass[i * m + m - 1] = 0.0;
                p.mass[(m - 1) * m + i] = 0.0;
            }
        }
        18 => p.e = 0.0,
        19 => p.v.iter_mut().for_each(|x| *x *= two(3 * big / 2)),
        20 if k >= 1 => {
            // the normal nearly in the span of G's rows: cond huge (Auto escalates) or
            // degenerate
            let eps = if rng.uniform() > 0.0 { 1e-9 } else { 1e-17 };
            for i in 0..m {
                p.n[i] = p.g[i] - 0.5 * p.g[(k - 1) * m + i] + eps * p.n[i];
            }
        }
        21 if k >= 1 => p.v[0] += 1e-3, // inadmissible
        22 if k >= 1 => p.g.iter_mut().for_each(|x| *x *= two(big)),
        23 if k >= 1 => {
            let t = m * (k - 1);
            p.g[t..t + m].iter_mut().for_each(|x| *x *= two(big));
        }
        24 if k >= 2 => {
            // nearly (or exactly) dependent rows
            let eps = [1e-9, 1e-15, 0.0][(rng.next_u64() % 3) as usize];
            for i in 0..m {
                p.g[m + i] = p.g[i] * 3.0 + eps * p.g[m + i];
            }
        }
        25 if k >= 1 => p.g[..m].iter_mut().for_each(|x| *x = 0.0), // a zero row
        26 => p.mass[last] = 0.0,
        27 if !dense => p.mass[0] *= two(-40),
        27 => {
            // a tiny diagonal block: huge mass ratios
            for i in 0..m {
                p.mass[i * m] *= two(-20);
                p.mass[i] *= two(-20);
            }
        }
        28 => p.v[m - 1] = -0.0,
        29 if m >= 3 => {
            // M = 2I and coordinates 0 and m-1 alike in G and n: rows of A tie exactly (the
            // Powell-Reid order keeps ties in place)
            p.mass.iter_mut().for_each(|x| *x = 0.0);
            for i in 0..m {
                p.mass[if dense { i * m + i } else { i }] = 2.0;
            }
            for t in 0..k {
                p.g[t * m + m - 1] = p.g[t * m];
            }
            p.n[m - 1] = p.n[0];
            let gm = g_matrix(&p);
            let mut v = DVector::from_column_slice(&p.v);
            if k > 0 {
                let ggt = (&gm * gm.transpose()).try_inverse().unwrap();
                for _ in 0..3 {
                    v = &v - gm.transpose() * (&ggt * (&gm * &v));
                }
            }
            p.v = v.as_slice().to_vec();
            let nv: f64 = p.n.iter().zip(&p.v).map(|(a, b)| a * b).sum();
            if nv > 0.0 {
                p.n.iter_mut().for_each(|x| *x = -*x);
            }
        }
        30 => p.v.iter_mut().for_each(|x| *x *= two(edge)),
        31 => p.n.iter_mut().for_each(|x| *x *= two(edge)),
        32 => {
            // each operand in range, but μ's scaling back out of one multiply's reach
            p.mass.iter_mut().for_each(|x| *x *= two(big));
            p.n.iter_mut().for_each(|x| *x *= two(-big));
        }
        33 if k >= 1 => p.g[..m].iter_mut().for_each(|x| *x *= two(edge)),
        _ => p.mass.iter_mut().for_each(|x| *x *= two(-big)),
    }
    p
}

#[test]
fn dense_blocks_give_the_bits_of_single_impacts() {
    let mut rng = Rng(101);
    let sizes = (1..=13).chain([31, 32, 33]);
    let mut dims = Vec::new();
    for m in sizes {
        for k in 0..=4usize.min(m - 1) {
            dims.push((m, k, true));
            // point masses take the block with two rows or more
            if k >= 2 {
                dims.push((m, k, false));
            }
        }
    }
    dims.push((32, 6, true));
    dims.push((32, 6, false));
    let kinds = 34;
    for &(m, k, dense) in &dims {
        let count = if m > 16 { 91 } else { 203 };
        let width = if dense { m * m } else { m };
        let ps: Vec<Problem> = (0..count)
            .map(|i| {
                block_impact(
                    &mut rng,
                    (m, k, dense),
                    (i * 7 + m as u64) % kinds,
                    600,
                    1010,
                )
            })
            .collect();
        let b = Batch::of(&ps);
        for method in [Method::Auto, Method::Reflect] {
            let o = opts(method, Precision::Working);
            let all = b.solve(&o);
            let mut seen = std::collections::HashSet::new();
            for (i, p) in ps.iter().enumerate() {
                let one = Batch::of(std::slice::from_ref(p)).solve(&o);
                let what = format!("m={m} k={k} dense={dense} #{i}");
                assert_same_bits(&row(&all, i, m, k), &one, &what);
                seen.insert(all.status[i]);
            }
            assert!(seen.len() >= if k == 0 { 5 } else { 7 }, "{seen:?}");
        }
        // f32: the same kernel with twice the lanes
        let ps: Vec<Problem> = (0..count)
            .map(|i| {
                let kind = (i * 7 + m as u64 + 11) % kinds;
                block_impact(&mut rng, (m, k, dense), kind, 100, 124)
            })
            .collect();
        let b = Batch::of(&ps);
        let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
        let (v, n, mass, g, e) = (f(&b.v), f(&b.n), f(&b.mass), f(&b.g), f(&b.e));
        let scene = scene_of(m, k, dense, &mass, &g, &n, &e);
        for method in [Method::Auto, Method::Reflect] {
            let o = opts(method, Precision::Working);
            let all = solve(&scene, &operand(&v, m), &o).unwrap();
            let mut seen = std::collections::HashSet::new();
            for i in 0..ps.len() {
                let r = |a: &[f32], w: usize| a[i * w..(i + 1) * w].to_vec();
                let (mi, gi, ni, ei) = (r(&mass, width), r(&g, k * m), r(&n, m), r(&e, 1));
                let s1 = scene_of(m, k, dense, &mi, &gi, &ni, &ei);
                let one = solve(&s1, &operand(&r(&v, m), m), &o).unwrap();
                let what = format!("f32 m={m} k={k} dense={dense} #{i}");
                assert_same_bits(&row(&all, i, m, k), &one, &what);
                seen.insert(all.status[i]);
            }
            assert!(seen.len() >= if k == 0 { 5 } else { 6 }, "f32 {seen:?}");
        }
    }
}

/// A large broadcast batch (many chunks, its outputs' lines asked for ahead of the blocks,
/// more than the caches hold) gives the bits of the same impacts in small batches: every
/// output, whichever are asked for, on one thread and on two, with flagged and handed-back
/// impacts among them.
#[test]
fn large_broadcasts_are_the_bits_of_small_batches() {
    let mut rng = Rng(97);
    let (m, k) = (12, 4);
    let p = random_problem(&mut rng, m, k, true);
    let count = 70_001; // > 16 MiB of outputs; not a multiple of the chunks or lanes
    let vs: Vec<f64> = (0..count)
        .flat_map(|j| shared_velocity(&mut rng, &p, (j * 5) % 14))
        .collect();
    let e = [p.e];
    let scene = Scene {
        m,
        k,
        mass: Mass::Dense(Operand::shared(&p.mass)),
        bilateral: Some(Operand::shared(&p.g)),
        normal: Operand::shared(&p.n),
        restitution: Operand::shared(&e),
    };
    let piece = 1000;
    let base = Options {
        threads: 1,
        ..Options::default()
    };
    let small: Vec<Outcome<f64>> = vs
        .chunks(piece * m)
        .map(|c| solve(&scene, &operand(c, m), &base).unwrap())
        .collect();
    for threads in [1, 2] {
        for lean in [false, true] {
            let mut o = Options { threads, ..base };
            if lean {
                o.outputs.dv = false;
                o.outputs.cond = false;
            }
            let all = solve(&scene, &operand(&vs, m), &o).unwrap();
            assert_eq!(all.dv.is_empty(), lean);
            let mut seen = std::collections::HashSet::new();
            for j in 0..count {
                let mut want = row(&small[j / piece], j % piece, m, k);
                if lean {
                    want.dv = Lines::default();
                    want.cond = Lines::default();
                }
                let got = row(&all, j, m, k);
                assert_same_bits(&got, &want, &format!("threads={threads} lean={lean} #{j}"));
                seen.insert(all.status[j]);
            }
            assert!(seen.len() >= 4, "{seen:?}");
        }
    }
}

/// A shared geometry too ill-conditioned for the working precision: under `Method::Auto`
/// the broadcast batch solves its impacts again in twice the precision against the
/// geometry factored once in it, and gets the bits of the same impacts solved one at a
/// time (each escalated through the per-impact path) — in float32 (to float64) and
/// float64 (to double-double).
#[test]
fn escalated_broadcasts_are_the_bits_of_single_impacts() {
    macro_rules! check {
        ($t:ty, $ratio:expr) => {{
            let mut rng = Rng(113);
            let (m, k) = (6, 0);
            let mut mass = vec![0.0 as $t; m * m];
            for i in 0..m {
                mass[i * m + i] = 1.0 + rng.uniform() as $t;
            }
            // Two nearly dependent coordinates: cond ~ ratio / 2 > 1/√ε (a mass ratio alone
            // would not count).
            (mass[0], mass[m + 1]) = (1.0, 1.0);
            mass[1] = 1.0 - 1.0 / $ratio;
            mass[m] = 1.0 - 1.0 / $ratio;
            let n: Vec<$t> = (0..m).map(|_| rng.uniform() as $t - 0.5).collect();
            let count = 300;
            let mut vs: Vec<$t> = (0..count * m).map(|_| rng.uniform() as $t - 0.5).collect();
            for r in vs.chunks_mut(m) {
                // approaching: n·v < 0
                if r.iter().zip(&n).map(|(a, b)| a * b).sum::<$t>() > 0.0 {
                    r.iter_mut().for_each(|x| *x = -*x);
                }
            }
            vs[7 * m] = <$t>::NAN;
            vs[9 * m..10 * m].iter_mut().for_each(|x| *x = -*x);
            let e = [1.0 as $t];
            let scene = Scene {
                m,
                k,
                mass: Mass::Dense(Operand::shared(&mass)),
                bilateral: None,
                normal: Operand::shared(&n),
                restitution: Operand::shared(&e),
            };
            let o = Options::default();
            let all = solve(&scene, &operand(&vs, m), &o).unwrap();
            let mut escalated = 0;
            for j in 0..count {
                let one = solve(&scene, &operand(&vs[j * m..(j + 1) * m], m), &o).unwrap();
                let what = format!("{} #{j}", stringify!($t));
                assert_same_bits(&row(&all, j, m, k), &one, &what);
                if all.status[j] == Status::Ok as u8 && all.cond[j] * <$t>::EPSILON.sqrt() > 1.0 {
                    escalated += 1;
                }
            }
            let mut hist = [0usize; 8];
            all.status.iter().for_each(|&s| hist[s as usize] += 1);
            assert!(
                escalated > count / 4,
                "{} escalated: {escalated} {hist:?} {:?}",
                stringify!($t),
                &all.cond[..6]
            );
            assert!(all.status.iter().any(|&s| s != Status::Ok as u8));
        }};
    }
    check!(f32, 4e4);
    check!(f64, 1e11);
}

/// `data`'s rows of `len` entries, each followed by `gap` NaNs (the rest of a wider array).
fn padded(data: &[f64], len: usize, gap: usize) -> Vec<f64> {
    data.chunks(len.max(1))
        .flat_map(|r| r.iter().copied().chain(std::iter::repeat_n(f64::NAN, gap)))
        .collect()
}

/// The rows of `padded(.., len, gap)` read in place.
fn strided(data: &[f64], len: usize, gap: usize) -> Operand<'_, f64> {
    // SAFETY: row `i` is `data[i·(len + gap)..][..len]`, borrowed for the operand's life.
    unsafe { Operand::from_raw_parts(data.as_ptr(), data.len() / (len + gap), len, len + gap) }
}

/// Rows read in place at a stride (NumPy views of some columns of a larger array) give the
/// bits of the same rows one after another, on every path: particle, dense and broadcast
/// blocks with their tails and hand-backs, the general path; the gaps (NaN) never read.
#[test]
fn strided_operands_give_the_bits_of_contiguous_ones() {
    let mut rng = Rng(83);
    for (m, k, dense) in [
        (6, 0, false),
        (6, 1, false),
        (3, 2, false),
        (12, 4, true),
        (5, 0, true),
    ] {
        let b = big_batch(&mut rng, 203, m, k, dense);
        let ml = if dense { m * m } else { m };
        let (v, n, mass, g, e) = (
            padded(&b.v, m, 3),
            padded(&b.n, m, 1),
            padded(&b.mass, ml, 5),
            padded(&b.g, k * m, 2),
            padded(&b.e, 1, 1),
        );
        let scene = Scene {
            m,
            k,
            mass: if dense {
                Mass::Dense(strided(&mass, ml, 5))
            } else {
                Mass::Diagonal(strided(&mass, ml, 5))
            },
            bilateral: (k > 0).then(|| strided(&g, k * m, 2)),
            normal: strided(&n, m, 1),
            restitution: strided(&e, 1, 1),
        };
        for o in [
            Options::default(),
            opts(Method::Reflect, Precision::Extended),
            opts(Method::Schur, Precision::Working),
        ] {
            let want = b.solve(&o);
            let got = solve(&scene, &strided(&v, m, 3), &o).unwrap();
            assert_same_bits(&got, &want, &format!("m={m} k={k} dense={dense} {o:?}"));
            assert!(got.status.contains(&(Status::Ok as u8)));
            // Shared geometry, velocities at a stride (the broadcast blocks).
            let p = Batch::of(&[random_problem(&mut rng, m, k, dense)]);
            let shared = p.scene();
            let want = solve(&shared, &operand(&b.v, m), &o).unwrap();
            let got = solve(&shared, &strided(&v, m, 3), &o).unwrap();
            assert_same_bits(&got, &want, &format!("shared m={m} k={k} dense={dense}"));
        }
    }
}
