//! The batch-major general kernel (dense masses, point masses with `k ≥ 2`) against one
//! impact at a time.

use carom::{solve, Method, Precision};
use nalgebra::DVector;

use super::common::*;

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
            graze(&mut p);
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
        let b = Owned::of(&ps);
        for method in [Method::Auto, Method::Reflect] {
            let o = opts(method, Precision::Working);
            let seen = same_bits_as_alone(&b, &ps, &o, &format!("m={m} k={k} dense={dense}"));
            assert!(seen.len() >= if k == 0 { 5 } else { 7 }, "{seen:?}");
        }
        // f32: the same kernel with twice the lanes
        let ps: Vec<Problem> = (0..count)
            .map(|i| {
                let kind = (i * 7 + m as u64 + 11) % kinds;
                block_impact(&mut rng, (m, k, dense), kind, 100, 124)
            })
            .collect();
        let b = Owned::of(&ps);
        let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
        let (v, n, mass, g, e) = (f(&b.v), f(&b.n), f(&b.mass), f(&b.g), f(&b.e));
        let batch = borrowed(m, k, dense, &mass, &g, &n, &e);
        for method in [Method::Auto, Method::Reflect] {
            let o = opts(method, Precision::Working);
            let all = solve(&batch, &operand(&v, m), &o).unwrap();
            let mut seen = std::collections::HashSet::new();
            for i in 0..ps.len() {
                let r = |a: &[f32], w: usize| a[i * w..(i + 1) * w].to_vec();
                let (mi, gi, ni, ei) = (r(&mass, width), r(&g, k * m), r(&n, m), r(&e, 1));
                let s1 = borrowed(m, k, dense, &mi, &gi, &ni, &ei);
                let one = solve(&s1, &operand(&r(&v, m), m), &o).unwrap();
                let what = format!("f32 m={m} k={k} dense={dense} #{i}");
                assert_same_bits(&row(&all, i, m, k), &one, &what);
                seen.insert(all.status[i]);
            }
            assert!(seen.len() >= if k == 0 { 5 } else { 6 }, "f32 {seen:?}");
        }
    }
}
