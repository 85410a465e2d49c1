//! Event-driven runs through the public `carom::events` API: Galperin's count of π's
//! digits, the bouncing ball's rest time, a cradle, and the same results on any threads.

use carom::events::{simulate, Constraint, Kind, Options, Outcome, Systems};
use carom::{Mass, Operand};

fn plane<'a>(params: &'a [f64], e: &'a [f64]) -> Constraint<'a> {
    Constraint {
        kind: Kind::Plane,
        first: vec![],
        second: vec![],
        params: Operand::shared(params),
        restitution: Operand::shared(e),
    }
}

#[test]
fn galperin_counts_digits_of_pi() {
    let one = [1.0];
    let wall = [1.0, 0.0, 0.0];
    let order = [-1.0, 1.0, 0.0];
    for (digits, want) in [(1, 3u64), (2, 31), (3, 314), (4, 3141), (5, 31415)] {
        let mass = [1.0, 100f64.powi(digits - 1)];
        let (q0, v0) = ([1.0, 2.0], [0.0, -1.0]);
        let sys = Systems {
            m: 2,
            k: 0,
            q: Operand::shared(&q0),
            v: Operand::shared(&v0),
            mass: Mass::Diagonal(Operand::shared(&mass)),
            bilateral: None,
            acceleration: None,
            constraints: vec![plane(&wall, &one), plane(&order, &one)],
            t_final: None,
            max_events: Some(1 << 40),
        };
        let f = simulate(&sys, &Options::default()).unwrap();
        assert_eq!(f.events, vec![want], "digits = {digits}");
        assert_eq!(f.outcome, vec![Outcome::Free as u8]);
    }
}

#[test]
fn bouncing_ball_rests_at_its_accumulation_time() {
    let (g, e, h) = (9.81, 0.7, 2.0);
    let floor = [1.0, 0.0];
    let rest = [e];
    let (q0, v0, mass, acc) = ([h], [0.0], [1.0], [-g]);
    let sys = Systems {
        m: 1,
        k: 0,
        q: Operand::shared(&q0),
        v: Operand::shared(&v0),
        mass: Mass::Diagonal(Operand::shared(&mass)),
        bilateral: None,
        acceleration: Some(Operand::shared(&acc)),
        constraints: vec![plane(&floor, &rest)],
        t_final: None,
        max_events: Some(1_000_000),
    };
    let f = simulate(&sys, &Options::default()).unwrap();
    let t1 = (2.0 * h / g).sqrt();
    let want = t1 + 2.0 * g * t1 * e / (g * (1.0 - e));
    assert_eq!(f.outcome, vec![Outcome::Zeno as u8]);
    assert!(
        (f.t[0] - want).abs() <= 1e-12 * want,
        "{} vs {want}",
        f.t[0]
    );
    assert_eq!((f.q[0], f.v[0]), (0.0, 0.0));
    assert!(f.events[0] < 200);
}

#[test]
fn cradle_passes_the_impulse_down_the_line_on_any_threads() {
    // 5 unit balls of diameter 1 touching, the first coming in at speed 1; a batch of 64.
    let n = 64;
    let mut q = Vec::new();
    for _ in 0..n {
        q.extend_from_slice(&[-1.0, 1.0, 2.0, 3.0, 4.0]);
    }
    let v = [1.0, 0.0, 0.0, 0.0, 0.0];
    let one = [1.0];
    let (masses, t_final) = ([1.0; 5], [10.0]);
    let mut params = Vec::new();
    for i in 0..4 {
        let mut p = vec![0.0; 6];
        p[i] = -1.0;
        p[i + 1] = 1.0;
        p[5] = 1.0;
        params.push(p);
    }
    let sys = Systems {
        m: 5,
        k: 0,
        q: Operand::new(&q, 5).unwrap(),
        v: Operand::shared(&v),
        mass: Mass::Diagonal(Operand::shared(&masses)),
        bilateral: None,
        acceleration: None,
        constraints: params.iter().map(|p| plane(p, &one)).collect(),
        t_final: Some(Operand::shared(&t_final)),
        max_events: None,
    };
    let serial = simulate(
        &sys,
        &Options {
            threads: 1,
            log: true,
            ..Options::default()
        },
    )
    .unwrap();
    let pooled = simulate(
        &sys,
        &Options {
            threads: 2,
            log: true,
            ..Options::default()
        },
    )
    .unwrap();
    assert_eq!(serial.v, pooled.v);
    assert_eq!(serial.log.time, pooled.log.time);
    assert_eq!(serial.log.len(), 4 * n);
    for i in 0..n {
        assert_eq!(&serial.v[5 * i..5 * i + 5], &[0.0, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(serial.events[i], 4);
    }
}
