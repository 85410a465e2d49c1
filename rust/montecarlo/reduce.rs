//! One chunk's columns reduced to moments, extrema and histogram counts.
//!
//! The chunk is cut into blocks of `BLOCK` rows; a block is read once, its sums taken about a
//! shift (the block's first finite value of the column), and the blocks merged in row order
//! by Chan's formulas. Which thread reduces a block changes nothing.

use rayon::prelude::*;

use crate::api::Error;
use crate::driver::with_threads;
use crate::simd::isa::vectorize;
use crate::simd::level::{self, Level};
use crate::simd::pack::Pack;

/// Rows per block: a block of a few columns stays in the L2 cache between its two uses.
pub(crate) const BLOCK: usize = 2048;

/// Count, mean, sum of squared deviations and extrema of the finite values seen; `missing`
/// counts the non-finite ones (left out of everything else).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moments {
    pub count: u64,
    pub mean: f64,
    pub m2: f64,
    pub min: f64,
    pub max: f64,
    pub missing: u64,
}

impl Default for Moments {
    fn default() -> Self {
        Moments {
            count: 0,
            mean: 0.0,
            m2: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            missing: 0,
        }
    }
}

impl Moments {
    /// Chan, Golub and LeVeque's pairwise update: `self` then `b`, in that order.
    pub fn merge(&mut self, b: &Moments) {
        self.missing += b.missing;
        if b.count == 0 {
            return;
        }
        if self.count == 0 {
            let missing = self.missing;
            *self = *b;
            self.missing = missing;
            return;
        }
        let (na, nb) = (self.count as f64, b.count as f64);
        let n = na + nb;
        let delta = b.mean - self.mean;
        self.mean += delta * (nb / n);
        self.m2 += b.m2 + delta * delta * (na * nb / n);
        self.count += b.count;
        self.min = self.min.min(b.min);
        self.max = self.max.max(b.max);
    }
}

/// A column's statistics over a chunk: its moments and, with edges, the counts of its
/// finite values in each bin `[e_i, e_{i+1})` (the last bin closed), below the first edge and
/// above the last (`under`, `over`).
#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    pub moments: Moments,
    pub counts: Vec<u64>,
    pub under: u64,
    pub over: u64,
}

impl Column {
    pub(crate) fn empty(bins: usize) -> Self {
        Column {
            moments: Moments::default(),
            counts: vec![0; bins],
            under: 0,
            over: 0,
        }
    }

    pub(crate) fn merge(&mut self, b: &Column) {
        self.moments.merge(&b.moments);
        for (c, d) in self.counts.iter_mut().zip(&b.counts) {
            *c += d;
        }
        self.under += b.under;
        self.over += b.over;
    }
}

/// Histogram edges, with the arithmetic shortcut for evenly spaced ones (checked against the
/// edges themselves, so a value's bin is the one the edges say).
pub(crate) struct Edges<'a> {
    e: &'a [f64],
    lo: f64,
    inv: f64,
    even: bool,
}

impl<'a> Edges<'a> {
    pub(crate) fn new(e: &'a [f64]) -> Result<Self, Error> {
        if e.len() < 2 {
            return Err(Error::Value(
                "bins: at least two edges are needed".to_string(),
            ));
        }
        if !e.iter().all(|x| x.is_finite()) || !e.windows(2).all(|w| w[0] < w[1]) {
            return Err(Error::Value(
                "bins: the edges must be finite and increasing".to_string(),
            ));
        }
        let b = e.len() - 1;
        let (lo, hi) = (e[0], e[b]);
        let w = (hi - lo) / b as f64;
        let even = e
            .iter()
            .enumerate()
            .all(|(i, &x)| (x - (lo + w * i as f64)).abs() <= 1e-9 * w);
        Ok(Edges {
            e,
            lo,
            inv: 1.0 / w,
            even,
        })
    }

    #[inline(always)]
    pub(crate) fn bins(&self) -> usize {
        self.e.len() - 1
    }

    /// The bin of a finite `x` within `[e_0, e_b]`.
    #[inline(always)]
    fn bin(&self, x: f64) -> usize {
        let b = self.bins();
        if self.even {
            let mut i = (((x - self.lo) * self.inv) as usize).min(b - 1);
            if x < self.e[i] {
                i -= 1;
            } else if i + 1 < b && x >= self.e[i + 1] {
                i += 1;
            }
            i
        } else {
            (self.e.partition_point(|&e| e <= x) - 1).min(b - 1)
        }
    }
}

/// How many of each status code (the index) a chunk holds.
pub fn tally(codes: &[u8]) -> [u64; 256] {
    let mut c = [0u64; 256];
    // Four tables break the dependency of repeated codes on one counter.
    let mut t = [[0u32; 256]; 4];
    for q in codes.chunks(1 << 20) {
        let mut it = q.chunks_exact(4);
        for w in &mut it {
            t[0][w[0] as usize] += 1;
            t[1][w[1] as usize] += 1;
            t[2][w[2] as usize] += 1;
            t[3][w[3] as usize] += 1;
        }
        for &x in it.remainder() {
            t[0][x as usize] += 1;
        }
        for (i, ci) in c.iter_mut().enumerate() {
            *ci += (t[0][i] + t[1][i] + t[2][i] + t[3][i]) as u64;
        }
        t = [[0u32; 256]; 4];
    }
    c
}

/// The statistics of each of the `d` columns of `x` (rows of `d` values, row-major), over the
/// rows whose `status` is 0 (every row without `status`), histogrammed with `edges`.
pub fn reduce(
    x: &[f64],
    d: usize,
    status: Option<&[u8]>,
    edges: Option<&[f64]>,
    threads: usize,
) -> Result<Vec<Column>, Error> {
    if d == 0 {
        return Err(Error::Value("reduce: a column count of 0".to_string()));
    }
    if !x.len().is_multiple_of(d) {
        return Err(Error::Value(format!(
            "reduce: {} values are not rows of {d}",
            x.len()
        )));
    }
    let rows = x.len() / d;
    if let Some(s) = status {
        if s.len() != rows {
            return Err(Error::Value(format!(
                "reduce: {} status codes for {rows} rows",
                s.len()
            )));
        }
    }
    let edges = edges.map(Edges::new).transpose()?;
    let bins = edges.as_ref().map_or(0, |e| e.bins());
    let wide = level::active().map_err(Error::Unsupported)?;
    let one = |b: usize| {
        let r = b * BLOCK..((b + 1) * BLOCK).min(rows);
        let which = status.map_or(Kept::All, |s| Kept::Ok(&s[r.clone()]));
        block(&x[r.start * d..r.end * d], d, which, edges.as_ref(), wide)
    };
    let nblocks = rows.div_ceil(BLOCK);
    let parts: Vec<Vec<Column>> = with_threads(threads, |parallel| {
        if parallel && nblocks > 1 {
            (0..nblocks).into_par_iter().map(one).collect()
        } else {
            (0..nblocks).map(one).collect()
        }
    })?;
    let mut out = vec![Column::empty(bins); d];
    for p in &parts {
        merge_into(&mut out, p);
    }
    Ok(out)
}

/// Merge a block's columns after those merged so far.
pub(crate) fn merge_into(out: &mut [Column], part: &[Column]) {
    for (o, c) in out.iter_mut().zip(part) {
        o.merge(c);
    }
}

/// The rows of a block its statistics take.
#[derive(Clone, Copy)]
pub(crate) enum Kept<'a> {
    All,
    /// Those whose status is 0.
    Ok(&'a [u8]),
}

/// One block of rows (at most [`BLOCK`]), compiled for the widest registers this CPU has:
/// the sums are position by position, so every level gives the same bits.
pub(crate) fn block(
    x: &[f64],
    d: usize,
    rows: Kept<'_>,
    edges: Option<&Edges>,
    wide: Level,
) -> Vec<Column> {
    match rows {
        Kept::Ok(s) if s.iter().any(|&c| c != 0) => {
            let mut at = [0; BLOCK];
            let kept = kept_rows(s, &mut at);
            block_mut(&mut x.to_vec(), d, &at[..kept], edges, wide)
        }
        _ => kept_block(x, d, edges, wide),
    }
}

/// The rows of a block whose status is 0, in order, in the first places of `at`: their
/// number. Every row is written to the next free place, which moves on past it only if it
/// is kept: no branch on the status (half a block's impacts may be left out, at random).
pub(crate) fn kept_rows(status: &[u8], at: &mut [u16; BLOCK]) -> usize {
    assert!(status.len() <= BLOCK, "a block of at most {BLOCK} rows");
    let mut j = 0;
    for (r, &c) in status.iter().enumerate() {
        // `j <= r < BLOCK`.
        at[j.min(BLOCK - 1)] = r as u16;
        j += usize::from(c == 0);
    }
    j
}

/// As [`block`] over the rows `kept` (increasing, from [`kept_rows`]), moved to the front
/// of `x` first: the same bits as those rows alone.
pub(crate) fn block_mut(
    x: &mut [f64],
    d: usize,
    kept: &[u16],
    edges: Option<&Edges>,
    wide: Level,
) -> Vec<Column> {
    compact(x, d, kept);
    kept_block(&x[..kept.len() * d], d, edges, wide)
}

/// Every row of `x` kept.
fn kept_block(x: &[f64], d: usize, edges: Option<&Edges>, wide: Level) -> Vec<Column> {
    let shift = shift_of(x, d);
    let sh = &shift[..];
    match wide {
        Level::Avx512 => vectorize::<f64, 8, _>(
            #[inline(always)]
            || one_block::<8>(x, d, sh, edges),
        ),
        Level::Avx2 => vectorize::<f64, 4, _>(
            #[inline(always)]
            || one_block::<4>(x, d, sh, edges),
        ),
        Level::Portable => one_block::<2>(x, d, sh, edges),
    }
}

/// The rows `kept` (increasing) moved, in order, to the front of `x`: only they are read,
/// once for every column of the block (a row moves to a place no later than its own, so no
/// row is overwritten before it is read). The rows before the first one left out are already
/// in place and stay there (a block with none left out does not come here at all).
fn compact(x: &mut [f64], d: usize, kept: &[u16]) {
    let skip = kept
        .iter()
        .zip(0u16..)
        .take_while(|(&r, j)| r == *j)
        .count();
    let kept = &kept[skip..];
    match d {
        1 => compact_rows::<1>(x, kept, skip),
        2 => compact_rows::<2>(x, kept, skip),
        3 => compact_rows::<3>(x, kept, skip),
        4 => compact_rows::<4>(x, kept, skip),
        6 => compact_rows::<6>(x, kept, skip),
        8 => compact_rows::<8>(x, kept, skip),
        _ => {
            for (j, &r) in (skip..).zip(kept) {
                let r = r as usize;
                x.copy_within(r * d..(r + 1) * d, j * d);
            }
        }
    }
}

/// Rows `kept` to places `skip`, `skip + 1`, … of `x`.
#[inline(always)]
fn compact_rows<const D: usize>(x: &mut [f64], kept: &[u16], skip: usize) {
    let rows = x.len() / D;
    let x = &mut x[..rows * D];
    assert!(
        kept.last().is_none_or(|&r| (r as usize) < rows),
        "a kept row past the block"
    );
    for (j, &r) in (skip..).zip(kept) {
        let r = r as usize;
        let row: [f64; D] = x[r * D..(r + 1) * D].try_into().expect("a row");
        x[j * D..(j + 1) * D].copy_from_slice(&row);
    }
}

/// Each column's shift: its first finite value (0 if it has none).
fn shift_of(x: &[f64], d: usize) -> Vec<f64> {
    let mut shift = vec![0.0; d];
    let mut found = vec![false; d];
    let mut left = d;
    for row in x.chunks_exact(d) {
        for j in 0..d {
            if !found[j] && row[j].is_finite() {
                (shift[j], found[j]) = (row[j], true);
                left -= 1;
            }
        }
        if left == 0 {
            break;
        }
    }
    shift
}

/// The positions' period: a block's `w` positions are a multiple of it whatever the level, so
/// that every level sums the same values at each position.
const SPAN: usize = 8;
/// Values the tiles of a block go down together (16 kB).
const SUB: usize = 2048;

/// One block, every row kept: one pass for the shifted sums and extrema, and one for the
/// histogram when asked. The first pass assumes every value finite, which leaves each
/// position's first sum finite exactly when they were (or it overflowed); where one is not,
/// the pass is taken again with every value tested, which gives the same bits where they
/// are finite.
#[inline(always)]
fn one_block<const L: usize>(
    x: &[f64],
    d: usize,
    shift: &[f64],
    edges: Option<&Edges>,
) -> Vec<Column> {
    let kept = (x.len() / d) as u64;
    // `g` rows side by side, `w = d·g` positions, a whole number of `L`-lane tiles whatever
    // `d` is.
    let g = SPAN / gcd(d, SPAN);
    let w = d * g;
    let mut acc = Sums::new(w);
    sums::<L, false>(x, d, w, shift, &mut acc);
    let finite = acc.s1.iter().all(|s| s.is_finite());
    if !finite {
        acc = Sums::new(w);
        sums::<L, true>(x, d, w, shift, &mut acc);
    }
    let bins = edges.map_or(0, |e| e.bins());
    let mut out: Vec<Column> = (0..d)
        .map(|j| {
            let mut s = [0.0f64; 3];
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for t in (j..w).step_by(d) {
                s[0] += acc.n[t];
                s[1] += acc.s1[t];
                s[2] += acc.s2[t];
                lo = lo.min(acc.lo[t]);
                hi = hi.max(acc.hi[t]);
            }
            let n = if finite { kept } else { s[0] as u64 };
            let mut m = Moments {
                count: n,
                missing: kept - n,
                ..Moments::default()
            };
            if n > 0 {
                let n = n as f64;
                let dm = s[1] / n;
                m.mean = shift[j] + dm;
                m.m2 = (s[2] - s[1] * dm).max(0.0);
                (m.min, m.max) = (lo, hi);
            }
            Column {
                moments: m,
                ..Column::empty(bins)
            }
        })
        .collect();
    if let Some(e) = edges {
        let (first, last) = (e.e[0], e.e[e.bins()]);
        for row in x.chunks_exact(d) {
            for (c, &v) in out.iter_mut().zip(row) {
                // Not finite: in no bin (counted apart with the moments).
                if !v.is_finite() {
                    continue;
                }
                if v < first {
                    c.under += 1;
                } else if v > last {
                    c.over += 1;
                } else {
                    c.counts[e.bin(v)] += 1;
                }
            }
        }
    }
    out
}

/// Every position's sums (`CAREFUL`: the finite values only, counted) down a block's groups
/// of `g` rows, a tile of `L` positions kept in registers down a run of [`SUB`] values.
#[inline(always)]
fn sums<const L: usize, const CAREFUL: bool>(
    x: &[f64],
    d: usize,
    w: usize,
    shift: &[f64],
    acc: &mut Sums,
) {
    let groups = x.len() / w;
    let span = (SUB / w).max(1);
    for first in (0..groups).step_by(span) {
        for p in (0..w).step_by(L) {
            let sh = Pack(std::array::from_fn(|l| shift[(p + l) % d]));
            let mut t = acc.get::<L>(p);
            for q in first..groups.min(first + span) {
                let at = q * w + p;
                t.take::<CAREFUL>(Pack(x[at..at + L].try_into().expect("a tile")), sh);
            }
            acc.put(p, &t);
        }
    }
    // The rows after the last whole group, at positions 0..d.
    for row in x[groups * w..].chunks_exact(d) {
        for j in 0..d {
            acc.take::<CAREFUL>(j, row[j], shift[j]);
        }
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// A tile's running sums, position by position: count, shifted first and second powers,
/// extrema of the finite values (counts in f64: exact far beyond a block's size).
struct Tile<const L: usize> {
    n: Pack<L>,
    s1: Pack<L>,
    s2: Pack<L>,
    lo: Pack<L>,
    hi: Pack<L>,
}

impl<const L: usize> Tile<L> {
    /// `v` added, shifted by `sh` (`CAREFUL`: its finite lanes only, counted).
    #[inline(always)]
    fn take<const CAREFUL: bool>(&mut self, v: Pack<L>, sh: Pack<L>) {
        if !CAREFUL {
            let y = v - sh;
            self.s1 += y;
            self.s2 += y * y;
            self.lo = v.lt(self.lo).select(v, self.lo);
            self.hi = v.gt(self.hi).select(v, self.hi);
            return;
        }
        let ok = v.is_finite();
        let zero = Pack::splat(0.0);
        let y = ok.select(v - sh, zero);
        self.n += ok.select(Pack::splat(1.0), zero);
        self.s1 += y;
        self.s2 += y * y;
        let a = ok.select(v, Pack::splat(f64::INFINITY));
        let b = ok.select(v, Pack::splat(f64::NEG_INFINITY));
        self.lo = a.lt(self.lo).select(a, self.lo);
        self.hi = b.gt(self.hi).select(b, self.hi);
    }
}

/// A block's sums at each of its `w` positions.
struct Sums {
    n: Vec<f64>,
    s1: Vec<f64>,
    s2: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl Sums {
    fn new(w: usize) -> Self {
        Sums {
            n: vec![0.0; w],
            s1: vec![0.0; w],
            s2: vec![0.0; w],
            lo: vec![f64::INFINITY; w],
            hi: vec![f64::NEG_INFINITY; w],
        }
    }

    /// The sums at positions `p..p + L` as a tile.
    #[inline(always)]
    fn get<const L: usize>(&self, p: usize) -> Tile<L> {
        let at = |v: &[f64]| Pack(v[p..p + L].try_into().expect("a tile"));
        Tile {
            n: at(&self.n),
            s1: at(&self.s1),
            s2: at(&self.s2),
            lo: at(&self.lo),
            hi: at(&self.hi),
        }
    }

    /// A tile's sums at positions `p..p + L`.
    #[inline(always)]
    fn put<const L: usize>(&mut self, p: usize, t: &Tile<L>) {
        let r = p..p + L;
        self.n[r.clone()].copy_from_slice(&t.n.0);
        self.s1[r.clone()].copy_from_slice(&t.s1.0);
        self.s2[r.clone()].copy_from_slice(&t.s2.0);
        self.lo[r.clone()].copy_from_slice(&t.lo.0);
        self.hi[r].copy_from_slice(&t.hi.0);
    }

    /// `v` added at position `t`, shifted by `sh`: a tile's lane's arithmetic.
    #[inline(always)]
    fn take<const CAREFUL: bool>(&mut self, t: usize, v: f64, sh: f64) {
        let ok = !CAREFUL || v.is_finite();
        let y = if ok { v - sh } else { 0.0 };
        if CAREFUL {
            self.n[t] += if ok { 1.0 } else { 0.0 };
        }
        self.s1[t] += y;
        self.s2[t] += y * y;
        if ok && v < self.lo[t] {
            self.lo[t] = v;
        }
        if ok && v > self.hi[t] {
            self.hi[t] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        (mean, x.iter().map(|v| (v - mean) * (v - mean)).sum())
    }

    #[test]
    fn moments_match_two_pass_and_merge_in_order() {
        let x: Vec<f64> = (0..10_000)
            .map(|i| 1e6 + ((i * 7919) % 1000) as f64 * 1e-3)
            .collect();
        let c = &reduce(&x, 1, None, None, 1).unwrap()[0];
        let (mean, m2) = naive(&x);
        assert_eq!(c.moments.count, 10_000);
        assert!((c.moments.mean - mean).abs() <= 1e-9);
        assert!((c.moments.m2 - m2).abs() <= 1e-9 * m2);
        let par = &reduce(&x, 1, None, None, 2).unwrap()[0];
        assert_eq!(c, par);
    }

    #[test]
    fn status_and_non_finite_are_left_out() {
        let x = [1.0, f64::NAN, 3.0, 100.0, f64::INFINITY, 5.0];
        let s = [0u8, 0, 0, 4, 0, 0];
        let c = &reduce(&x, 1, Some(&s), None, 1).unwrap()[0];
        assert_eq!(c.moments.count, 3);
        assert_eq!(c.moments.missing, 2);
        assert_eq!(c.moments.mean, 3.0);
        assert_eq!((c.moments.min, c.moments.max), (1.0, 5.0));
    }

    /// Rows of `d` columns with NaN, ±∞ and statuses scattered through them.
    fn awkward(rows: usize, d: usize) -> (Vec<f64>, Vec<u8>) {
        let x = (0..rows * d)
            .map(|i| match i % 101 {
                7 => f64::NAN,
                13 => f64::INFINITY,
                29 => f64::NEG_INFINITY,
                _ => ((i * 7919) % 1013) as f64 * 0.37 - 150.0 + (i % d) as f64 * 1e3,
            })
            .collect();
        let s = (0..rows).map(|r| u8::from(r % 5 == 0) * 3).collect();
        (x, s)
    }

    #[test]
    fn columns_match_two_pass_over_the_kept_finite_values() {
        for d in [1, 2, 3, 6, 7, 13] {
            let rows = 3 * BLOCK + 17 * d + 5;
            let (x, s) = awkward(rows, d);
            let cols = reduce(&x, d, Some(&s), None, 1).unwrap();
            for (j, c) in cols.iter().enumerate() {
                let kept: Vec<f64> = (0..rows)
                    .filter(|&r| s[r] == 0)
                    .map(|r| x[r * d + j])
                    .collect();
                let fin: Vec<f64> = kept.iter().copied().filter(|v| v.is_finite()).collect();
                let (mean, m2) = naive(&fin);
                let m = &c.moments;
                assert_eq!(m.count, fin.len() as u64, "d {d} column {j}");
                assert_eq!(m.missing, (kept.len() - fin.len()) as u64);
                assert!(
                    (m.mean - mean).abs() <= 1e-12 * mean.abs().max(1.0),
                    "{} {mean}",
                    m.mean
                );
                assert!((m.m2 - m2).abs() <= 1e-12 * m2);
                let lo = fin.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = fin.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                assert_eq!((m.min, m.max), (lo, hi));
            }
        }
    }

    #[test]
    fn every_level_gives_the_bits_of_the_portable_level() {
        let top = level::Config::here().cpu_level();
        let edges: Vec<f64> = (0..=20).map(|i| -200.0 + 700.0 * i as f64).collect();
        let edges = Edges::new(&edges).unwrap();
        for d in [1, 3, 6, 7, 16] {
            let (x, s) = awkward(BLOCK - 3, d);
            for kept in [Kept::All, Kept::Ok(&s)] {
                let base = bits(&block(&x, d, kept, Some(&edges), Level::Portable));
                for &l in Level::built().iter().filter(|&&l| l <= top) {
                    assert_eq!(
                        bits(&block(&x, d, kept, Some(&edges), l)),
                        base,
                        "d {d} at {}",
                        l.name()
                    );
                }
            }
        }
    }

    /// Finite rows of `d` columns, every third row left out.
    fn finite(rows: usize, d: usize) -> (Vec<f64>, Vec<u8>) {
        let x = (0..rows * d)
            .map(|i| ((i * 7919) % 1013) as f64 * 0.37 - 150.0 + (i % d) as f64 * 1e3)
            .collect();
        let s = (0..rows).map(|r| u8::from(r % 3 == 1) * 5).collect();
        (x, s)
    }

    fn bits(c: &[Column]) -> Vec<u64> {
        c.iter()
            .flat_map(|c| {
                let m = &c.moments;
                [m.mean, m.m2, m.min, m.max]
                    .map(f64::to_bits)
                    .into_iter()
                    .chain(
                        [m.count, m.missing, c.under, c.over]
                            .into_iter()
                            .chain(c.counts.clone()),
                    )
            })
            .collect()
    }

    #[test]
    fn a_block_with_rows_left_out_gives_the_bits_of_its_kept_rows_alone() {
        let edges: Vec<f64> = (0..=20).map(|i| -200.0 + 700.0 * i as f64).collect();
        let e = Edges::new(&edges).unwrap();
        let top = level::Config::here().cpu_level();
        for d in [1, 3, 5, 6, 7] {
            for (x, drawn) in [finite(BLOCK - 5, d), awkward(BLOCK - 5, d)] {
                // As drawn; its first thousand rows kept (left in place); every row kept (no
                // row moved).
                let mut front = drawn.clone();
                front[..1000].fill(0);
                let every = vec![0; drawn.len()];
                for s in [drawn, front, every] {
                    let kept: Vec<f64> = x
                        .chunks_exact(d)
                        .zip(&s)
                        .filter(|(_, &c)| c == 0)
                        .flat_map(|(r, _)| r.to_vec())
                        .collect();
                    for &l in Level::built().iter().filter(|&&l| l <= top) {
                        let got = block(&x, d, Kept::Ok(&s), Some(&e), l);
                        let alone = block(&kept, d, Kept::All, Some(&e), l);
                        assert_eq!(bits(&got), bits(&alone), "d {d} at {}", l.name());
                        assert!(got.iter().all(|c| c.moments.count > 0));
                    }
                }
            }
        }
    }

    #[test]
    fn the_careful_pass_gives_the_bits_of_the_fast_pass() {
        let edges: Vec<f64> = (0..=20).map(|i| -200.0 + 700.0 * i as f64).collect();
        let e = Edges::new(&edges).unwrap();
        let top = level::Config::here().cpu_level();
        for d in [2, 3, 6] {
            let (x, s) = finite(BLOCK - 7, d);
            // One kept value of column 0 made NaN sends the whole block down the careful
            // pass; the other columns' statistics are unchanged, to the bit.
            let mut y = x.clone();
            y[3 * d] = f64::NAN;
            for &l in Level::built().iter().filter(|&&l| l <= top) {
                for kept in [Kept::All, Kept::Ok(&s)] {
                    let fast = block(&x, d, kept, Some(&e), l);
                    let careful = block(&y, d, kept, Some(&e), l);
                    assert_eq!(
                        bits(&fast[1..]),
                        bits(&careful[1..]),
                        "d {d} at {}",
                        l.name()
                    );
                    assert_eq!(careful[0].moments.missing, 1);
                    assert_eq!(careful[0].moments.count + 1, fast[0].moments.count);
                }
            }
        }
    }

    #[test]
    fn no_kept_row_and_no_finite_kept_value_give_empty_columns() {
        let x = [1.0, f64::NAN, 2.0, f64::INFINITY, 3.0, f64::NAN];
        let none = block(&x, 2, Kept::Ok(&[1, 2, 3]), None, Level::Portable);
        for c in &none {
            assert_eq!((c.moments.count, c.moments.missing), (0, 0));
        }
        let c = block(&x, 2, Kept::Ok(&[0, 0, 7]), None, Level::Portable);
        assert_eq!((c[0].moments.count, c[0].moments.missing), (2, 0));
        assert_eq!((c[0].moments.mean, c[0].moments.max), (1.5, 2.0));
        assert_eq!((c[1].moments.count, c[1].moments.missing), (0, 2));
    }

    #[test]
    fn histogram_follows_the_edges() {
        let e: Vec<f64> = (0..=10).map(|i| i as f64 * 0.1).collect();
        let x: Vec<f64> = (0..=1000).map(|i| i as f64 * 1e-3 - 0.05).collect();
        let c = &reduce(&x, 1, None, Some(&e), 1).unwrap()[0];
        for (b, &k) in c.counts.iter().enumerate() {
            let want = x
                .iter()
                .filter(|&&v| v >= e[b] && (v < e[b + 1] || (b == 9 && v <= e[10])))
                .count() as u64;
            assert_eq!(k, want, "bin {b}");
        }
        assert_eq!(c.under, x.iter().filter(|&&v| v < 0.0).count() as u64);
        assert_eq!(c.over, x.iter().filter(|&&v| v > 1.0).count() as u64);
        let uneven = [0.0, 0.5, 0.6, 2.0];
        let u = &reduce(&x, 1, None, Some(&uneven), 1).unwrap()[0];
        assert_eq!(
            u.counts.iter().sum::<u64>() + u.under + u.over,
            x.len() as u64
        );
    }

    #[test]
    fn tally_counts_every_code() {
        let codes: Vec<u8> = (0..100_003u32).map(|i| (i % 7) as u8).collect();
        let t = tally(&codes);
        assert_eq!(t.iter().sum::<u64>(), 100_003);
        assert_eq!(t[3], codes.iter().filter(|&&c| c == 3).count() as u64);
    }
}
