//! Every SIMD level this CPU runs gives the same bits: the particle, dense and broadcast
//! kernels on batches of every kind of impact they flag or hand back, `f64` and `f32`, each
//! level asked for by `Options::simd` against the portable level's bits. (The whole suite
//! also runs at each level with `CAROM_SIMD` set: its tests hold a batch to the bits of its
//! impacts alone, which no level's kernel solves.)

use carom::{
    solve, Batch, Mass, Method, Operand, Options, Outcome, Precision, SimdConfig, SimdLevel,
};

use super::broadcast::shared_velocity;
use super::common::*;

fn levels() -> Vec<SimdLevel> {
    let top = SimdConfig::here().cpu_level();
    let runs: Vec<SimdLevel> = SimdLevel::built()
        .iter()
        .copied()
        .filter(|&l| l <= top)
        .collect();
    assert_eq!(runs[0], SimdLevel::Portable);
    runs
}

/// The operands of a batch of `count` impacts, shared (`M`, `G`, `n` once) or per impact.
struct Data<T> {
    m: usize,
    k: usize,
    dense: bool,
    shared: bool,
    v: Vec<T>,
    n: Vec<T>,
    mass: Vec<T>,
    g: Vec<T>,
    e: Vec<T>,
}

impl Data<f64> {
    fn per_impact(ps: &[Problem]) -> Self {
        let o = Owned::of(ps);
        Data {
            m: o.m,
            k: o.k,
            dense: o.dense,
            shared: false,
            v: o.v,
            n: o.n,
            mass: o.mass,
            g: o.g,
            e: o.e,
        }
    }

    fn to_f32(&self) -> Data<f32> {
        let f = |x: &[f64]| x.iter().map(|&y| y as f32).collect();
        Data {
            m: self.m,
            k: self.k,
            dense: self.dense,
            shared: self.shared,
            v: f(&self.v),
            n: f(&self.n),
            mass: f(&self.mass),
            g: f(&self.g),
            e: f(&self.e),
        }
    }
}

impl<T: carom::Storage> Data<T> {
    fn solve(&self, o: &Options) -> Outcome<T> {
        let (m, k) = (self.m, self.k);
        fn of<T>(shared: bool, x: &[T], w: usize) -> Operand<'_, T> {
            if shared {
                Operand::shared(x)
            } else {
                operand(x, w)
            }
        }
        let op = |x, w| of(self.shared, x, w);
        let batch = Batch {
            m,
            k,
            mass: if self.dense {
                Mass::Dense(op(&self.mass, m * m))
            } else {
                Mass::Diagonal(op(&self.mass, m))
            },
            bilateral: (k > 0).then(|| op(&self.g, k * m)),
            normal: op(&self.n, m),
            restitution: operand(&self.e, 1),
        };
        solve(&batch, &operand(&self.v, m), o).unwrap()
    }
}

fn same_at_every_level<T: carom::Storage + Bits>(d: &Data<T>, what: &str) {
    for o in [
        Options::default(),
        opts(Method::Reflect, Precision::Working),
    ] {
        let at = |l| d.solve(&Options { simd: Some(l), ..o });
        let base = at(SimdLevel::Portable);
        for l in levels() {
            assert_same_bits(&at(l), &base, &format!("{what} at {}", l.name()));
        }
    }
}

fn batches() -> Vec<(String, Data<f64>)> {
    let mut rng = Rng(2027);
    let mut out = vec![];
    // Particles: every kind `common::particle` makes, in blocks of every level's width.
    for (m, k) in [(1, 0), (3, 0), (6, 0), (6, 1), (9, 1), (13, 1), (24, 0)] {
        let ps: Vec<Problem> = (0..301).map(|i| particle(&mut rng, m, k, i % 20)).collect();
        out.push((format!("particles m={m} k={k}"), Data::per_impact(&ps)));
    }
    // Dense and diagonal-with-rows blocks, some impacts grazing.
    for (m, k, dense) in [
        (2, 0, true),
        (6, 2, false),
        (7, 3, true),
        (12, 4, true),
        (14, 1, true),
    ] {
        let ps: Vec<Problem> = (0..203)
            .map(|i| {
                let mut p = random_problem(&mut rng, m, k, dense);
                if i % 7 == 3 {
                    graze(&mut p);
                }
                p
            })
            .collect();
        out.push((format!("dense={dense} m={m} k={k}"), Data::per_impact(&ps)));
    }
    // Shared geometries with velocities of every kind the broadcast block flags.
    for (m, k, dense) in [(3, 0, false), (6, 1, true), (12, 4, true), (13, 2, false)] {
        let p = random_problem(&mut rng, m, k, dense);
        let count = 157;
        let v = (0..count)
            .flat_map(|j| shared_velocity(&mut rng, &p, j % 14))
            .collect();
        out.push((
            format!("broadcast dense={dense} m={m} k={k}"),
            Data {
                m,
                k,
                dense,
                shared: true,
                v,
                n: p.n.clone(),
                mass: p.mass.clone(),
                g: p.g.clone(),
                e: (0..count).map(|j| (j % 5) as f64 / 4.0).collect(),
            },
        ));
    }
    out
}

#[test]
fn every_level_gives_the_bits_of_the_portable_level() {
    for (what, d) in batches() {
        same_at_every_level(&d, &format!("f64 {what}"));
        same_at_every_level(&d.to_f32(), &format!("f32 {what}"));
    }
}

#[test]
fn a_level_this_cpu_cannot_run_is_an_error_not_an_illegal_instruction() {
    let top = SimdConfig::here().cpu_level();
    let o = Owned::of(&[random_problem(&mut Rng(1), 6, 0, false)]);
    for l in SimdLevel::ALL.into_iter().filter(|&l| l > top) {
        let v = operand(&o.v, o.m);
        let asked = Options {
            simd: Some(l),
            ..Options::default()
        };
        let Err(e) = solve(&o.batch(), &v, &asked) else {
            panic!("{} ran on a CPU without it", l.name())
        };
        let msg = e.to_string();
        assert!(msg.contains(l.name()) && msg.contains("this CPU"), "{msg}");
    }
}
