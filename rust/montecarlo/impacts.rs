//! Impacts drawn in the core: a sampler's operands drawn sample by sample from their laws,
//! and the fused run — blocks of samples drawn, struck and reduced while they are in the
//! caches, so a chunk's inputs and outputs never reach memory. A fused chunk gives the bits of
//! the same samples drawn ([`Sampler::draw`]), struck by `carom.impact` and reduced
//! ([`super::reduce`]): the same impacts, the same blocks of rows, merged in the same order.

use rayon::prelude::*;

use super::laws::Law;
use super::reduce::{self, kept_rows, merge_into, tally, Column, Edges, Kept, BLOCK};
use super::stream::Stream;
use crate::api::{Batch, Error, Mass, Operand, Options, Outcome};
use crate::driver::{solve_into, with_threads};
use crate::simd::isa::vectorize;
use crate::simd::level::{self, Level};
use crate::simd::pack::Pack;
use crate::simd::transpose::lanes_to_rows;

/// Where the velocities drawn are projected onto `G v = 0` in the kinetic metric.
#[derive(Clone, Debug)]
pub enum Projection {
    None,
    /// `v ← P v`, one `P = I − M⁻¹Gᵀ(GM⁻¹Gᵀ)⁻¹G` (row-major `m × m`) for the run.
    Fixed(Vec<f64>),
    /// Diagonal masses drawn per sample: `P` made for each.
    PerSample,
}

/// What `carom.montecarlo.Impacts` draws: per operand a law (or a fixed value, shared).
#[derive(Clone, Debug)]
pub struct Sampler {
    pub m: usize,
    pub k: usize,
    pub normal: Law,
    pub mass: Law,
    /// `mass` is a dense mass matrix (fixed), not diagonal masses.
    pub dense: bool,
    pub restitution: Law,
    pub v: Law,
    /// Fixed bilateral rows (row-major `k × m`).
    pub bilateral: Option<Vec<f64>>,
    pub projection: Projection,
}

/// One block's drawn operands (a drawn operand's rows; empty for a fixed one).
#[derive(Clone, Debug, Default)]
pub struct Drawn {
    pub normal: Vec<f64>,
    pub mass: Vec<f64>,
    pub restitution: Vec<f64>,
    pub v: Vec<f64>,
}

/// One block's reduction: per observable its columns, and the status counts.
type Block = (Vec<Vec<Column>>, [u64; 256]);

/// Mutable rows of a [`Drawn`] (an operand not drawn: empty).
struct Rows<'a> {
    normal: &'a mut [f64],
    mass: &'a mut [f64],
    restitution: &'a mut [f64],
    v: &'a mut [f64],
}

impl<'a> Rows<'a> {
    fn of(d: &'a mut Drawn) -> Self {
        Rows {
            normal: &mut d.normal,
            mass: &mut d.mass,
            restitution: &mut d.restitution,
            v: &mut d.v,
        }
    }

    /// The first `len` samples' rows, and the rest.
    fn split(self, len: usize, m: usize) -> (Rows<'a>, Rows<'a>) {
        fn cut(x: &mut [f64], at: usize) -> (&mut [f64], &mut [f64]) {
            x.split_at_mut(at.min(x.len()))
        }
        let (n0, n1) = cut(self.normal, len * m);
        let (m0, m1) = cut(self.mass, len * m);
        let (r0, r1) = cut(self.restitution, len);
        let (v0, v1) = cut(self.v, len * m);
        (
            Rows {
                normal: n0,
                mass: m0,
                restitution: r0,
                v: v0,
            },
            Rows {
                normal: n1,
                mass: m1,
                restitution: r1,
                v: v1,
            },
        )
    }
}

/// A fused chunk: per observable (`v`, `dv`, `mu`, `lam` when `k > 0`, `energy_error`,
/// `cond`) its columns' statistics over the OK impacts, and the status counts.
#[derive(Clone, Debug)]
pub struct Fused {
    pub columns: Vec<Vec<Column>>,
    pub tally: [u64; 256],
}

impl Sampler {
    pub fn check(&self) -> Result<(), Error> {
        let (m, k) = (self.m, self.k);
        for (law, name, len) in [
            (&self.normal, "normal", m),
            (
                &self.mass,
                if self.dense { "mass_matrix" } else { "mass" },
                if self.dense { m * m } else { m },
            ),
            (&self.restitution, "restitution", 1),
            (&self.v, "v", m),
        ] {
            law.check(name)?;
            if law.len() != len {
                return Err(Error::Value(format!(
                    "{name}: {} entries per sample, expected {len}",
                    law.len()
                )));
            }
        }
        if self.dense && !self.mass.is_fixed() {
            return Err(Error::Value("mass_matrix: must be fixed".into()));
        }
        match (&self.bilateral, &self.projection) {
            (None, Projection::None) => {}
            (Some(g), Projection::Fixed(p)) if g.len() == k * m && p.len() == m * m => {}
            (Some(g), Projection::PerSample) if g.len() == k * m && !self.dense => {}
            _ => {
                return Err(Error::Value(
                    "bilateral: rows and projection disagree".into(),
                ))
            }
        }
        Ok(())
    }

    /// The observables' widths, in order: v, dv, mu, (lam), energy_error, cond.
    pub fn widths(&self) -> Vec<usize> {
        widths(self.m, self.k)
    }

    /// Samples `start..start + n` under `key`, into `out` (its vectors resized).
    pub fn draw_into(&self, key: [u64; 2], start: u64, n: usize, out: &mut Drawn, wide: Level) {
        self.resize(n, out);
        let mut rows = Rows::of(out);
        self.draw_rows(key, start, n, &mut rows, wide);
    }

    /// As [`Sampler::draw_into`], the blocks of [`BLOCK`] samples on the pool's threads.
    pub fn draw(
        &self,
        key: [u64; 2],
        start: u64,
        n: usize,
        threads: usize,
    ) -> Result<Drawn, Error> {
        let wide = level::active().map_err(Error::Unsupported)?;
        let mut out = Drawn::default();
        self.resize(n, &mut out);
        let mut blocks = Vec::with_capacity(n.div_ceil(BLOCK));
        let mut rest = Rows::of(&mut out);
        let mut at = 0;
        while at < n {
            let len = BLOCK.min(n - at);
            let (head, tail) = rest.split(len, self.m);
            blocks.push((at, len, head));
            rest = tail;
            at += len;
        }
        with_threads(threads, |parallel| {
            let one = |(at, len, rows): &mut (usize, usize, Rows<'_>)| {
                self.draw_rows(key, start + *at as u64, *len, rows, wide)
            };
            if parallel && blocks.len() > 1 {
                blocks.par_iter_mut().for_each(one);
            } else {
                blocks.iter_mut().for_each(one);
            }
        })?;
        Ok(out)
    }

    fn resize(&self, n: usize, out: &mut Drawn) {
        let m = self.m;
        let size = |law: &Law, w: usize| if law.is_fixed() { 0 } else { n * w };
        out.normal.resize(size(&self.normal, m), 0.0);
        out.mass.resize(size(&self.mass, m), 0.0);
        out.restitution.resize(size(&self.restitution, 1), 0.0);
        out.v.resize(n * m, 0.0);
    }

    /// Words of the stream a sample takes.
    fn words(&self) -> u64 {
        [&self.normal, &self.mass, &self.restitution, &self.v]
            .iter()
            .map(|law| law.words())
            .sum()
    }

    /// Samples `start..start + n` into `out`, `L` at a time in lanes at level `wide`.
    fn draw_rows(&self, key: [u64; 2], start: u64, n: usize, out: &mut Rows<'_>, wide: Level) {
        match wide {
            Level::Avx512 => vectorize::<f64, 8, _>(
                #[inline(always)]
                || self.draw_lanes::<8>(key, start, n, out),
            ),
            Level::Avx2 => vectorize::<f64, 4, _>(
                #[inline(always)]
                || self.draw_lanes::<4>(key, start, n, out),
            ),
            Level::Portable => self.draw_lanes::<2>(key, start, n, out),
        }
    }

    #[inline(always)]
    fn draw_lanes<const L: usize>(&self, key: [u64; 2], start: u64, n: usize, out: &mut Rows<'_>) {
        let (m, k) = (self.m, self.k);
        let stride = self.words();
        let mut scratch = vec![0.0; m + k * m + k * k + 2 * k];
        let mut lanes = vec![Pack::<L>::splat(0.0); 2 * m];
        let (x, y) = lanes.split_at_mut(m);
        for at in (0..n).step_by(L) {
            // A last group's lanes past `n` are drawn and dropped.
            let len = L.min(n - at);
            let index = std::array::from_fn(|l| start + (at + l) as u64);
            let mut g = Stream::<L>::new(key, index, stride);
            for (law, buf, w) in [
                (&self.normal, &mut *out.normal, m),
                (&self.mass, &mut *out.mass, m),
                (&self.restitution, &mut *out.restitution, 1),
            ] {
                if !law.is_fixed() {
                    law.draw(&mut g, &mut x[..w]);
                    put(x, buf, at, len, w);
                }
            }
            self.v.draw(&mut g, x);
            match &self.projection {
                Projection::None => put(x, out.v, at, len, m),
                Projection::Fixed(p) => {
                    for (r, yr) in y.iter_mut().enumerate() {
                        let mut s = Pack::splat(p[r * m]) * x[0];
                        for c in 1..m {
                            s += Pack::splat(p[r * m + c]) * x[c];
                        }
                        *yr = s;
                    }
                    put(y, out.v, at, len, m);
                }
                Projection::PerSample => {
                    put(x, out.v, at, len, m);
                    for i in at..at + len {
                        let mass = match &self.mass {
                            Law::Fixed(x) => &x[..],
                            _ => &out.mass[i * m..(i + 1) * m],
                        };
                        let g = self.bilateral.as_deref().unwrap_or(&[]);
                        project(&mut out.v[i * m..(i + 1) * m], mass, g, k, &mut scratch);
                    }
                }
            }
        }
    }

    /// The batch of a block's drawn operands (fixed ones shared).
    fn batch<'a>(&'a self, d: &'a Drawn) -> Result<(Batch<'a, f64>, Operand<'a, f64>), Error> {
        let (m, k) = (self.m, self.k);
        let op = |law: &'a Law, drawn: &'a [f64], w: usize| -> Result<Operand<'a, f64>, Error> {
            match law {
                Law::Fixed(x) => Ok(Operand::shared(x)),
                _ => Operand::new(drawn, w),
            }
        };
        let mass = op(&self.mass, &d.mass, if self.dense { m * m } else { m })?;
        let batch = Batch {
            m,
            k,
            mass: if self.dense {
                Mass::Dense(mass)
            } else {
                Mass::Diagonal(mass)
            },
            bilateral: self.bilateral.as_deref().map(Operand::shared),
            normal: op(&self.normal, &d.normal, m)?,
            restitution: op(&self.restitution, &d.restitution, 1)?,
        };
        Ok((batch, Operand::new(&d.v, m)?))
    }

    /// A fused chunk: samples `start..start + n`, in blocks of rows as [`super::reduce`]
    /// cuts a chunk, drawn, struck (carom's default options) and reduced, merged in order.
    pub fn fused(
        &self,
        key: [u64; 2],
        start: u64,
        n: usize,
        edges: &[Option<Vec<f64>>],
        threads: usize,
    ) -> Result<Fused, Error> {
        self.check()?;
        let w = self.widths();
        let edges = edges_of(edges, w.len())?;
        let wide = level::active().map_err(Error::Unsupported)?;
        merged(n.div_ceil(BLOCK), &w, &edges, threads, |b| {
            let rows = b * BLOCK..((b + 1) * BLOCK).min(n);
            SCRATCH.with_borrow_mut(|s| {
                self.block(s, key, start + rows.start as u64, rows.len(), &edges, wide)
            })
        })
    }

    /// Samples `first..first + len` drawn, struck and reduced in a thread's scratch.
    fn block(
        &self,
        (drawn, out): &mut (Drawn, Outcome<f64>),
        key: [u64; 2],
        first: u64,
        len: usize,
        edges: &[Option<Edges>],
        wide: level::Level,
    ) -> Result<Vec<Block>, Error> {
        let opts = Options {
            threads: 1,
            ..Options::default()
        };
        self.draw_into(key, first, len, drawn, wide);
        let (batch, v) = self.batch(drawn)?;
        strike(&batch, &v, &opts, out, edges, wide)
    }
}

/// Rows `at..at + len` of `buf` (`w` wide) from the lanes of `x`.
#[inline(always)]
fn put<const L: usize>(x: &[Pack<L>], buf: &mut [f64], at: usize, len: usize, w: usize) {
    if len == L {
        lanes_to_rows(w, Pack::arrays(x), &mut buf[at * w..]);
        return;
    }
    for (j, xj) in x.iter().enumerate().take(w) {
        for l in 0..len {
            buf[(at + l) * w + j] = xj[l];
        }
    }
}

/// A batch's impacts struck into `out` (one call of the kernel) and reduced block by block
/// ([`BLOCK`] rows each, in order): per observable (v, dv, mu, lam when `k > 0`,
/// energy_error, cond) its columns over the OK impacts, and the status counts.
fn strike(
    batch: &Batch<'_, f64>,
    v: &Operand<'_, f64>,
    opts: &Options,
    out: &mut Outcome<f64>,
    edges: &[Option<Edges>],
    wide: level::Level,
) -> Result<Vec<Block>, Error> {
    let (m, k) = (batch.m, batch.k);
    let len = batch.count(v)?;
    resize(out, len, m, k);
    solve_into(batch, v, opts, out.as_mut())?;
    let o = out.as_mut();
    let mut blocks = Vec::with_capacity(len.div_ceil(BLOCK));
    // A block's kept rows, listed afresh for each block (only the first `kept` are read).
    let mut at = [0; BLOCK];
    for first in (0..len).step_by(BLOCK) {
        let r = first..(first + BLOCK).min(len);
        let status = &o.status[r.clone()];
        // The statistics are over the OK impacts: each observable's reduction moves their
        // rows, found once for all of them, to the front of its outputs first.
        let tally = tally(status);
        let left = r.len() as u64 - tally[0];
        let kept = if left > 0 {
            kept_rows(status, &mut at)
        } else {
            0
        };
        let outputs: [(&mut [f64], usize); 6] = [
            (&mut o.v[r.start * m..r.end * m], m),
            (&mut o.dv[r.start * m..r.end * m], m),
            (&mut o.mu[r.clone()], 1),
            (&mut o.lam[r.start * k..r.end * k], k),
            (&mut o.energy_error[r.clone()], 1),
            (&mut o.cond[r.clone()], 1),
        ];
        let mut e = edges.iter();
        let mut res = Vec::with_capacity(edges.len());
        for (x, d) in outputs {
            if d == 0 {
                continue; // lam without bilateral rows
            }
            let e = e.next().expect("edges for every observable").as_ref();
            res.push(if left > 0 {
                reduce::block_mut(x, d, &at[..kept], e, wide)
            } else {
                reduce::block(x, d, Kept::All, e, wide)
            });
        }
        blocks.push((res, tally));
    }
    Ok(blocks)
}

/// The observables' widths for `m` coordinates and `k` rows: v, dv, mu, (lam), energy_error,
/// cond.
fn widths(m: usize, k: usize) -> Vec<usize> {
    let mut w = vec![m, m, 1];
    if k > 0 {
        w.push(k);
    }
    w.extend([1, 1]);
    w
}

/// `edges` (one entry per observable) checked.
fn edges_of(edges: &[Option<Vec<f64>>], n: usize) -> Result<Vec<Option<Edges<'_>>>, Error> {
    if edges.len() != n {
        return Err(Error::Value(format!(
            "edges: {} entries for {n} observables",
            edges.len()
        )));
    }
    edges
        .iter()
        .map(|e| e.as_deref().map(Edges::new).transpose())
        .collect()
}

/// Blocks `0..blocks` reduced by `one`, on the pool's threads, merged in order.
fn merged(
    blocks: usize,
    widths: &[usize],
    edges: &[Option<Edges>],
    threads: usize,
    one: impl Fn(usize) -> Result<Vec<Block>, Error> + Sync,
) -> Result<Fused, Error> {
    let parts: Vec<Result<Vec<Block>, Error>> = with_threads(threads, |parallel| {
        if parallel && blocks > 1 {
            (0..blocks).into_par_iter().map(&one).collect()
        } else {
            (0..blocks).map(&one).collect()
        }
    })?;
    let mut columns: Vec<Vec<Column>> = widths
        .iter()
        .zip(edges)
        .map(|(&d, e)| vec![Column::empty(e.as_ref().map_or(0, |e| e.bins())); d])
        .collect();
    let mut counts = [0u64; 256];
    for (cols, t) in parts
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .flatten()
    {
        for (c, part) in columns.iter_mut().zip(&cols) {
            merge_into(c, part);
        }
        for (a, b) in counts.iter_mut().zip(t) {
            *a += b;
        }
    }
    Ok(Fused {
        columns,
        tally: counts,
    })
}

/// Blocks struck in one call of the kernel by [`struck`]: a call of a few thousand impacts is
/// half over before the caches' own prefetchers find its operands' streams (one block a call:
/// the particle impacts' run 1.4× slower; docs/performance.md), and four blocks' outputs fit
/// the second-level cache for their reductions.
const STRUCK_BLOCKS: usize = 4;

/// A batch of impacts given as arrays, struck and reduced block by block (the blocks of rows
/// [`super::reduce`] cuts) while each block is in the caches: the bits of `solve` and then
/// `reduce` over its outputs, without the outputs in memory.
pub fn struck(
    batch: &Batch<'_, f64>,
    v: &Operand<'_, f64>,
    opts: &Options,
    edges: &[Option<Vec<f64>>],
) -> Result<Fused, Error> {
    let n = batch.count(v)?;
    let w = widths(batch.m, batch.k);
    let edges = edges_of(edges, w.len())?;
    let wide = level::active().map_err(Error::Unsupported)?;
    let one_thread = Options {
        threads: 1,
        ..*opts
    };
    let span = STRUCK_BLOCKS * BLOCK;
    merged(n.div_ceil(span), &w, &edges, opts.threads, |b| {
        let r = b * span..((b + 1) * span).min(n);
        let (part, v) = (batch.rows_in(r.clone()), v.rows_in(r));
        SCRATCH.with_borrow_mut(|(_, out)| strike(&part, &v, &one_thread, out, &edges, wide))
    })
}

thread_local! {
    /// A thread's block of drawn operands and outputs, kept for its next block: fresh memory
    /// each time would fault its pages in (a block's buffers pass malloc's mmap threshold).
    static SCRATCH: std::cell::RefCell<(Drawn, Outcome<f64>)> = Default::default();
}

/// The outputs of a block of `n` impacts, every one asked for.
fn resize(out: &mut Outcome<f64>, n: usize, m: usize, k: usize) {
    if out.v.len() != n * m || out.mu.len() != n || out.lam.len() != n * k {
        *out = Outcome {
            v: vec![0.0; n * m].into(),
            dv: vec![0.0; n * m].into(),
            mu: vec![0.0; n].into(),
            lam: vec![0.0; n * k].into(),
            status: vec![0u8; n].into(),
            energy_error: vec![0.0; n].into(),
            cond: vec![0.0; n].into(),
        };
    }
}

/// `v ← v − M⁻¹Gᵀ(GM⁻¹Gᵀ)⁻¹G v` for diagonal masses `mass` and rows `g` (`k × m`).
fn project(v: &mut [f64], mass: &[f64], g: &[f64], k: usize, scratch: &mut [f64]) {
    let m = v.len();
    let (s, rest) = scratch.split_at_mut(k * k);
    let (y, _) = rest.split_at_mut(k);
    // S = G M⁻¹ Gᵀ and y = G v.
    for a in 0..k {
        y[a] = (0..m).map(|c| g[a * m + c] * v[c]).sum();
        for b in 0..=a {
            let x: f64 = (0..m).map(|c| g[a * m + c] * g[b * m + c] / mass[c]).sum();
            s[a * k + b] = x;
            s[b * k + a] = x;
        }
    }
    // Cholesky S = L Lᵀ in place (lower), then y ← S⁻¹ y.
    for j in 0..k {
        let mut d = s[j * k + j];
        for p in 0..j {
            d -= s[j * k + p] * s[j * k + p];
        }
        let d = d.max(f64::MIN_POSITIVE).sqrt();
        s[j * k + j] = d;
        for i in j + 1..k {
            let mut x = s[i * k + j];
            for p in 0..j {
                x -= s[i * k + p] * s[j * k + p];
            }
            s[i * k + j] = x / d;
        }
    }
    for i in 0..k {
        let mut x = y[i];
        for p in 0..i {
            x -= s[i * k + p] * y[p];
        }
        y[i] = x / s[i * k + i];
    }
    for i in (0..k).rev() {
        let mut x = y[i];
        for p in i + 1..k {
            x -= s[p * k + i] * y[p];
        }
        y[i] = x / s[i * k + i];
    }
    for c in 0..m {
        let gty: f64 = (0..k).map(|a| g[a * m + c] * y[a]).sum();
        v[c] -= gty / mass[c];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::driver::solve;

    #[test]
    fn struck_gives_solve_then_reduce() {
        // 5000 impacts of m = 3 point masses with one bilateral row: 2048-row blocks and a tail.
        let n = 5000;
        let (m, k) = (3, 1);
        let x = |i: usize, j: usize| ((i * 7919 + j * 104_729) % 1000) as f64 / 500.0 - 1.0;
        let v: Vec<f64> = (0..n * m).map(|t| x(t / m, t % m)).collect();
        let sign = |i: usize| if i.is_multiple_of(2) { 1.0 } else { -1.0 };
        let normal: Vec<f64> = (0..n * m)
            .map(|t| sign(t / m) * x(t / m + 3, t % m + 1))
            .collect();
        let mass: Vec<f64> = (0..n * m).map(|t| 1.5 + x(t / m, t % m + 2)).collect();
        let g = vec![0.0, 0.0, 1.0];
        let e = [0.8];
        let batch = Batch {
            m,
            k,
            mass: Mass::Diagonal(Operand::new(&mass, m).unwrap()),
            bilateral: Some(Operand::shared(&g)),
            normal: Operand::new(&normal, m).unwrap(),
            restitution: Operand::shared(&e),
        };
        let mut vv = v.clone();
        for r in vv.chunks_exact_mut(m) {
            r[2] = 0.0; // G v = 0
        }
        let v = Operand::new(&vv, m).unwrap();
        let opts = Options::default();
        let edges = vec![Some(vec![-2.0, 0.0, 2.0]), None, None, None, None, None];
        let got = struck(&batch, &v, &opts, &edges).unwrap();
        let out = solve(&batch, &v, &opts).unwrap();
        let want: Vec<Vec<Column>> = [
            (&out.v[..], m, edges[0].as_deref()),
            (&out.dv[..], m, None),
            (&out.mu[..], 1, None),
            (&out.lam[..], k, None),
            (&out.energy_error[..], 1, None),
            (&out.cond[..], 1, None),
        ]
        .into_iter()
        .map(|(x, d, e)| reduce::reduce(x, d, Some(&out.status), e, 1).unwrap())
        .collect();
        assert_eq!(got.columns, want);
        assert_eq!(got.tally, tally(&out.status));
        assert!(
            got.tally[0] > 1000 && got.tally[1] > 1000,
            "impacts and separations: {:?}",
            &got.tally[..8]
        );
    }
}
