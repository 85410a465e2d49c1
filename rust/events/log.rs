//! The log of a run's impacts: written while the systems run as pieces of rows (a system's
//! impacts in order, or a chunk's systems one after another), one row a push; joined at the
//! end into columns, in the systems' order, in one pass over memory that a later run reuses
//! ([`crate::memory`]).

use rayon::prelude::*;

use crate::api::Status;
use crate::memory::{take, Lines};

/// One impact.
#[derive(Clone, Copy, Debug)]
pub struct Row {
    pub system: u64,
    pub time: f64,
    pub mu: f64,
    /// Index into the constraints.
    pub constraint: u32,
    /// The impact's status (`Status` as `u8`).
    pub status: u8,
}

/// Consecutive impacts of a run (by system, then time); with states, `q` at each impact and
/// `v` just after it, rows of `m`.
#[derive(Clone, Debug, Default)]
pub struct Log {
    on: bool,
    states: bool,
    pub rows: Vec<Row>,
    pub q: Vec<f64>,
    pub v: Vec<f64>,
}

impl Log {
    /// A log that keeps impacts if `on`, and their states too if `states`.
    pub(super) fn new(on: bool, states: bool) -> Self {
        Self {
            on,
            states: on && states,
            ..Default::default()
        }
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn push(
        &mut self,
        system: usize,
        time: f64,
        constraint: usize,
        mu: f64,
        status: Status,
        q: &[f64],
        v: &[f64],
    ) {
        if !self.on {
            return;
        }
        self.rows.push(Row {
            system: system as u64,
            time,
            mu,
            constraint: constraint as u32,
            status: status as u8,
        });
        if self.states {
            self.q.extend_from_slice(q);
            self.v.extend_from_slice(v);
        }
    }

    /// Room for `rows` more impacts of `m` coordinates.
    pub(super) fn reserve(&mut self, rows: usize, m: usize) {
        if !self.on {
            return;
        }
        self.rows.reserve(rows);
        if self.states {
            self.q.reserve(rows * m);
            self.v.reserve(rows * m);
        }
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

/// A run's impacts as columns, by system and then time (`q` and `v`: rows of `m`, empty
/// without states).
#[derive(Clone, Debug, Default)]
pub struct Columns {
    pub system: Lines<i64>,
    pub time: Lines<f64>,
    pub constraint: Lines<i64>,
    pub mu: Lines<f64>,
    pub status: Lines<u8>,
    pub q: Lines<f64>,
    pub v: Lines<f64>,
}

/// One piece's share of the columns.
struct Share<'a> {
    system: &'a mut [i64],
    time: &'a mut [f64],
    constraint: &'a mut [i64],
    mu: &'a mut [f64],
    status: &'a mut [u8],
    q: &'a mut [f64],
    v: &'a mut [f64],
}

impl Share<'_> {
    fn fill(self, piece: &Log) {
        for (j, r) in piece.rows.iter().enumerate() {
            self.system[j] = r.system as i64;
            self.time[j] = r.time;
            self.constraint[j] = i64::from(r.constraint);
            self.mu[j] = r.mu;
            self.status[j] = r.status;
        }
        self.q.copy_from_slice(&piece.q);
        self.v.copy_from_slice(&piece.v);
    }
}

impl Columns {
    /// The pieces joined in order, `m` coordinates a state row (`states`: the pieces hold
    /// them), on the pool's threads if `parallel`.
    pub(super) fn join(pieces: &[Log], m: usize, states: bool, parallel: bool) -> Self {
        let lens: Vec<usize> = pieces.iter().map(Log::len).collect();
        let rows: usize = lens.iter().sum();
        let w = if states { m } else { 0 };
        let mut c = Self {
            system: take(rows),
            time: take(rows),
            constraint: take(rows),
            mu: take(rows),
            status: take(rows),
            q: take(rows * w),
            v: take(rows * w),
        };
        let wide: Vec<usize> = lens.iter().map(|k| k * w).collect();
        let shares = cut(&mut c.system, &lens)
            .zip(cut(&mut c.time, &lens))
            .zip(cut(&mut c.constraint, &lens))
            .zip(cut(&mut c.mu, &lens))
            .zip(cut(&mut c.status, &lens))
            .zip(cut(&mut c.q, &wide).zip(cut(&mut c.v, &wide)))
            .map(
                |(((((system, time), constraint), mu), status), (q, v))| Share {
                    system,
                    time,
                    constraint,
                    mu,
                    status,
                    q,
                    v,
                },
            )
            .zip(pieces)
            .collect::<Vec<_>>();
        if parallel {
            shares
                .into_par_iter()
                .with_min_len(16)
                .for_each(|(s, p)| s.fill(p));
        } else {
            shares.into_iter().for_each(|(s, p)| s.fill(p));
        }
        c
    }

    pub fn len(&self) -> usize {
        self.time.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }
}

/// `s` cut into consecutive pieces of `lens`.
fn cut<'a, T>(mut s: &'a mut [T], lens: &[usize]) -> impl Iterator<Item = &'a mut [T]> {
    let mut out = Vec::with_capacity(lens.len());
    for &k in lens {
        let (a, rest) = std::mem::take(&mut s).split_at_mut(k);
        out.push(a);
        s = rest;
    }
    out.into_iter()
}
