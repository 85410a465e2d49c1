//! The direct path of `carom.impact` and `carom.impact_map`: a call whose arrays the core
//! can read as they are — one dtype (float64 or float32), C-contiguous, each either one
//! entry per impact of the batch or one shared by the whole batch; or, for float64, nested
//! lists of Python numbers, copied here — goes straight to the core, without the Python
//! layer's checking and broadcasting (~15 µs, which was most of the cost of a small batch,
//! and more for lists), and so do its results into the caller's arrays
//! (`out=`) when they are of the right kind and share no memory with each other. Anything
//! else returns `None`, and the general path handles it, raising its errors: this path
//! only ever accepts calls the general one would accept, and gives the core the same
//! arrays, so the results are the same bits.

use std::panic::{catch_unwind, AssertUnwindSafe};

use numpy::ndarray::IxDyn;
use numpy::{
    Element, PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyReadwriteArrayDyn,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::{PyString, PyTuple};

use super::{caught, enter, extent, meet, method, numbers, precision, recycled, Recyclable};
use crate::api::{Batch, Mass, Method, Operand, Options, OutcomeMut, Outputs, Precision};
use crate::driver::Storage;
use crate::scalar::real::Real;

/// At most this many batch dimensions (more go the general way).
const MAX_BATCH: usize = 4;

/// The batch dimensions of an operand or a call: none for one shared by the batch (or for
/// a single impact).
#[derive(Clone, Copy, PartialEq, Eq, Debug, Default)]
struct Dims {
    d: [usize; MAX_BATCH],
    len: usize,
}

impl Dims {
    fn of(d: &[usize]) -> Option<Self> {
        let mut dims = Self::default();
        dims.d.get_mut(..d.len())?.copy_from_slice(d);
        dims.len = d.len();
        Some(dims)
    }
    fn as_slice(&self) -> &[usize] {
        &self.d[..self.len]
    }
    fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// An array argument the core can read in place: of `T`, C-contiguous, aligned, with
/// `core` trailing dimensions and at most [`MAX_BATCH`] batch dimensions before them.
struct Arg<'py, T: Element> {
    data: Data<'py, T>,
    /// Its dimensions, zero after.
    shape: [usize; MAX_BATCH + 2],
    ndim: usize,
    /// Its batch dimensions, none for an operand shared by the batch.
    batch: Dims,
}

/// An argument's entries: borrowed in place, or copied (an input the call also writes).
enum Data<'py, T: Element> {
    Borrowed(PyReadonlyArrayDyn<'py, T>),
    Copied(Vec<T>),
}

impl<'py, T: Element + Real> Arg<'py, T> {
    /// An array of `T` read in place or, for float64 (the dtype NumPy gives them), nested
    /// lists or tuples of Python numbers, copied.
    fn new(x: &Bound<'py, PyAny>, core: usize) -> Option<Self> {
        match x.cast::<PyArrayDyn<T>>() {
            Ok(a) => Self::array(a, core),
            Err(_) if is_f64::<T>() => Self::listed(x, core, Some),
            Err(_) => None,
        }
    }

    /// Nested lists of numbers, each entry passed through `entry` (`None`: not this way).
    fn listed(
        x: &Bound<'py, PyAny>,
        core: usize,
        entry: impl Fn(f64) -> Option<f64>,
    ) -> Option<Self> {
        let l = numbers::nested::<{ MAX_BATCH + 2 }>(x)?;
        let entries = l
            .entries
            .into_iter()
            .map(|x| entry(x).map(T::from_f64))
            .collect::<Option<Vec<_>>>()?;
        Some(Self {
            shape: l.shape,
            ndim: l.ndim,
            batch: Dims::of(l.shape.get(..l.ndim.checked_sub(core)?)?)?,
            data: Data::Copied(entries),
        })
    }

    fn array(a: &Bound<'py, PyArrayDyn<T>>, core: usize) -> Option<Self> {
        let nd = a.ndim();
        let aligned = (a.data() as usize).is_multiple_of(std::mem::align_of::<T>());
        if nd < core || !a.is_c_contiguous() || !aligned {
            return None;
        }
        let mut shape = [0; MAX_BATCH + 2];
        shape.get_mut(..nd)?.copy_from_slice(a.shape());
        Some(Self {
            shape,
            ndim: nd,
            batch: Dims::of(&a.shape()[..nd - core])?,
            data: Data::Borrowed(a.try_readonly().ok()?),
        })
    }

    /// The trailing (per-impact) dimensions.
    fn core(&self) -> &[usize] {
        &self.shape[self.batch.len..self.ndim]
    }

    fn entries(&self) -> Option<&[T]> {
        match &self.data {
            Data::Borrowed(a) => a.as_slice().ok(),
            Data::Copied(v) => Some(v),
        }
    }

    /// Read from a copy if the entries share memory with any of `written`.
    fn copy_if_written(&mut self, written: &[Option<(isize, isize)>]) -> Option<()> {
        let Data::Borrowed(a) = &self.data else {
            return Some(()); // copied already
        };
        let span = extent(a.as_untyped());
        if written.iter().any(|&w| meet(span, w)) {
            self.data = Data::Copied(self.entries()?.to_vec()); // the borrow ends here
        }
        Some(())
    }

    /// The core's view: one row per impact, or the one shared row.
    fn operand(&self, len: usize) -> Option<Operand<'_, T>> {
        let data = self.entries()?;
        if self.batch.is_empty() {
            Some(Operand::shared(data))
        } else {
            Operand::new(data, len).ok()
        }
    }
}

/// `restitution`: a Python number in `[0, 1]` (shared), or an array of `T` of one entry
/// per impact (of the batch's shape) or one in all (0-D), every entry in `[0, 1]`.
enum Restitution<'py, T: Element> {
    Number([T; 1]),
    Array(Arg<'py, T>),
}

impl<'py, T: Element + Real> Restitution<'py, T> {
    fn new(x: &Bound<'py, PyAny>) -> Option<Self> {
        // The range is checked before the rounding to `T`, as the general path checks it.
        let unit = |e: f64| (0.0..=1.0).contains(&e).then_some(e);
        if let Ok(a) = x.cast::<PyArrayDyn<T>>() {
            let e = Arg::array(a, 0)?;
            let zero_one = T::ZERO..=T::ONE;
            return e
                .entries()?
                .iter()
                .all(|x| zero_one.contains(x))
                .then_some(Self::Array(e));
        }
        // A number (a bool goes the general way), or one per impact in a list.
        match numbers::real(x) {
            Some(e) => Some(Self::Number([T::from_f64(unit(e)?)])),
            None => Some(Self::Array(Arg::listed(x, 0, unit)?)),
        }
    }

    fn batch(&self) -> Dims {
        match self {
            Self::Number(_) => Dims::default(),
            Self::Array(a) => a.batch,
        }
    }

    fn arg_mut(&mut self) -> Option<&mut Arg<'py, T>> {
        match self {
            Self::Number(_) => None,
            Self::Array(a) => Some(a),
        }
    }

    fn operand(&self) -> Option<Operand<'_, T>> {
        match self {
            Self::Number(e) => Some(Operand::shared(e)),
            Self::Array(a) => a.operand(1),
        }
    }
}

/// The batch dimensions all the per-impact arguments agree on (none for one impact, every
/// operand shared), or `None` if they differ or the batch is empty.
fn batch_of(batches: impl IntoIterator<Item = Dims>) -> Option<Dims> {
    let mut n = Dims::default();
    for b in batches.into_iter().filter(|b| !b.is_empty()) {
        if b.as_slice().contains(&0) || !(n.is_empty() || n == b) {
            return None;
        }
        n = b;
    }
    Some(n)
}

/// The operands of a call, each readable as it is, and the batch they agree on.
struct Problem<'py, T: Element> {
    /// `None` for `impact_map` (no velocities).
    v: Option<Arg<'py, T>>,
    normal: Arg<'py, T>,
    metric: Arg<'py, T>,
    dense: bool,
    g: Option<Arg<'py, T>>,
    e: Restitution<'py, T>,
    m: usize,
    k: usize,
    /// The batch dimensions; none for one impact (every operand shared).
    batch: Dims,
}

impl<'py, T: Element + Real> Problem<'py, T> {
    /// The operands as the core can read them, or `None` (the general path's business:
    /// another layout, dtype or shape, broadcasting, an empty batch, anything it rejects).
    fn new(
        v: Option<&Bound<'py, PyAny>>,
        normal: &Bound<'py, PyAny>,
        mass: &Bound<'py, PyAny>,
        mass_matrix: &Bound<'py, PyAny>,
        bilateral: &Bound<'py, PyAny>,
        restitution: &Bound<'py, PyAny>,
    ) -> Option<Self> {
        let normal = Arg::<T>::new(normal, 1)?;
        let m = normal.core()[0];
        let v = match v {
            Some(v) => Some(Arg::<T>::new(v, 1).filter(|v| v.core() == [m])?),
            None => None,
        };
        if m == 0 {
            return None;
        }
        let (metric, dense) = match (mass.is_none(), mass_matrix.is_none()) {
            (false, true) => (Arg::<T>::new(mass, 1).filter(|a| a.core() == [m])?, false),
            (true, false) => (
                Arg::<T>::new(mass_matrix, 2).filter(|a| a.core() == [m, m])?,
                true,
            ),
            _ => return None,
        };
        let g = if bilateral.is_none() {
            None
        } else {
            Some(Arg::<T>::new(bilateral, 2).filter(|a| a.core()[1] == m && a.core()[0] < m)?)
        };
        let e = Restitution::<T>::new(restitution)?;
        let k = g.as_ref().map_or(0, |g| g.core()[0]);
        let g_batch = g.as_ref().map_or(Dims::default(), |g| g.batch);
        let rows = [
            v.as_ref().map_or(Dims::default(), |v| v.batch),
            normal.batch,
            metric.batch,
            e.batch(),
        ];
        let with_rows = if k > 0 { g_batch } else { Dims::default() };
        let batch = batch_of(rows.into_iter().chain([with_rows]))?;
        if k == 0 && !g_batch.is_empty() && g_batch != batch {
            // A batch carried by rows the core never reads: the general path broadcasts.
            return None;
        }
        Some(Self {
            v,
            normal,
            metric,
            dense,
            g,
            e,
            m,
            k,
            batch,
        })
    }

    /// Read from copies the inputs that share memory with any of `written`.
    fn copy_if_written(&mut self, written: &[Option<(isize, isize)>]) -> Option<()> {
        let inputs = [
            Some(&mut self.normal),
            Some(&mut self.metric),
            self.v.as_mut(),
        ]
        .into_iter()
        .flatten()
        .chain(self.g.as_mut())
        .chain(self.e.arg_mut());
        for arg in inputs {
            arg.copy_if_written(written)?;
        }
        Some(())
    }

    /// The core's view of the problem, and of the velocities (if given).
    fn problems(&self) -> Option<(Batch<'_, T>, Option<Operand<'_, T>>)> {
        let (m, k) = (self.m, self.k);
        let mass = self.metric.operand(if self.dense { m * m } else { m })?;
        let bilateral = match &self.g {
            Some(g) if k > 0 => Some(g.operand(k * m)?),
            _ => None,
        };
        let v = match &self.v {
            Some(v) => Some(v.operand(m)?),
            None => None,
        };
        let problems = Batch {
            m,
            k,
            mass: if self.dense {
                Mass::Dense(mass)
            } else {
                Mass::Diagonal(mass)
            },
            bilateral,
            normal: self.normal.operand(m)?,
            restitution: self.e.operand()?,
        };
        Some((problems, v))
    }
}

/// The arguments of `carom.impact`: the arrays as the Python layer received them, the
/// options parsed.
struct Call<'a, 'py> {
    v: &'a Bound<'py, PyAny>,
    normal: &'a Bound<'py, PyAny>,
    mass: &'a Bound<'py, PyAny>,
    mass_matrix: &'a Bound<'py, PyAny>,
    bilateral: &'a Bound<'py, PyAny>,
    restitution: &'a Bound<'py, PyAny>,
    method: Method,
    precision: Precision,
    threads: usize,
    /// NaN: the dtype's default.
    admissible_tol: f64,
    want: Outputs,
    /// The caller's result arrays (a `carom.Impact`), or `None`.
    out: Option<&'a Bound<'py, PyTuple>>,
}

/// One of the caller's result arrays (`out=`) as the core writes it.
enum Target<'py, U: Element> {
    /// An output not asked for, or not given: not written.
    Unwritten,
    Written(PyReadwriteArrayDyn<'py, U>),
}

impl<'py, U: Element> Target<'py, U> {
    /// `x` as a target of `shape`; `None` if it cannot be written in place as it is — of
    /// another dtype or shape, not C-contiguous, aligned and writeable.
    fn of(x: &Option<Bound<'py, PyAny>>, shape: &[usize]) -> Option<Self> {
        let Some(x) = x else {
            return Some(Target::Unwritten);
        };
        let a = x.cast::<PyArrayDyn<U>>().ok()?;
        let aligned = (a.data() as usize).is_multiple_of(std::mem::align_of::<U>());
        if a.shape() != shape || !a.is_c_contiguous() || !aligned {
            return None;
        }
        a.try_readwrite().ok().map(Target::Written)
    }

    /// The entries, or nothing for an output not written.
    fn entries(&mut self) -> Option<&mut [U]> {
        match self {
            Target::Written(a) => a.as_slice_mut().ok(),
            Target::Unwritten => Some(&mut []),
        }
    }

    /// The entries of an output that must be written.
    fn required(&mut self) -> Option<&mut [U]> {
        match self {
            Target::Written(a) => a.as_slice_mut().ok(),
            Target::Unwritten => None,
        }
    }
}

/// The caller's result arrays of `out=` in the order of `Impact` (v, dv, mu, lam, status,
/// energy_error, cond), those written and what is asked of them: those given and asked
/// for, no two sharing memory. `None` where the general path decides (and raises).
struct Dests<'py> {
    arrays: [Option<Bound<'py, PyAny>>; 7],
    spans: Vec<Option<(isize, isize)>>,
    want: Outputs,
}

impl<'py> Dests<'py> {
    fn of(out: &Bound<'py, PyTuple>, want: Outputs) -> Option<Self> {
        let items: Vec<_> = out.iter().collect();
        let items = <[Bound<'py, PyAny>; 7]>::try_from(items).ok()?;
        let required = [true, false, true, false, true, false, false];
        let asked = [
            true,
            want.dv,
            true,
            want.lam,
            true,
            want.energy_error,
            want.cond,
        ];
        let mut arrays: [Option<Bound<'py, PyAny>>; 7] = Default::default();
        let mut spans = Vec::with_capacity(7);
        for (i, x) in items.into_iter().enumerate() {
            if x.is_none() || !asked[i] {
                if required[i] {
                    return None;
                }
                continue;
            }
            let span = extent(x.cast::<PyUntypedArray>().ok()?);
            if spans.iter().any(|&s| meet(s, span)) {
                return None;
            }
            spans.push(span);
            arrays[i] = Some(x);
        }
        let want = Outputs {
            dv: arrays[1].is_some(),
            lam: arrays[3].is_some(),
            energy_error: arrays[5].is_some(),
            cond: arrays[6].is_some(),
        };
        Some(Dests {
            arrays,
            spans,
            want,
        })
    }
}

/// Solve `call` in `T` if its arrays can be read as they are; `None` otherwise.
fn solve<'py, T: Recyclable + Real + Storage>(
    py: Python<'py>,
    call: &Call<'_, 'py>,
) -> PyResult<Option<Bound<'py, PyTuple>>> {
    if is_f64::<T>()
        && matches!(call.method, Method::Schur | Method::Kkt)
        && call.precision == Precision::Extended
    {
        return Ok(None); // not available: the general path raises
    }
    let Some(mut p) = Problem::<T>::new(
        Some(call.v),
        call.normal,
        call.mass,
        call.mass_matrix,
        call.bilateral,
        call.restitution,
    ) else {
        return Ok(None);
    };
    let dests = match call.out {
        None => None,
        // An input one of the caller's arrays overlaps (`out.v` is `v`, an update in
        // place) is read from a copy, as on the general path.
        Some(out) => match Dests::of(out, call.want) {
            Some(d) if p.copy_if_written(&d.spans).is_some() => Some(d),
            _ => return Ok(None),
        },
    };
    let opts = Options {
        method: call.method,
        precision: call.precision,
        threads: call.threads,
        admissible_tol: call.admissible_tol,
        outputs: dests.as_ref().map_or(call.want, |d| d.want),
        simd: None,
    };
    match dests {
        Some(d) => into_caller(py, &p, &opts, &d),
        None => into_new(py, &p, &opts),
    }
}

/// Solve `p` into the caller's arrays `d`; `None` if one cannot be written as it is.
fn into_caller<'py, T: Recyclable + Real + Storage>(
    py: Python<'py>,
    p: &Problem<'_, T>,
    opts: &Options,
    d: &Dests<'py>,
) -> PyResult<Option<Bound<'py, PyTuple>>> {
    let (m, k) = (p.m, p.k);
    let Some((problems, Some(vo))) = p.problems() else {
        return Ok(None);
    };
    let shape = |core: &[usize]| [p.batch.as_slice(), core].concat();
    let a = &d.arrays;
    let (Some(mut tv), Some(mut tdv), Some(mut tmu), Some(mut tlam)) = (
        Target::<T>::of(&a[0], &shape(&[m])),
        Target::<T>::of(&a[1], &shape(&[m])),
        Target::<T>::of(&a[2], &shape(&[])),
        Target::<T>::of(&a[3], &shape(&[k])),
    ) else {
        return Ok(None);
    };
    let (Some(mut tst), Some(mut ten), Some(mut tco)) = (
        Target::<u8>::of(&a[4], &shape(&[])),
        Target::<T>::of(&a[5], &shape(&[])),
        Target::<T>::of(&a[6], &shape(&[])),
    ) else {
        return Ok(None);
    };
    let (Some(v), Some(mu), Some(status)) = (tv.required(), tmu.required(), tst.required()) else {
        return Ok(None);
    };
    let (Some(dv), Some(lam), Some(energy_error), Some(cond)) =
        (tdv.entries(), tlam.entries(), ten.entries(), tco.entries())
    else {
        return Ok(None);
    };
    let bufs = OutcomeMut {
        v,
        dv,
        mu,
        lam,
        status,
        energy_error,
        cond,
    };
    enter(py, || crate::driver::solve_into(&problems, &vo, opts, bufs))?;
    Ok(Some(PyTuple::empty(py)))
}

/// Solve `p` into new arrays (recycled memory): the tuple of results, of one impact as
/// NumPy scalars of the dtype and a `Status` code.
fn into_new<'py, T: Recyclable + Real + Storage>(
    py: Python<'py>,
    p: &Problem<'_, T>,
    opts: &Options,
) -> PyResult<Option<Bound<'py, PyTuple>>> {
    let (m, k, batch) = (p.m, p.k, &p.batch);
    let Some((problems, Some(vo))) = p.problems() else {
        return Ok(None);
    };
    if batch.is_empty() {
        return one(py, &problems, &vo, opts, m, k).map(Some);
    }
    let o = enter(py, || crate::driver::solve(&problems, &vo, opts))?;
    let w = opts.outputs;
    // The arrays over the batch: `row(c)` the shape of `c` entries per impact, `one` of one.
    macro_rules! arrays {
        ($row:expr, $one:expr) => {
            (
                recycled(py, o.v, $row(m))?,
                w.dv.then(|| recycled(py, o.dv, $row(m))).transpose()?,
                recycled(py, o.mu, $one)?,
                w.lam.then(|| recycled(py, o.lam, $row(k))).transpose()?,
                recycled(py, o.status, $one)?,
                w.energy_error
                    .then(|| recycled(py, o.energy_error, $one))
                    .transpose()?,
                w.cond.then(|| recycled(py, o.cond, $one)).transpose()?,
            )
                .into_pyobject(py)?
        };
    }
    let out = match *batch.as_slice() {
        // The common batch, its shapes fixed (cheaper to make than dynamic ones).
        [n] => arrays!(|c| [n, c], [n]),
        _ => {
            let b = batch.as_slice();
            arrays!(|c| IxDyn(&[b, &[c]].concat()), IxDyn(b))
        }
    };
    Ok(Some(out))
}

/// One impact: solved into arrays NumPy makes (no recycled buffers, no capsules) and
/// scalars here, the results NumPy scalars of the dtype and a `Status` code. It keeps the
/// GIL (~1 µs of work: releasing and taking it back would cost a tenth of the call).
fn one<'py, T: Recyclable + Real + Storage>(
    py: Python<'py>,
    problems: &Batch<'_, T>,
    v: &Operand<'_, T>,
    opts: &Options,
    m: usize,
    k: usize,
) -> PyResult<Bound<'py, PyTuple>> {
    let w = opts.outputs;
    let new = |len: usize| PyArray1::<T>::zeros(py, len, false);
    let (vo, dvo, lamo) = (new(m), w.dv.then(|| new(m)), w.lam.then(|| new(k)));
    let (mut mu, mut status, mut energy, mut cond) = ([T::ZERO], [0u8], [T::ZERO], [T::ZERO]);
    #[allow(clippy::mut_from_ref)] // NumPy's arrays are shared handles; see SAFETY
    fn slice<'a, T: Element>(a: &'a Bound<'_, PyArray1<T>>) -> Option<&'a mut [T]> {
        // SAFETY: the arrays were made in `one`, C-contiguous, and no one else holds them
        // until it returns them.
        unsafe { a.as_slice_mut() }.ok()
    }
    fn fresh<'a, T: Element>(a: &'a Option<Bound<'_, PyArray1<T>>>) -> Option<&'a mut [T]> {
        a.as_ref().map_or(Some(&mut []), slice)
    }
    let (Some(vs), Some(dvs), Some(lams)) = (slice(&vo), fresh(&dvo), fresh(&lamo)) else {
        return Err(pyo3::exceptions::PyRuntimeError::new_err(
            "carom internal error (please report): a new array is not contiguous",
        ));
    };
    let bufs = OutcomeMut {
        v: vs,
        dv: dvs,
        mu: &mut mu,
        lam: lams,
        status: &mut status,
        energy_error: if w.energy_error { &mut energy } else { &mut [] },
        cond: if w.cond { &mut cond } else { &mut [] },
    };
    caught(catch_unwind(AssertUnwindSafe(|| {
        crate::driver::solve_into(problems, v, opts, bufs)
    })))?;
    (
        vo,
        dvo,
        numbers::scalar(py, mu[0])?,
        lamo,
        status[0],
        w.energy_error
            .then(|| numbers::scalar(py, energy[0]))
            .transpose()?,
        w.cond.then(|| numbers::scalar(py, cond[0])).transpose()?,
    )
        .into_pyobject(py)
}

/// The direct path of `carom.impact` (see the module docs): the results as
/// `(v, dv, mu, lam, status, energy_error, cond)` — arrays over the batch, or for one
/// impact `v`, `dv`, `lam` arrays, the status an `int` and the rest NumPy scalars of the
/// dtype; `None` for an optional output not in `outputs` (`dv`, `lam`, `energy_error`,
/// `cond`) — or, written into `out`, an empty tuple; or `None` if the call needs the
/// general path.
#[pyfunction]
#[pyo3(signature = (v, normal, mass, mass_matrix, bilateral, restitution, method_name, precision_name, threads, admissible_tol, outputs, out))]
#[allow(clippy::too_many_arguments)]
pub(super) fn impact_direct<'py>(
    py: Python<'py>,
    v: &Bound<'py, PyAny>,
    normal: &Bound<'py, PyAny>,
    mass: &Bound<'py, PyAny>,
    mass_matrix: &Bound<'py, PyAny>,
    bilateral: &Bound<'py, PyAny>,
    restitution: &Bound<'py, PyAny>,
    method_name: &Bound<'py, PyAny>,
    precision_name: &Bound<'py, PyAny>,
    threads: &Bound<'py, PyAny>,
    admissible_tol: &Bound<'py, PyAny>,
    outputs: (bool, bool, bool, bool),
    out: Option<Bound<'py, PyTuple>>,
) -> PyResult<Option<Bound<'py, PyTuple>>> {
    // The options as the general path would take them, or that path: names as `str`,
    // `threads` None or a positive `int`, `admissible_tol` None or a finite `float` ≥ 0.
    let (Ok(m), Ok(p)) = (
        method_name.cast::<PyString>(),
        precision_name.cast::<PyString>(),
    ) else {
        return Ok(None);
    };
    let (Ok(m), Ok(p)) = (m.to_str(), p.to_str()) else {
        return Ok(None);
    };
    let (Ok(method), Ok(precision)) = (method(m), precision(p)) else {
        return Ok(None);
    };
    let Some(threads) = threads_of(threads) else {
        return Ok(None);
    };
    let Some(admissible_tol) = tol_of(admissible_tol) else {
        return Ok(None);
    };
    let call = Call {
        v,
        normal,
        mass,
        mass_matrix,
        bilateral,
        restitution,
        method,
        precision,
        threads,
        admissible_tol,
        want: Outputs {
            dv: outputs.0,
            lam: outputs.1,
            energy_error: outputs.2,
            cond: outputs.3,
        },
        out: out.as_ref(),
    };
    match dtype_of(&[v, normal, mass, mass_matrix, bilateral]) {
        Some(Dtype::F64) => solve::<f64>(py, &call),
        Some(Dtype::F32) => solve::<f32>(py, &call),
        None => Ok(None),
    }
}

/// The direct path of a Monte Carlo chunk struck and reduced (`impact_reduce`): the
/// arguments of `carom.impact` as the sampler returned them, float64 and readable as they
/// are, over a batch of `size` impacts; `None` otherwise (the Python layer checks them and
/// calls `impact_reduce`). The core gets the same arrays either way: the same bits.
#[pyfunction]
#[pyo3(signature = (v, normal, mass, mass_matrix, bilateral, restitution, admissible_tol, size, threads, edges))]
#[allow(clippy::too_many_arguments)]
pub(super) fn impact_reduce_direct<'py>(
    py: Python<'py>,
    v: &Bound<'py, PyAny>,
    normal: &Bound<'py, PyAny>,
    mass: &Bound<'py, PyAny>,
    mass_matrix: &Bound<'py, PyAny>,
    bilateral: &Bound<'py, PyAny>,
    restitution: &Bound<'py, PyAny>,
    admissible_tol: &Bound<'py, PyAny>,
    size: usize,
    threads: usize,
    edges: Vec<Option<Vec<f64>>>,
) -> PyResult<Option<super::montecarlo::Reduced<'py>>> {
    let Some(tol) = tol_of(admissible_tol) else {
        return Ok(None);
    };
    if !matches!(
        dtype_of(&[v, normal, mass, mass_matrix, bilateral]),
        Some(Dtype::F64)
    ) {
        return Ok(None);
    }
    let Some(p) = Problem::<f64>::new(Some(v), normal, mass, mass_matrix, bilateral, restitution)
    else {
        return Ok(None);
    };
    if p.batch.as_slice() != [size] {
        return Ok(None);
    }
    let Some((batch, Some(vo))) = p.problems() else {
        return Ok(None);
    };
    let opts = Options {
        threads,
        admissible_tol: tol,
        ..Options::default()
    };
    let f = enter(py, || crate::montecarlo::struck(&batch, &vo, &opts, &edges))?;
    super::montecarlo::reduced(py, &f, &edges).map(Some)
}

/// The dtypes the direct path takes.
enum Dtype {
    F64,
    F32,
}

/// The dtype of the call as the general path finds it, if the direct path can take it:
/// the first array's (float64 or float32); float64 if none is an array (lists of Python
/// numbers, or `None`). Another operand of another dtype then sends the call the general
/// way.
fn dtype_of(operands: &[&Bound<'_, PyAny>]) -> Option<Dtype> {
    for x in operands {
        if x.cast::<PyArrayDyn<f64>>().is_ok() {
            return Some(Dtype::F64);
        } else if x.cast::<PyArrayDyn<f32>>().is_ok() {
            return Some(Dtype::F32);
        } else if x.cast::<PyUntypedArray>().is_ok() {
            return None;
        }
    }
    Some(Dtype::F64)
}

/// Whether `T` is float64.
fn is_f64<T: Real>() -> bool {
    T::EPSILON.to_f64() == f64::EPSILON
}

/// `admissible_tol` as the general path takes it — None (NaN: the dtype's default) or a
/// finite real `≥ 0` — else `None`.
fn tol_of(admissible_tol: &Bound<'_, PyAny>) -> Option<f64> {
    if admissible_tol.is_none() {
        return Some(f64::NAN);
    }
    numbers::real(admissible_tol).filter(|t| *t >= 0.0 && t.is_finite())
}

/// `threads` as the general path takes it — None (0: all cores) or a positive integer —
/// else `None`.
fn threads_of(threads: &Bound<'_, PyAny>) -> Option<usize> {
    if threads.is_none() {
        return Some(0);
    }
    numbers::count(threads).filter(|&t| t >= 1)
}

/// The direct path of `carom.impact_map`: `(P, status)`, `P` of shape `batch + (m, m)`
/// and the statuses (uint8) of shape `batch` (the batch `()` for one problem), or `None`
/// if the call needs the general path.
#[pyfunction]
#[pyo3(signature = (normal, mass, mass_matrix, bilateral, restitution, threads))]
pub(super) fn impact_map_direct<'py>(
    py: Python<'py>,
    normal: &Bound<'py, PyAny>,
    mass: &Bound<'py, PyAny>,
    mass_matrix: &Bound<'py, PyAny>,
    bilateral: &Bound<'py, PyAny>,
    restitution: &Bound<'py, PyAny>,
    threads: &Bound<'py, PyAny>,
) -> PyResult<Option<Bound<'py, PyTuple>>> {
    let Some(threads) = threads_of(threads) else {
        return Ok(None);
    };
    let args = (normal, mass, mass_matrix, bilateral, restitution);
    match dtype_of(&[normal, mass, mass_matrix, bilateral]) {
        Some(Dtype::F64) => map::<f64>(py, args, threads),
        Some(Dtype::F32) => map::<f32>(py, args, threads),
        None => Ok(None),
    }
}

type MapArgs<'a, 'py> = (
    &'a Bound<'py, PyAny>,
    &'a Bound<'py, PyAny>,
    &'a Bound<'py, PyAny>,
    &'a Bound<'py, PyAny>,
    &'a Bound<'py, PyAny>,
);

fn map<'py, T: Recyclable + Real + Storage>(
    py: Python<'py>,
    (normal, mass, mass_matrix, bilateral, restitution): MapArgs<'_, 'py>,
    threads: usize,
) -> PyResult<Option<Bound<'py, PyTuple>>> {
    let Some(p) = Problem::<T>::new(None, normal, mass, mass_matrix, bilateral, restitution) else {
        return Ok(None);
    };
    let Some((problems, _)) = p.problems() else {
        return Ok(None);
    };
    let opts = Options {
        threads,
        ..Options::default()
    };
    let (pm, status) = enter(py, || crate::driver::impact_map(&problems, &opts))?;
    let b = p.batch.as_slice();
    let maps = recycled(py, pm.into(), IxDyn(&[b, &[p.m, p.m]].concat()))?;
    Ok(Some(
        (maps, recycled(py, status.into(), IxDyn(b))?).into_pyobject(py)?,
    ))
}
