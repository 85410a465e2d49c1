//! The numerical contracts of `carom::solve` on every path (per impact, the particle, dense
//! and broadcast kernels, every method and precision, `f32` and `f64`): an `Ok` impact has
//! every output finite, a result that does not fit the storage type is `Status::Overflow`
//! (with `v` unchanged), one that does fit is solved; and `cond` (with it `Method::Auto`'s
//! escalation) depends on the problem, not on how `M` is given.

use super::common::{Problem, Rng};
use carom::{impact_map, solve, Batch, Mass, Method, Operand, Options, Outcome, Precision, Status};
use nalgebra::DMatrix;

/// The storage types, through the public API alone.
trait Store: Copy + PartialEq + std::fmt::Debug + 'static {
    const EPS: f64;
    const ZERO: Self;
    fn of(x: f64) -> Self;
    fn get(self) -> f64;
    fn solve(batch: &Batch<'_, Self>, v: &Operand<'_, Self>, opts: &Options) -> Outcome<Self>;
}

macro_rules! store {
    ($t:ty) => {
        impl Store for $t {
            const EPS: f64 = <$t>::EPSILON as f64;
            const ZERO: Self = 0.0;
            fn of(x: f64) -> Self {
                x as $t
            }
            fn get(self) -> f64 {
                self as f64
            }
            fn solve(
                batch: &Batch<'_, Self>,
                v: &Operand<'_, Self>,
                opts: &Options,
            ) -> Outcome<Self> {
                solve(batch, v, opts).unwrap()
            }
        }
    };
}
store!(f32);
store!(f64);

/// How a batch is laid out, and so which path solves it.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Layout {
    /// One impact: the per-impact path.
    Single,
    /// `count` impacts with their own operands: the particle or dense kernel in blocks.
    PerImpact,
    /// `count` velocities against shared `M`, `G`, `n`: the broadcast kernel.
    Shared,
}

const LAYOUTS: [Layout; 3] = [Layout::Single, Layout::PerImpact, Layout::Shared];

/// One impact's results.
#[derive(Debug)]
struct One<T> {
    v: Vec<T>,
    dv: Vec<T>,
    mu: T,
    lam: Vec<T>,
    status: u8,
    energy_error: T,
    cond: T,
}

/// Solve `p` in storage type `T`: alone, or as impact 3 of a batch of 37 whose other
/// impacts are `filler` (shared: `p`'s own `M`, `G`, `n` and `v · 2^-60`); returns impact
/// 3's results (or the only one's) and the others' statuses.
fn solve_in<T: Store>(
    p: &Problem,
    filler: &Problem,
    layout: Layout,
    opts: &Options,
) -> (One<T>, Vec<u8>) {
    let c = |x: &[f64]| -> Vec<T> { x.iter().map(|&y| T::of(y)).collect() };
    let (m, k) = (p.m, p.k);
    let count = if layout == Layout::Single { 1 } else { 37 };
    let at = if layout == Layout::Single { 0 } else { 3 };
    let shared = layout == Layout::Shared;
    let small = Problem {
        v: p.v.iter().map(|x| x * 2f64.powi(-60)).collect(),
        ..p.clone()
    };
    let filler = if shared { &small } else { filler };
    let pick = |j: usize| if j == at { p } else { filler };
    let cat = |f: &dyn Fn(&Problem) -> &[f64]| -> Vec<T> {
        (0..count).flat_map(|j| c(f(pick(j)))).collect()
    };
    let (mass, g, n) = if shared {
        (c(&p.mass), c(&p.g), c(&p.n))
    } else {
        (cat(&|q| &q.mass), cat(&|q| &q.g), cat(&|q| &q.n))
    };
    let v = cat(&|q| &q.v);
    let e: Vec<T> = (0..count).map(|j| T::of(pick(j).e)).collect();
    fn op<T>(x: &[T], len: usize, shared: bool) -> Operand<'_, T> {
        if shared {
            Operand::shared(x)
        } else {
            Operand::new(x, len).unwrap()
        }
    }
    let batch = Batch {
        m,
        k,
        mass: if p.dense {
            Mass::Dense(op(&mass, m * m, shared))
        } else {
            Mass::Diagonal(op(&mass, m, shared))
        },
        bilateral: (k > 0).then(|| op(&g, k * m, shared)),
        normal: op(&n, m, shared),
        restitution: Operand::new(&e, 1).unwrap(),
    };
    let out = T::solve(&batch, &Operand::new(&v, m).unwrap(), opts);
    let rest = (0..count)
        .filter(|&j| j != at)
        .map(|j| out.status[j])
        .collect();
    let take = |x: &[T], w: usize| x[at * w..(at + 1) * w].to_vec();
    let one = One {
        v: take(&out.v, m),
        dv: take(&out.dv, m),
        mu: out.mu[at],
        lam: take(&out.lam, k),
        status: out.status[at],
        energy_error: out.energy_error[at],
        cond: out.cond[at],
    };
    (one, rest)
}

/// Every method and precision the storage type offers.
fn options<T: 'static>() -> Vec<Options> {
    let f64_store = std::any::TypeId::of::<T>() == std::any::TypeId::of::<f64>();
    let mut all = vec![];
    for method in [Method::Auto, Method::Reflect, Method::Schur, Method::Kkt] {
        for precision in [Precision::Working, Precision::Extended] {
            let comparison = matches!(method, Method::Schur | Method::Kkt);
            if comparison && precision == Precision::Extended && f64_store {
                continue; // double-double is for the reflection only
            }
            for threads in [1, 2] {
                all.push(Options {
                    method,
                    precision,
                    threads,
                    ..Options::default()
                });
            }
        }
    }
    all
}

/// A benign impact to fill the batches with.
fn benign(m: usize, k: usize, dense: bool) -> Problem {
    let mut mass = if dense {
        vec![0.0; m * m]
    } else {
        vec![0.0; m]
    };
    for i in 0..m {
        mass[if dense { i * m + i } else { i }] = 1.0 + 0.25 * i as f64;
    }
    // G e_{m-1-j} rows: v with zeros there is admissible.
    let mut g = vec![0.0; k * m];
    for j in 0..k {
        g[j * m + m - 1 - j] = 1.0;
    }
    let mut v = vec![0.0; m];
    v[0] = 1.0;
    let mut n = vec![0.5; m];
    n[0] = -1.0;
    Problem {
        m,
        k,
        dense,
        mass,
        g,
        n,
        v,
        e: 1.0,
    }
}

fn all_finite<T: Store>(out: &One<T>) -> bool {
    let fin = |x: &[T]| x.iter().all(|y| y.get().is_finite());
    fin(&out.v) && fin(&out.dv) && fin(&out.lam) && fin(&[out.mu, out.energy_error, out.cond])
}

/// Impact `p` on every path, method and precision comes back `expected`: if `Ok`, with
/// every output finite and `v⁺`, `Δv` as given (to a few ulps of `|v|`); if flagged, with
/// `v` unchanged and everything else zero. The impacts around it stay `Ok`.
fn check<T: Store>(p: &Problem, expected: Status, want: Option<(&[f64], &[f64])>) {
    let filler = benign(p.m, p.k, p.dense);
    let size = p.v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let tol = 64.0 * T::EPS * size;
    for layout in LAYOUTS {
        for opts in options::<T>() {
            let (out, rest) = solve_in::<T>(p, &filler, layout, &opts);
            let what = format!("{layout:?} {opts:?}");
            assert_eq!(out.status, expected as u8, "{what}: status");
            assert!(
                rest.iter().all(|&s| s == Status::Ok as u8),
                "{what}: {rest:?}"
            );
            assert!(all_finite(&out), "{what}: {out:?}");
            if expected == Status::Ok {
                let (vp, dv) = want.unwrap();
                for i in 0..p.m {
                    let near = |a: T, b: f64| (a.get() - b).abs() <= tol;
                    assert!(near(out.v[i], vp[i]), "{what}: v⁺ {:?} vs {vp:?}", out.v);
                    assert!(near(out.dv[i], dv[i]), "{what}: Δv {:?} vs {dv:?}", out.dv);
                }
            } else {
                let v: Vec<T> = p.v.iter().map(|&x| T::of(x)).collect();
                assert_eq!(out.v, v, "{what}: v changed");
                assert!(out.dv.iter().all(|&x| x == T::ZERO), "{what}: {out:?}");
                assert!(out.lam.iter().all(|&x| x == T::ZERO), "{what}: {out:?}");
                assert!(out.mu == T::ZERO && out.cond == T::ZERO, "{what}: {out:?}");
                assert!(out.energy_error == T::ZERO, "{what}: {out:?}");
            }
        }
    }
}

/// One coordinate, `v = big`, `M = 3.51`, `n = −0.048`: reversed by `e = 1`, `Δv = −2 big`
/// (and `μ` beyond it) do not fit; with `M = 0.001` and `e = 0` or `½`, `Δv` and `μ` fit and
/// the impact is solved (the kernels' scaling keeps every intermediate in range).
#[test]
fn a_velocity_near_the_largest_number_overflows_only_when_its_results_do() {
    for (big, f32_store) in [(1e308, false), (2e38, true)] {
        for dense in [true, false] {
            let mut p = Problem {
                m: 1,
                k: 0,
                dense,
                mass: vec![3.51],
                g: vec![],
                n: vec![-0.048],
                v: vec![big],
                e: 1.0,
            };
            let run = |p: &Problem, s, want: Option<(&[f64], &[f64])>| {
                if f32_store {
                    check::<f32>(p, s, want)
                } else {
                    check::<f64>(p, s, want)
                }
            };
            run(&p, Status::Overflow, None);
            // v⁺ = −e v, Δv = −(1 + e) v; μ = (1 + e) n v m / n² = −(1 + e) v m / 0.048.
            p.mass = vec![0.001];
            for e in [0.0, 0.5] {
                p.e = e;
                let (vp, dv) = ([-e * big], [-(1.0 + e) * big]);
                let p = if dense { p.as_dense() } else { p.clone() };
                run(&p, Status::Ok, Some((&vp, &dv)));
            }
        }
    }
}

/// An overflow inside the kernels' lanes, not only in the per-impact path (a `v` the
/// kernels scale by one exact multiply): `M = diag(1, 2^-80)`, `n = (1, 2^-40)`,
/// `v = (−2^995, 0)` gives `Δv₂ = (1 + e) 2^995 · 2^40 / 2`; with `v = (−2^975, 0)` it fits.
#[test]
fn an_overflow_in_the_block_kernels_is_flagged() {
    for dense in [true, false] {
        for k in [0, 1, 2] {
            let m = 2 + k;
            let mut p = benign(m, k, false);
            p.mass[0] = 1.0;
            p.mass[1] = 2f64.powi(-80);
            p.n[0] = 1.0;
            p.n[1] = 2f64.powi(-40);
            p.v = vec![0.0; m];
            p.v[0] = -2f64.powi(995);
            let p = if dense { p.as_dense() } else { p };
            check::<f64>(&p, Status::Overflow, None);
            let mut q = p.clone();
            q.v[0] = -2f64.powi(975);
            let filler = benign(m, k, dense);
            for layout in LAYOUTS {
                let (out, _) = solve_in::<f64>(&q, &filler, layout, &Options::default());
                assert_eq!(out.status, Status::Ok as u8, "{layout:?}");
                assert!(all_finite(&out), "{layout:?}: {out:?}");
                // Δv₂ ≈ 2^975 · 2^40 (1 + e) / 2 · (1 + 2^-80 · …)
                let want = 2f64.powi(975 + 40);
                assert!(
                    (out.dv[1] / want - 1.0).abs() < 1e-12,
                    "{layout:?}: {out:?}"
                );
            }
        }
    }
}

/// The particle kernel's own lanes (operands in its unscaled safe range) under a
/// restitution far outside `[0, 1]` (refused by the Python layer, not by the core): the
/// jump overflows there, and is flagged rather than returned.
#[test]
fn the_particle_kernel_flags_what_overflows_in_its_lanes() {
    for k in [0, 1] {
        let mut p = benign(3, k, false);
        p.v = vec![2f64.powi(150), 0.0, 0.0];
        p.n[0] = -1.0;
        p.e = 2f64.powi(1000);
        let filler = benign(3, k, false);
        let (out, rest) = solve_in::<f64>(&p, &filler, Layout::PerImpact, &Options::default());
        assert_eq!(out.status, Status::Overflow as u8, "{out:?}");
        assert_eq!(out.v, p.v);
        assert!(rest.iter().all(|&s| s == Status::Ok as u8));
    }
}

/// A map with entries beyond the largest finite number is flagged (and is the identity):
/// here through a restitution far outside `[0, 1]` (refused by the Python layer, not by the
/// core), `P₂₁ = −(1 + e) (W n)₂ n₁ / nᵀWn = −(1 + e) 2^9`.
#[test]
fn an_overflowing_impact_map_is_flagged() {
    let mass = [1.0, 2f64.powi(-20)];
    let n = [1.0, 2f64.powi(-10)];
    for (e, status) in [(2f64.powi(1020), Status::Overflow), (1.0, Status::Ok)] {
        let e = [e];
        let batch = Batch {
            m: 2,
            k: 0,
            mass: Mass::Diagonal(Operand::shared(&mass)),
            bilateral: None,
            normal: Operand::shared(&n),
            restitution: Operand::shared(&e),
        };
        let (p, st) = impact_map(&batch, &Options::default()).unwrap();
        assert_eq!(st, vec![status as u8]);
        assert!(p.iter().all(|x| x.is_finite()), "{p:?}");
        if status != Status::Ok {
            assert_eq!(p, vec![1.0, 0.0, 0.0, 1.0]);
        }
    }
}

/// Point masses of ratio 10⁹ as `Mass::Diagonal` and as a diagonal `Mass::Dense`: the same
/// condition estimate (to a few ulps: the two factorisations round differently), 1
/// without bilateral rows, and no escalation (`Auto` gives `Reflect`'s bits) on any path.
#[test]
fn a_diagonal_mass_matrix_is_conditioned_as_its_point_masses() {
    let mut rng = Rng(7);
    for k in 0..4 {
        let m = 6;
        let mut p = benign(m, k, false);
        for i in 0..m {
            p.mass[i] = if i % 2 == 0 { 1.0 } else { 1e9 } * (1.0 + 0.1 * rng.uniform());
            p.n[i] = rng.uniform();
        }
        // v off the rows' coordinates (G e_{m-1-j} = 1) and approaching.
        for i in 0..m - k {
            p.v[i] = rng.uniform();
        }
        let nv: f64 = p.n.iter().zip(&p.v).map(|(a, b)| a * b).sum();
        if nv > 0.0 {
            p.v.iter_mut().for_each(|x| *x = -*x);
        }
        let d = p.as_dense();
        for layout in LAYOUTS {
            let what = format!("k = {k}, {layout:?}");
            let opt = |method| Options {
                method,
                ..Options::default()
            };
            let (diag, _) = solve_in::<f64>(&p, &benign(m, k, false), layout, &opt(Method::Auto));
            let (auto, _) = solve_in::<f64>(&d, &benign(m, k, true), layout, &opt(Method::Auto));
            let (refl, _) = solve_in::<f64>(&d, &benign(m, k, true), layout, &opt(Method::Reflect));
            assert_eq!(auto.status, Status::Ok as u8, "{what}");
            let (a, b) = (diag.cond, auto.cond);
            assert!(
                (a - b).abs() <= 8.0 * f64::EPSILON * a,
                "{what}: cond {a} vs {b}"
            );
            assert!(b < 1e3, "{what}: cond {b}");
            if k == 0 {
                assert_eq!(b, 1.0, "{what}");
            }
            let bits = |o: &One<f64>| {
                let mut x: Vec<u64> = o.v.iter().chain(&o.dv).map(|y| y.to_bits()).collect();
                x.extend(o.lam.iter().chain([&o.mu, &o.cond]).map(|y| y.to_bits()));
                x
            };
            assert_eq!(bits(&auto), bits(&refl), "{what}: escalated");
        }
    }
}

/// `M = Q diag(logspace(0, 12)) Qᵀ` is ill-conditioned whatever its diagonal scaling: its
/// condition estimate stays above `1/√ε` and `Auto` solves it again in twice the precision
/// (the bits of `Precision::Extended`) on every path.
#[test]
fn an_ill_conditioned_mass_matrix_still_escalates() {
    let mut rng = Rng(11);
    let (m, k) = (8, 2);
    let raw = DMatrix::from_fn(m, m, |_, _| rng.uniform());
    let q = raw.qr().q();
    let lam = DMatrix::from_diagonal(&nalgebra::DVector::from_fn(m, |i, _| {
        10f64.powf(12.0 * i as f64 / (m - 1) as f64)
    }));
    let mm = &q * lam * q.transpose();
    let mut p = benign(m, k, true);
    for i in 0..m {
        for j in 0..m {
            p.mass[i * m + j] = if j <= i { mm[(i, j)] } else { mm[(j, i)] };
        }
        p.n[i] = rng.uniform();
    }
    for i in 0..m - k {
        p.v[i] = rng.uniform();
    }
    let nv: f64 = p.n.iter().zip(&p.v).map(|(a, b)| a * b).sum();
    if nv > 0.0 {
        p.v.iter_mut().for_each(|x| *x = -*x);
    }
    let filler = benign(m, k, true);
    for layout in LAYOUTS {
        let opt = |method, precision| Options {
            method,
            precision,
            ..Options::default()
        };
        let (auto, _) =
            solve_in::<f64>(&p, &filler, layout, &opt(Method::Auto, Precision::Working));
        let (ext, _) = solve_in::<f64>(
            &p,
            &filler,
            layout,
            &opt(Method::Reflect, Precision::Extended),
        );
        assert_eq!(auto.status, Status::Ok as u8, "{layout:?}");
        assert!(
            auto.cond * f64::EPSILON.sqrt() > 1.0,
            "{layout:?}: {}",
            auto.cond
        );
        assert_eq!(auto.v, ext.v, "{layout:?}");
        assert_eq!(auto.dv, ext.dv, "{layout:?}");
        assert_eq!(auto.mu, ext.mu, "{layout:?}");
    }
}

/// Entries further apart than the exponent range carries: `v = (2^600, −0.1 · 2^-500)`
/// (f64; `(2^100, −0.1 · 2^-30)` for f32) against `n = (0, 1)`. Scaled to its largest entry,
/// `v₂` would fall below the normal numbers and lose its digits — the whole of `n·v`. Every
/// f64 path flags it `Underflow`; an f32 impact is solved in f64 where the core does so
/// (`Method::Auto`, `Precision::Extended`), reversing `v₂` exactly, and flagged elsewhere.
#[test]
fn entries_further_apart_than_the_range_carries_underflow() {
    fn run<T: Store>(big: f64, small: f64) {
        for (k, dense) in [(0, false), (0, true), (1, false), (2, false), (1, true)] {
            let m = 2 + k;
            let mut p = benign(m, k, dense);
            for i in 0..m {
                p.mass[if dense { i * m + i } else { i }] = 1.0;
            }
            p.v = vec![0.0; m];
            (p.v[0], p.v[1]) = (big, -small);
            p.n = vec![0.0; m];
            p.n[1] = 1.0;
            let filler = benign(m, k, dense);
            for layout in LAYOUTS {
                for opts in options::<T>() {
                    let wider = T::EPS > 1e-10
                        && (opts.method == Method::Auto || opts.precision == Precision::Extended);
                    let (out, rest) = solve_in::<T>(&p, &filler, layout, &opts);
                    let what = format!("k = {k}, dense {dense}, {layout:?} {opts:?}");
                    let v: Vec<T> = p.v.iter().map(|&x| T::of(x)).collect();
                    if wider {
                        assert_eq!(out.status, Status::Ok as u8, "{what}: {out:?}");
                        assert_eq!(out.v[0], v[0], "{what}");
                        assert_eq!(out.v[1], T::of(small), "{what}: {out:?}");
                    } else {
                        assert_eq!(out.status, Status::Underflow as u8, "{what}: {out:?}");
                        assert_eq!(out.v, v, "{what}: v changed");
                        assert!(out.mu == T::ZERO && out.dv.iter().all(|&x| x == T::ZERO));
                    }
                    // The shared layout's other impacts are this one's `v · 2^-60`: alike.
                    let others = if layout == Layout::Shared {
                        out.status
                    } else {
                        Status::Ok as u8
                    };
                    assert!(rest.iter().all(|&s| s == others), "{what}: {rest:?}");
                }
            }
        }
    }
    run::<f64>(2f64.powi(600), 0.1 * 2f64.powi(-500));
    run::<f32>(2f64.powi(100), 0.1 * 2f64.powi(-30));
}
