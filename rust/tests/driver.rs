//! The batch driver: the same bits whatever the thread count, chunking, outputs asked for,
//! output memory (garbage-filled, streamed or written with plain stores), operand strides
//! and call sizes; the impact map; exact power-of-two scaling.

use carom::{
    impact_map, solve, Batch, Lines, Mass, Method, Operand, Options, Outcome, Outputs, Precision,
    Status,
};
use nalgebra::{DMatrix, DVector};

use super::common::*;

fn big_batch(rng: &mut Rng, count: usize, m: usize, k: usize, dense: bool) -> Owned {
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
    Owned::of(&ps)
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
                let sub = Owned {
                    v: b.v[lo * m..hi * m].to_vec(),
                    n: b.n[lo * m..hi * m].to_vec(),
                    mass: b.mass[lo * b.mass.len() / 5000..hi * b.mass.len() / 5000].to_vec(),
                    g: b.g[lo * k * m..hi * k * m].to_vec(),
                    e: b.e[lo..hi].to_vec(),
                    ..Owned {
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
        let b = Owned::of(&ps);
        let (p, st) = impact_map(&b.batch(), &Options::default()).unwrap();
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
                &b.batch(),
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
        let b = Owned::of(&ps);
        let base = b.solve(&Options::default());
        let (sn, sm, sv) = (2f64.powi(300), 2f64.powi(-400), 2f64.powi(200));
        let scaled = Owned {
            v: b.v.iter().map(|x| x * sv).collect(),
            n: b.n.iter().map(|x| x * sn).collect(),
            mass: b.mass.iter().map(|x| x * sm).collect(),
            g: b.g.clone(),
            e: b.e.clone(),
            ..Owned {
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
        let b = Owned::of(&ps);
        let o = opts(Method::Auto, Precision::Working);
        let fresh = b.solve(&o);
        assert_eq!(fresh.v.as_ptr() as usize % 64, 0, "fresh results on a line");
        assert_eq!(
            fresh.mu.as_ptr() as usize % 64,
            0,
            "fresh results on a line"
        );
        let v = Operand::new(&b.v, m).unwrap();
        let plain = off_lines(&b.batch(), &v, &o, n, m, k);
        assert_same_bits(&fresh, &plain, &format!("m={m} k={k}"));
        let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
        let (v, nn, mass, g, e) = (f(&b.v), f(&b.n), f(&b.mass), f(&b.g), f(&b.e));
        let batch = borrowed(m, k, false, &mass, &g, &nn, &e);
        let fresh = solve(&batch, &operand(&v, m), &o).unwrap();
        assert_eq!(fresh.v.as_ptr() as usize % 64, 0, "fresh results on a line");
        let plain = off_lines(&batch, &operand(&v, m), &o, n, m, k);
        assert_same_bits(&fresh, &plain, &format!("f32 m={m} k={k}"));
    }
}

/// A batch solved into outputs one entry off a line (written with plain stores).
fn off_lines<T: carom::Storage>(
    batch: &Batch<'_, T>,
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
    carom::solve_into(batch, v, o, out).unwrap();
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

/// Recycled output memory holds stale values: every entry of every output asked for must
/// be written, on every path (particle blocks, their tails and hand-backs, broadcast
/// blocks, the general path, the comparison methods), for solved and flagged impacts.
#[test]
fn every_output_entry_is_written_over_garbage() {
    let mut rng = Rng(81);
    let garbage = |len: usize| vec![f64::from_bits(0x7ff8_dead_beef_0001); len];
    let mut cases: Vec<(Owned, bool)> = Vec::new();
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
        let batch = if *shared {
            Batch {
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
            b.batch()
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
                let want = solve(&batch, &v, &o).unwrap();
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
                carom::solve_into(&batch, &v, &o, got.as_mut()).unwrap();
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
    let batches: Vec<Owned> = kinds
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
                let one = Owned {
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
        let batch = Batch {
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
            let got = solve(&batch, &strided(&v, m, 3), &o).unwrap();
            assert_same_bits(&got, &want, &format!("m={m} k={k} dense={dense} {o:?}"));
            assert!(got.status.contains(&(Status::Ok as u8)));
            // Shared geometry, velocities at a stride (the broadcast blocks).
            let p = Owned::of(&[random_problem(&mut rng, m, k, dense)]);
            let shared = p.batch();
            let want = solve(&shared, &operand(&b.v, m), &o).unwrap();
            let got = solve(&shared, &strided(&v, m, 3), &o).unwrap();
            assert_same_bits(&got, &want, &format!("shared m={m} k={k} dense={dense}"));
        }
    }
}
