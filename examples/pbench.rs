use carom::*;
use std::time::Instant;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(|s| s.as_str()) == Some("bc") {
        return bc();
    }
    let k: usize = args.get(1).map_or(0, |s| s.parse().unwrap());
    let n = 1usize << 20;
    let m = 6;
    let mut s = 1u64;
    let mut r = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64) / (1u64 << 53) as f64
    };
    let mass: Vec<f64> = (0..n * m).map(|_| 0.5 + r()).collect();
    let nrm: Vec<f64> = (0..n * m).map(|_| r() - 0.5).collect();
    let g: Vec<f64> = (0..n * m * k).map(|_| r() - 0.5).collect();
    // v: approaching, admissible-ish (not enforced for k=1; statuses counted)
    let v: Vec<f64> = (0..n * m)
        .map(|i| -nrm[i] / mass[i] * 3.0 + 0.01 * (r() - 0.5))
        .collect();
    let e = [1.0f64];
    let scene = Scene {
        m,
        k,
        mass: Mass::Diagonal(Operand::new(&mass, m).unwrap()),
        bilateral: if k > 0 {
            Some(Operand::new(&g, k * m).unwrap())
        } else {
            None
        },
        normal: Operand::new(&nrm, m).unwrap(),
        restitution: Operand::shared(&e),
    };
    let vo = Operand::new(&v, m).unwrap();
    let opts = Options {
        threads: 1,
        ..Options::default()
    };
    let mut out = solve(&scene, &vo, &opts).unwrap();
    let mut counts = [0usize; 8];
    for &st in &out.status {
        counts[st as usize] += 1;
    }
    println!("statuses {counts:?}");
    let mut best = f64::INFINITY;
    for _ in 0..40 {
        let t = Instant::now();
        solve_into(&scene, &vo, &opts, out.as_mut()).unwrap();
        best = best.min(t.elapsed().as_secs_f64() / n as f64 * 1e9);
    }
    println!("{best:.1} ns/impact (best of 40)");
}

fn bc() {
    let (n, m, k) = (1usize << 20, 12, 4);
    let mut s = 7u64;
    let mut r = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64) / (1u64 << 53) as f64 - 0.5
    };
    let a: Vec<f64> = (0..m * m).map(|_| r()).collect();
    let mut mm = vec![0.0; m * m];
    for i in 0..m {
        for j in 0..m {
            let mut t = 0.0;
            for p in 0..m {
                t += a[i * m + p] * a[j * m + p];
            }
            mm[i * m + j] = t + if i == j { 1.0 } else { 0.0 };
        }
    }
    // G rows orthonormal-ish: unit coordinate rows 0..k, normal has components everywhere
    let mut g = vec![0.0; k * m];
    for j in 0..k {
        g[j * m + j] = 1.0;
    }
    let nrm: Vec<f64> = (0..m).map(|_| r()).collect();
    let mut v = vec![0.0; n * m];
    for i in 0..n {
        let mut nv = 0.0;
        for t in k..m {
            v[i * m + t] = r();
            nv += nrm[t] * v[i * m + t];
        }
        if nv > 0.0 {
            for t in k..m {
                v[i * m + t] = -v[i * m + t];
            }
        }
    }
    let e = [1.0f64];
    let scene = Scene {
        m,
        k,
        mass: Mass::Dense(Operand::shared(&mm)),
        bilateral: Some(Operand::shared(&g)),
        normal: Operand::shared(&nrm),
        restitution: Operand::shared(&e),
    };
    let vo = Operand::new(&v, m).unwrap();
    let opts = Options {
        threads: 1,
        ..Options::default()
    };
    let mut out = solve(&scene, &vo, &opts).unwrap();
    let mut counts = [0usize; 8];
    for &st in &out.status {
        counts[st as usize] += 1;
    }
    println!("statuses {counts:?}");
    let mut best = f64::INFINITY;
    for _ in 0..25 {
        let t = Instant::now();
        solve_into(&scene, &vo, &opts, out.as_mut()).unwrap();
        best = best.min(t.elapsed().as_secs_f64() / n as f64 * 1e9);
    }
    println!("{best:.1} ns/impact (best of 25)");
}
