//! Whole-call errors: operands and scenes that do not fit together.

use carom::{solve, Error, Method, Operand, Options, Precision};

use super::common::*;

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
    let batch = borrowed(m, k, false, &mass, &g, &n, &e);
    let o = Options::default();
    assert!(solve(&batch, &operand(&v2, m), &o).is_ok());
    // v rows of the wrong length
    assert!(matches!(
        solve(&batch, &operand(&v2, 2), &o),
        Err(Error::Shape(_))
    ));
    // batch sizes that disagree: 2 velocities, 3 normals
    let n3 = [-1.0, 0.0, 0.0, -1.0, 0.0, 0.0, -1.0, 0.0, 0.0];
    let bad = borrowed(m, k, false, &mass, &g, &n3, &e);
    assert!(matches!(
        solve(&bad, &operand(&v2, m), &o),
        Err(Error::Shape(_))
    ));
    assert!(solve(&bad, &operand(&v3, m), &o).is_ok());
    // k and the bilateral operand disagree
    let mut bad = borrowed(m, k, false, &mass, &g, &n, &e);
    bad.bilateral = None;
    assert!(matches!(
        solve(&bad, &operand(&v2, m), &o),
        Err(Error::Shape(_))
    ));
    // k >= m
    let g3 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let bad = borrowed(m, 3, false, &mass, &g3, &n, &e);
    assert!(matches!(
        solve(&bad, &operand(&v2, m), &o),
        Err(Error::Shape(_))
    ));
    // double-double is for the reflection only
    for method in [Method::Schur, Method::Kkt] {
        let r = solve(&batch, &operand(&v2, m), &opts(method, Precision::Extended));
        assert!(matches!(r, Err(Error::Unsupported(_))), "{method:?}");
    }
    // but f32 Schur/Kkt in extended (f64) precision are fine
    let f = |x: &[f64]| -> Vec<f32> { x.iter().map(|&y| y as f32).collect() };
    let (v32, n32, m32, g32, e32) = (f(&v2), f(&n), f(&mass), f(&g), f(&e));
    let s32 = borrowed(m, k, false, &m32, &g32, &n32, &e32);
    for method in [Method::Schur, Method::Kkt, Method::Reflect] {
        let r = solve(&s32, &operand(&v32, m), &opts(method, Precision::Extended)).unwrap();
        assert_eq!(*r.status, [0, 0]);
    }
}
