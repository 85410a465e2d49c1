//! The paper's examples: equal masses exchange velocities, and two smooth planar bodies
//! reverse the normal relative velocity of their contact points.

use carom::{solve, Method, Options, Precision, Status};

use super::common::*;

#[test]
fn equal_masses_exchange_velocities() {
    for &mass in &[1.0f64, 3.0, 1e-200, 1e200] {
        for &u in &[1.0f64, 7.25, 1e-100, 1e100] {
            let (v, n, ms, e) = ([u, 0.0], [-1.0, 1.0], [mass, mass], [1.0]);
            let batch = borrowed(2, 0, false, &ms, &[], &n, &e);
            for o in [
                Options::default(),
                opts(Method::Reflect, Precision::Extended),
            ] {
                let out = solve(&batch, &operand(&v, 2), &o).unwrap();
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
        let batch = borrowed(6, 0, false, &mass, &[], &n, &e);
        let out = solve(&batch, &operand(&v, 6), &Options::default()).unwrap();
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
