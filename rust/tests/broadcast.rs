//! The broadcast kernel (`M`, `G`, `n` shared by the batch) against one impact at a time,
//! in large batches and escalated to twice the precision.

use carom::{solve, Batch, Lines, Mass, Method, Operand, Options, Outcome, Precision, Status};

use super::common::*;

/// Velocities for one shared batch, of kinds picked by `kind`: benign, or the cases the
/// broadcast block must flag or hand back exactly as the per-impact path does.
pub fn shared_velocity(rng: &mut Rng, p: &Problem, kind: usize) -> Vec<f64> {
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
                let batch = Batch {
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
                    let all = solve(&batch, &operand(&vs, m), &o).unwrap();
                    let mut seen = std::collections::HashSet::new();
                    for j in 0..count {
                        let e1 = [if per_impact_e { es[j] } else { p.e }];
                        let one_scene = Batch {
                            restitution: Operand::shared(&e1),
                            ..batch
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
    let batch = Batch {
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
        .map(|c| solve(&batch, &operand(c, m), &base).unwrap())
        .collect();
    for threads in [1, 2] {
        for lean in [false, true] {
            let mut o = Options { threads, ..base };
            if lean {
                o.outputs.dv = false;
                o.outputs.cond = false;
            }
            let all = solve(&batch, &operand(&vs, m), &o).unwrap();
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
            let batch = Batch {
                m,
                k,
                mass: Mass::Dense(Operand::shared(&mass)),
                bilateral: None,
                normal: Operand::shared(&n),
                restitution: Operand::shared(&e),
            };
            let o = Options::default();
            let all = solve(&batch, &operand(&vs, m), &o).unwrap();
            let mut escalated = 0;
            for j in 0..count {
                let one = solve(&batch, &operand(&vs[j * m..(j + 1) * m], m), &o).unwrap();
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
