//! How a batch of impact problems is described to the core: borrowed, row-major operands,
//! each either per impact or shared by the whole batch (NumPy broadcasting, stride 0).

use std::marker::PhantomData;

use crate::memory::Lines;
use crate::simd::level::Level;

/// One input array: `rows × len`, each row `len` contiguous entries, the rows `stride ≥ len`
/// entries apart (a NumPy view of every other field, a column block of a state array: no
/// copy), where `rows` is the batch size (one row per impact) or 1 (shared by every
/// impact, factored once). Only the rows are ever read: the memory between them is not
/// the operand's (another thread may be writing it).
#[derive(Clone, Copy, Debug)]
pub struct Operand<'a, T> {
    first: *const T,
    rows: usize,
    len: usize,
    stride: usize,
    _rows: PhantomData<&'a [T]>,
}

// SAFETY: an `Operand` is a shared borrow of its rows (see `from_raw_parts`), as `&[T]`.
unsafe impl<T: Sync> Send for Operand<'_, T> {}
// SAFETY: as above.
unsafe impl<T: Sync> Sync for Operand<'_, T> {}

impl<'a, T> Operand<'a, T> {
    /// `data` holds `rows` rows of `len` entries, one after another; `rows == 1` means
    /// shared.
    pub fn new(data: &'a [T], len: usize) -> Result<Self, Error> {
        if len == 0 || !data.len().is_multiple_of(len) {
            return Err(Error::Shape(format!(
                "operand of {} entries is not a whole number of rows of {len}",
                data.len()
            )));
        }
        // SAFETY: row `i` is `data[i·len..(i + 1)·len]`, borrowed for `'a`.
        Ok(unsafe { Self::from_raw_parts(data.as_ptr(), data.len() / len, len, len) })
    }
    /// `rows` rows of `len` entries, row `i` at `first + i·stride`; `rows == 1` means
    /// shared.
    ///
    /// # Safety
    /// For every `i < rows`, the `len` entries at `first + i·stride` are initialised,
    /// properly aligned, and neither freed nor written for `'a` (as if borrowed by a
    /// `&'a [T]` each); `stride ≥ len` (rows do not overlap).
    pub unsafe fn from_raw_parts(first: *const T, rows: usize, len: usize, stride: usize) -> Self {
        debug_assert!(stride >= len);
        Self {
            first,
            rows,
            len,
            stride,
            _rows: PhantomData,
        }
    }
    /// A shared operand (one row for the whole batch).
    pub fn shared(data: &'a [T]) -> Self {
        // SAFETY: the one row is `data`, borrowed for `'a`.
        unsafe { Self::from_raw_parts(data.as_ptr(), 1, data.len(), data.len()) }
    }
    pub fn rows(&self) -> usize {
        self.rows
    }
    pub fn is_shared(&self) -> bool {
        self.rows == 1
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// The first entry of the first row (the SIMD layer's views start from it).
    #[inline(always)]
    pub(crate) fn as_ptr(&self) -> *const T {
        self.first
    }
    /// Entries from the start of one row to the start of the next.
    #[inline(always)]
    pub(crate) fn stride(&self) -> usize {
        self.stride
    }
    /// Rows `r` of a per-impact operand (a shared one as it is).
    pub fn rows_in(&self, r: std::ops::Range<usize>) -> Self {
        if self.is_shared() {
            // SAFETY: the operand's own parts.
            return unsafe { Self::from_raw_parts(self.first, 1, self.len, self.stride) };
        }
        assert!(
            r.start <= r.end && r.end <= self.rows,
            "rows {r:?} of {}",
            self.rows
        );
        // SAFETY: rows r.start..r.end lie within the operand's rows (asserted), at its stride.
        unsafe {
            Self::from_raw_parts(
                self.first.add(r.start * self.stride),
                r.end - r.start,
                self.len,
                self.stride,
            )
        }
    }

    /// The row of impact `i`.
    #[inline(always)]
    pub fn row(&self, i: usize) -> &'a [T] {
        let i = if self.is_shared() { 0 } else { i };
        assert!(i < self.rows, "row {i} of an operand of {} rows", self.rows);
        // SAFETY: row `i < rows` is `len` valid entries borrowed for `'a`
        // (`from_raw_parts`).
        unsafe { std::slice::from_raw_parts(self.first.add(i * self.stride), self.len) }
    }
}

/// The kinetic metric `T = ½ vᵀ M v`.
#[derive(Clone, Copy, Debug)]
pub enum Mass<'a, T> {
    /// Point masses in Cartesian coordinates (paper §1–2): `M = diag(mass)`, rows of `m`.
    Diagonal(Operand<'a, T>),
    /// Lagrangian coordinates (paper §4): dense SPD `M`, rows of `m*m` (row-major).
    Dense(Operand<'a, T>),
}

impl<T> Mass<'_, T> {
    pub fn operand(&self) -> &Operand<'_, T> {
        match self {
            Mass::Diagonal(o) | Mass::Dense(o) => o,
        }
    }
}

/// A batch of impact problems.
#[derive(Clone, Copy, Debug)]
pub struct Batch<'a, T> {
    /// Degrees of freedom.
    pub m: usize,
    /// Bilateral rows (0 for none).
    pub k: usize,
    pub mass: Mass<'a, T>,
    /// `G`, rows of `k*m` (row-major k × m); `None` when `k == 0`.
    pub bilateral: Option<Operand<'a, T>>,
    /// `n = ∂φ/∂q`, rows of `m`.
    pub normal: Operand<'a, T>,
    /// Restitution `e ∈ [0, 1]`, rows of 1.
    pub restitution: Operand<'a, T>,
}

impl<'a, T> Batch<'a, T> {
    /// Impacts `r` of the batch (shared operands as they are).
    pub fn rows_in(&self, r: std::ops::Range<usize>) -> Batch<'a, T> {
        Batch {
            m: self.m,
            k: self.k,
            mass: match &self.mass {
                Mass::Diagonal(o) => Mass::Diagonal(o.rows_in(r.clone())),
                Mass::Dense(o) => Mass::Dense(o.rows_in(r.clone())),
            },
            bilateral: self.bilateral.as_ref().map(|g| g.rows_in(r.clone())),
            normal: self.normal.rows_in(r.clone()),
            restitution: self.restitution.rows_in(r),
        }
    }
}

impl<T> Batch<'_, T> {
    /// The batch size implied by the operands (with the velocities `v`), or a shape error.
    pub fn count(&self, v: &Operand<'_, T>) -> Result<usize, Error> {
        let mut n: Option<usize> = None;
        let mut add = |o: &Operand<'_, T>, name: &str, want: usize| -> Result<(), Error> {
            if o.len() != want {
                return Err(Error::Shape(format!(
                    "{name} has rows of {} entries, expected {want}",
                    o.len()
                )));
            }
            if !o.is_shared() {
                match n {
                    Some(n0) if n0 != o.rows() => {
                        return Err(Error::Shape(format!(
                            "{name} has {} rows but another operand has {n0}",
                            o.rows()
                        )))
                    }
                    _ => n = Some(o.rows()),
                }
            }
            Ok(())
        };
        let (m, k) = (self.m, self.k);
        add(v, "v", m)?;
        add(&self.normal, "normal", m)?;
        match &self.mass {
            Mass::Diagonal(o) => add(o, "mass", m)?,
            Mass::Dense(o) => add(o, "mass_matrix", m * m)?,
        }
        match (&self.bilateral, k) {
            (None, 0) => {}
            (Some(g), k) if k > 0 => add(g, "bilateral", k * m)?,
            _ => return Err(Error::Shape("bilateral rows and k disagree".into())),
        }
        add(&self.restitution, "restitution", 1)?;
        if k >= m {
            return Err(Error::Shape(format!(
                "k = {k} bilateral rows need m > k, m = {m}"
            )));
        }
        Ok(n.unwrap_or(1))
    }
}

/// Which algorithm solves each impact.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// `Reflect`, with the impacts whose condition estimate exceeds `1/sqrt(eps)` solved
    /// again in twice the working precision (the default).
    Auto,
    /// Metric transform, ordered Householder QR of `[L⁻¹Gᵀ | L⁻¹n]`, reflection (paper §5).
    Reflect,
    /// Range-space solve of eqs. (2.3)–(2.4): Cholesky of `M` and of `GM⁻¹Gᵀ`.
    Schur,
    /// The saddle-point system `[M Gᵀ n; G 0 0; nᵀ 0 0]` by pivoted LU.
    Kkt,
}

/// Arithmetic used inside the kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// The input dtype's own arithmetic.
    Working,
    /// Twice the working precision (double-double for f64, f64 for f32), rounded at the end.
    Extended,
}

/// Options that apply to a whole call.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    pub method: Method,
    pub precision: Precision,
    /// INADMISSIBLE when `|G_j v| > admissible_tol · ‖L⁻¹G_jᵀ‖ ‖Lᵀv‖` for a row `j`.
    pub admissible_tol: f64,
    /// Worker threads; 0 = rayon's default pool.
    pub threads: usize,
    /// Which optional outputs to compute and return.
    pub outputs: Outputs,
    /// The SIMD level the batch kernels run at; `None`: the process's (the best this CPU
    /// runs, or `CAROM_SIMD`'s). Every level gives the same bits.
    pub simd: Option<Level>,
}

/// The optional outputs (`v`, `mu` and `status` are always returned). An output not asked
/// for is neither computed nor stored: its vector in [`Outcome`] is empty.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Outputs {
    pub dv: bool,
    pub lam: bool,
    pub energy_error: bool,
    pub cond: bool,
}

impl Default for Outputs {
    fn default() -> Self {
        Self {
            dv: true,
            lam: true,
            energy_error: true,
            cond: true,
        }
    }
}

impl Default for Options {
    fn default() -> Self {
        Self {
            method: Method::Auto,
            precision: Precision::Working,
            admissible_tol: f64::NAN, // NaN: the dtype's sqrt(eps)
            threads: 0,
            outputs: Outputs::default(),
            simd: None,
        }
    }
}

/// Results of a batch, row-major, `n` impacts.
#[derive(Clone, Debug, Default)]
pub struct Outcome<T> {
    pub v: Lines<T>,
    pub dv: Lines<T>,
    pub mu: Lines<T>,
    pub lam: Lines<T>,
    pub status: Lines<u8>,
    pub energy_error: Lines<T>,
    /// Each impact's condition estimate, a property of the problem (whatever the method,
    /// and whether `M` is given as point masses or as a matrix): the results' relative
    /// errors (`Δv` in the kinetic norm, `μ`, `λ`) are expected within a small multiple of
    /// `cond · eps` for `Method::Reflect` (the comparison methods, unstable, can exceed it).
    /// The product of `‖ñ‖/|r|` (how nearly the normal lies in the span of the bilateral
    /// rows, in the kinetic metric), `max_j ‖L⁻¹G_jᵀ‖/|R_jj|` (how nearly the rows are
    /// dependent) and, for a dense `M`, the condition of `M` scaled to unit diagonal
    /// (`max_i M_ii / d_i` over its Cholesky pivots `d_i`): a diagonal scaling of `M`, and so
    /// a ratio of masses alone, changes no accuracy (van der Sluis; Stewart 1989). A lower
    /// estimate of each factor. `Method::Auto` solves again in twice the precision the
    /// impacts with `cond > 1/√eps`. 1 for a perfectly conditioned impact, 0 where flagged.
    pub cond: Lines<T>,
}

/// Borrowed output buffers (for writing a batch into arrays the caller reuses), row-major
/// like [`Outcome`]; an output not asked for is an empty slice.
#[derive(Debug)]
pub struct OutcomeMut<'a, T> {
    pub v: &'a mut [T],
    pub dv: &'a mut [T],
    pub mu: &'a mut [T],
    pub lam: &'a mut [T],
    pub status: &'a mut [u8],
    pub energy_error: &'a mut [T],
    pub cond: &'a mut [T],
}

impl<T> OutcomeMut<'_, T> {
    /// The bytes of all the buffers.
    pub fn bytes(&self) -> usize {
        let t = std::mem::size_of::<T>();
        (self.v.len() + self.dv.len() + self.mu.len() + self.lam.len()) * t
            + (self.energy_error.len() + self.cond.len()) * t
            + self.status.len()
    }
}

impl<T> Outcome<T> {
    pub fn as_mut(&mut self) -> OutcomeMut<'_, T> {
        OutcomeMut {
            v: &mut self.v,
            dv: &mut self.dv,
            mu: &mut self.mu,
            lam: &mut self.lam,
            status: &mut self.status,
            energy_error: &mut self.energy_error,
            cond: &mut self.cond,
        }
    }
}

impl<T> OutcomeMut<'_, T> {
    /// A shape error unless the buffers fit `n` impacts of `m` coordinates and `k` rows
    /// with the optional outputs `want`.
    pub fn check(&self, n: usize, m: usize, k: usize, want: &Outputs) -> Result<(), Error> {
        let fits = |name: &str, len: usize, on: bool, need: usize| {
            if len == if on { need } else { 0 } || (!on && len == need) {
                Ok(())
            } else {
                Err(Error::Shape(format!(
                    "output {name} has {len} entries, expected {}",
                    if on { need } else { 0 }
                )))
            }
        };
        fits("v", self.v.len(), true, n * m)?;
        fits("dv", self.dv.len(), want.dv, n * m)?;
        fits("mu", self.mu.len(), true, n)?;
        fits("lam", self.lam.len(), want.lam, n * k)?;
        fits("status", self.status.len(), true, n)?;
        fits(
            "energy_error",
            self.energy_error.len(),
            want.energy_error,
            n,
        )?;
        fits("cond", self.cond.len(), want.cond, n)
    }
}

/// Whole-call problems (never per-impact ones, which are statuses).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Error {
    Shape(String),
    Unsupported(String),
    /// A value the call cannot run with (a start outside its table, a restitution beyond
    /// [0, 1]).
    Value(String),
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Error::Shape(s) | Error::Unsupported(s) | Error::Value(s) => f.write_str(s),
        }
    }
}

impl std::error::Error for Error {}
