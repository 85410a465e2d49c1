//! The batch-major particle kernel (point masses, `k ≤ 1`) against one impact at a time.

use carom::{solve, Method, Precision};

use super::common::*;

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
            let b = Owned::of(&ps);
            for method in [Method::Auto, Method::Reflect] {
                let o = opts(method, Precision::Working);
                let what = format!("m={m} k={k} shared={shared}");
                let seen = same_bits_as_alone(&b, &ps, &o, &what);
                assert!(
                    seen.len() >= if k == 0 || shared { 4 } else { 6 },
                    "{seen:?}"
                );
                // f32: the same kernel with twice the lanes
                let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
                let (v, n, mass, g, e) = (f(&b.v), f(&b.n), f(&b.mass), f(&b.g), f(&b.e));
                let batch = borrowed(m, k, false, &mass, &g, &n, &e);
                let all = solve(&batch, &operand(&v, m), &o).unwrap();
                for i in 0..ps.len() {
                    let r = |a: &[f32], w: usize| a[i * w..(i + 1) * w].to_vec();
                    let (mi, gi, ni, ei) = (r(&mass, m), r(&g, k * m), r(&n, m), r(&e, 1));
                    let s1 = borrowed(m, k, false, &mi, &gi, &ni, &ei);
                    let one = solve(&s1, &operand(&r(&v, m), m), &o).unwrap();
                    assert_same_bits(&row(&all, i, m, k), &one, &format!("f32 #{i}"));
                }
            }
        }
    }
}
