//! The Python bindings: the only code that names pyo3 or numpy. Each entry point borrows
//! the NumPy operands — validated and flattened by the Python layer, or, on the direct
//! path (`direct.rs`), taken as they are when the core can read them so — releases the GIL,
//! runs the core with panics caught, and hands the result vectors to NumPy without copying.

use std::panic::{catch_unwind, AssertUnwindSafe};

mod direct;
mod events;
mod montecarlo;
mod numbers;

use numpy::ndarray::{Array, ArrayView, Dimension, IntoDimension};
use numpy::{
    IntoPyArray, PyArray, PyArray1, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray2,
    PyReadwriteArray1, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use crate::api::{
    Batch, Error, Mass, Method, Operand, Options, Outcome, OutcomeMut, Outputs, Precision,
};
use crate::driver::Storage;
use crate::memory::Lines;
use crate::scalar::real::Real;
use crate::simd::isa::lanes_at;
use crate::simd::level::{self, Config, Level};

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        PyValueError::new_err(e.to_string())
    }
}

/// Run core work without the GIL, turning a panic into a Python exception.
fn enter<R: Send>(py: Python<'_>, f: impl FnOnce() -> Result<R, Error> + Send) -> PyResult<R> {
    caught(py.detach(|| catch_unwind(AssertUnwindSafe(f))))
}

/// The result of core work run under `catch_unwind`, a panic as a Python exception.
fn caught<R>(r: std::thread::Result<Result<R, Error>>) -> PyResult<R> {
    r.map_err(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        PyRuntimeError::new_err(format!("carom internal error (please report): {msg}"))
    })?
    .map_err(PyErr::from)
}

/// The core's view of a 2-D input: C-contiguous, or rows each contiguous at any positive
/// row stride (a view of some columns of a larger array), read in place.
fn operand<'a, T: numpy::Element>(
    a: &'a PyReadonlyArray2<'_, T>,
    name: &str,
) -> PyResult<Operand<'a, T>> {
    let (rows, len) = (a.shape()[0], a.shape()[1]);
    if let Ok(s) = a.as_slice() {
        return Ok(Operand::new(s, len)?);
    }
    let size = std::mem::size_of::<T>() as isize;
    let st = a.strides();
    let unit_rows = len <= 1 || st[1] == size;
    let apart = st[0] > 0 && st[0] % size == 0 && st[0] / size >= len as isize;
    let aligned = (a.data() as usize).is_multiple_of(std::mem::align_of::<T>());
    if len == 0 || !unit_rows || !apart || !aligned {
        return Err(PyValueError::new_err(format!(
            "{name} must be C-contiguous, or have contiguous, aligned rows at a positive \
             stride (got strides {st:?} for shape {:?})",
            a.shape()
        )));
    }
    // SAFETY: NumPy holds each of the `rows` rows of `len` entries at `data + i·st[0]`
    // (aligned, checked), valid while the array lives; the read-only borrow `a` keeps it
    // alive and not mutably borrowed for `'a`. The rows do not overlap (stride ≥ len).
    Ok(unsafe { Operand::from_raw_parts(a.data(), rows, len, (st[0] / size) as usize) })
}

fn method(name: &str) -> PyResult<Method> {
    match name {
        "auto" => Ok(Method::Auto),
        "reflect" => Ok(Method::Reflect),
        "schur" => Ok(Method::Schur),
        "kkt" => Ok(Method::Kkt),
        _ => Err(PyValueError::new_err(format!(
            "method must be 'auto', 'reflect', 'schur' or 'kkt', got {name:?}"
        ))),
    }
}

fn precision(name: &str) -> PyResult<Precision> {
    match name {
        "working" => Ok(Precision::Working),
        "extended" => Ok(Precision::Extended),
        _ => Err(PyValueError::new_err(format!(
            "precision must be 'working' or 'extended', got {name:?}"
        ))),
    }
}

/// The whole-call options from the Python layer's arguments.
fn options(
    method_name: &str,
    precision_name: &str,
    admissible_tol: f64,
    threads: usize,
    outputs: Outputs,
) -> PyResult<Options> {
    Ok(Options {
        method: method(method_name)?,
        precision: precision(precision_name)?,
        admissible_tol,
        threads,
        outputs,
        simd: None,
    })
}

type Arrays<'py, T> = (
    Bound<'py, PyArray1<T>>,
    Bound<'py, PyArray1<T>>,
    Bound<'py, PyArray1<T>>,
    Bound<'py, PyArray1<T>>,
    Bound<'py, PyArray1<u8>>,
    Bound<'py, PyArray1<T>>,
    Bound<'py, PyArray1<T>>,
);

type MapArrays<'py, T> = (Bound<'py, PyArray1<T>>, Bound<'py, PyArray1<u8>>);

fn to_numpy<T: Recyclable>(py: Python<'_>, o: Outcome<T>) -> PyResult<Arrays<'_, T>> {
    Ok((
        flat(py, o.v)?,
        flat(py, o.dv)?,
        flat(py, o.mu)?,
        flat(py, o.lam)?,
        flat(py, o.status)?,
        flat(py, o.energy_error)?,
        flat(py, o.cond)?,
    ))
}

/// The owner of a large result vector behind a NumPy array: when NumPy lets go of it, the
/// vector goes back to [`crate::memory`] for the next batch instead of to the system.
#[pyclass(frozen)]
struct Recycled(Owned);

enum Owned {
    F64(Lines<f64>),
    F32(Lines<f32>),
    U8(Lines<u8>),
    I64(Lines<i64>),
}

impl Drop for Recycled {
    fn drop(&mut self) {
        match &mut self.0 {
            Owned::F64(v) => crate::memory::give(std::mem::take(v)),
            Owned::F32(v) => crate::memory::give(std::mem::take(v)),
            Owned::U8(v) => crate::memory::give(std::mem::take(v)),
            Owned::I64(v) => crate::memory::give(std::mem::take(v)),
        }
    }
}

/// The element types of the result vectors.
trait Recyclable: numpy::Element + crate::memory::Pooled {
    fn owned(v: Lines<Self>) -> Owned;
}

impl Recyclable for f64 {
    fn owned(v: Lines<Self>) -> Owned {
        Owned::F64(v)
    }
}

impl Recyclable for f32 {
    fn owned(v: Lines<Self>) -> Owned {
        Owned::F32(v)
    }
}

impl Recyclable for u8 {
    fn owned(v: Lines<Self>) -> Owned {
        Owned::U8(v)
    }
}

impl Recyclable for i64 {
    fn owned(v: Lines<Self>) -> Owned {
        Owned::I64(v)
    }
}

/// A 1-D NumPy array over `v` (see [`recycled`]).
fn flat<T: Recyclable>(py: Python<'_>, v: Lines<T>) -> PyResult<Bound<'_, PyArray1<T>>> {
    let n = v.len();
    recycled(py, v, [n])
}

/// A NumPy array of shape `dim` over `v` without copying; a large `v` is owned by a
/// [`Recycled`].
fn recycled<T: Recyclable, D: Dimension>(
    py: Python<'_>,
    v: Lines<T>,
    dim: impl IntoDimension<Dim = D>,
) -> PyResult<Bound<'_, PyArray<T, D>>> {
    let dim = dim.into_dimension();
    if dim.size() != v.len() {
        return Err(PyRuntimeError::new_err(
            "carom internal error (please report): result of the wrong size",
        ));
    }
    if v.len() * std::mem::size_of::<T>() < crate::memory::MIN_BYTES {
        let a = Array::from_shape_vec(dim, v.into_vec()).expect("the size was checked");
        return Ok(a.into_pyarray(py));
    }
    // SAFETY: the view is of `v`'s entries (`dim.size()` of them, checked) in its vector's
    // heap buffer, which moving `v` into its owner does not move; the owner never touches
    // the vector until it is dropped with the array.
    let view = unsafe { ArrayView::from_shape_ptr(dim, v.as_ptr()) };
    let owner = Bound::new(py, Recycled(T::owned(v)))?;
    // SAFETY: `owner`, the array's base object, holds the vector `view` is of, unmoved, for
    // as long as the array lives.
    Ok(unsafe { PyArray::borrow_from_array(&view, owner.into_any()) })
}

/// The address range `[lo, hi)` an array's entries span (`None` for an empty array): its
/// data pointer, shape and strides, as NumPy's `may_share_memory` sees it.
fn extent(a: &Bound<'_, PyUntypedArray>) -> Option<(isize, isize)> {
    if a.len() == 0 {
        return None;
    }
    // SAFETY: the header of a live array (borrowed by `a`): its data pointer and `ndim`
    // strides.
    let (data, strides) = unsafe {
        let p = a.as_array_ptr();
        (
            (*p).data as isize,
            std::slice::from_raw_parts((*p).strides, a.ndim()),
        )
    };
    let (mut lo, mut hi) = (data, data + a.dtype().itemsize() as isize);
    for (&d, &s) in a.shape().iter().zip(strides) {
        let reach = (d as isize - 1) * s;
        if reach < 0 {
            lo += reach;
        } else {
            hi += reach;
        }
    }
    Some((lo, hi))
}

/// Whether two extents (see [`extent`]) intersect.
fn meet(a: Option<(isize, isize)>, b: Option<(isize, isize)>) -> bool {
    matches!((a, b), (Some(a), Some(b)) if a.0 < b.1 && b.0 < a.1)
}

/// The pairs `(i, j)`, `i < j`, of the arrays whose memory bounds intersect (NumPy's
/// `may_share_memory`: the extents alone; an empty array shares nothing), ordered by `j`
/// then `i`. Reads only the arrays' headers; one call for the many pairs of an `out=` call.
#[pyfunction]
fn overlapping(arrays: Vec<Bound<'_, PyUntypedArray>>) -> Vec<(usize, usize)> {
    let extents: Vec<_> = arrays.iter().map(extent).collect();
    let mut pairs = Vec::new();
    for (j, &b) in extents.iter().enumerate() {
        for (i, &a) in extents[..j].iter().enumerate() {
            if meet(a, b) {
                pairs.push((i, j));
            }
        }
    }
    pairs
}

/// Drop the result memory kept for reuse ([`crate::memory`]); returns the bytes released.
#[pyfunction]
fn release_buffers() -> usize {
    crate::memory::release()
}

/// The core's view of the borrowed operands.
fn batch<'a, T: numpy::Element>(
    normal: &'a PyReadonlyArray2<'_, T>,
    mass: &'a PyReadonlyArray2<'_, T>,
    dense: bool,
    bilateral: Option<&'a PyReadonlyArray2<'_, T>>,
    restitution: &'a PyReadonlyArray2<'_, T>,
) -> PyResult<Batch<'a, T>> {
    let m = normal.shape()[1];
    let k = bilateral.map_or(0, |g| g.shape()[1] / m.max(1));
    Ok(Batch {
        m,
        k,
        normal: operand(normal, "normal")?,
        mass: if dense {
            Mass::Dense(operand(mass, "mass_matrix")?)
        } else {
            Mass::Diagonal(operand(mass, "mass")?)
        },
        bilateral: bilateral.map(|g| operand(g, "bilateral")).transpose()?,
        restitution: operand(restitution, "restitution")?,
    })
}

/// One impact call's options, batch and velocities from the Python layer's arguments (their
/// errors in that order).
#[allow(clippy::too_many_arguments)]
fn prepared<'a, T: numpy::Element>(
    v: &'a PyReadonlyArray2<'_, T>,
    normal: &'a PyReadonlyArray2<'_, T>,
    mass: &'a PyReadonlyArray2<'_, T>,
    dense: bool,
    bilateral: Option<&'a PyReadonlyArray2<'_, T>>,
    restitution: &'a PyReadonlyArray2<'_, T>,
    method_name: &str,
    precision_name: &str,
    admissible_tol: f64,
    threads: usize,
    outputs: Outputs,
) -> PyResult<(Options, Batch<'a, T>, Operand<'a, T>)> {
    let opts = options(
        method_name,
        precision_name,
        admissible_tol,
        threads,
        outputs,
    )?;
    let batch = batch(normal, mass, dense, bilateral, restitution)?;
    Ok((opts, batch, operand(v, "v")?))
}

#[allow(clippy::too_many_arguments)]
fn impact_generic<'py, T: Recyclable + Real + Storage>(
    py: Python<'py>,
    v: PyReadonlyArray2<'py, T>,
    normal: PyReadonlyArray2<'py, T>,
    mass: PyReadonlyArray2<'py, T>,
    dense: bool,
    bilateral: Option<PyReadonlyArray2<'py, T>>,
    restitution: PyReadonlyArray2<'py, T>,
    method_name: &str,
    precision_name: &str,
    admissible_tol: f64,
    threads: usize,
    outputs: (bool, bool, bool, bool),
) -> PyResult<Arrays<'py, T>> {
    let want = Outputs {
        dv: outputs.0,
        lam: outputs.1,
        energy_error: outputs.2,
        cond: outputs.3,
    };
    let (opts, batch, v) = prepared(
        &v,
        &normal,
        &mass,
        dense,
        bilateral.as_ref(),
        &restitution,
        method_name,
        precision_name,
        admissible_tol,
        threads,
        want,
    )?;
    let out = enter(py, || crate::driver::solve(&batch, &v, &opts))?;
    to_numpy(py, out)
}

type OutBuffers<'py, T> = (
    PyReadwriteArray1<'py, T>,
    Option<PyReadwriteArray1<'py, T>>,
    PyReadwriteArray1<'py, T>,
    Option<PyReadwriteArray1<'py, T>>,
    PyReadwriteArray1<'py, u8>,
    Option<PyReadwriteArray1<'py, T>>,
    Option<PyReadwriteArray1<'py, T>>,
);

fn buffer<'a, T: numpy::Element>(
    a: &'a mut Option<PyReadwriteArray1<'_, T>>,
    name: &str,
) -> PyResult<&'a mut [T]> {
    match a {
        Some(a) => a
            .as_slice_mut()
            .map_err(|_| PyValueError::new_err(format!("out.{name} must be C-contiguous"))),
        None => Ok(&mut []),
    }
}

#[allow(clippy::too_many_arguments)]
fn impact_into_generic<'py, T: numpy::Element + Real + Storage>(
    py: Python<'py>,
    v: PyReadonlyArray2<'py, T>,
    normal: PyReadonlyArray2<'py, T>,
    mass: PyReadonlyArray2<'py, T>,
    dense: bool,
    bilateral: Option<PyReadonlyArray2<'py, T>>,
    restitution: PyReadonlyArray2<'py, T>,
    method_name: &str,
    precision_name: &str,
    admissible_tol: f64,
    threads: usize,
    out: OutBuffers<'py, T>,
) -> PyResult<()> {
    let (mut ov, mut odv, mut omu, mut olam, mut ost, mut oen, mut oco) = out;
    let want = Outputs {
        dv: odv.is_some(),
        lam: olam.is_some(),
        energy_error: oen.is_some(),
        cond: oco.is_some(),
    };
    let (opts, batch, v) = prepared(
        &v,
        &normal,
        &mass,
        dense,
        bilateral.as_ref(),
        &restitution,
        method_name,
        precision_name,
        admissible_tol,
        threads,
        want,
    )?;
    let contiguous = |name: &str| PyValueError::new_err(format!("out.{name} must be C-contiguous"));
    let bufs = OutcomeMut {
        v: ov.as_slice_mut().map_err(|_| contiguous("v"))?,
        dv: buffer(&mut odv, "dv")?,
        mu: omu.as_slice_mut().map_err(|_| contiguous("mu"))?,
        lam: buffer(&mut olam, "lam")?,
        status: ost.as_slice_mut().map_err(|_| contiguous("status"))?,
        energy_error: buffer(&mut oen, "energy_error")?,
        cond: buffer(&mut oco, "cond")?,
    };
    enter(py, || crate::driver::solve_into(&batch, &v, &opts, bufs))
}

fn map_generic<'py, T: numpy::Element + Real + Storage>(
    py: Python<'py>,
    normal: PyReadonlyArray2<'py, T>,
    mass: PyReadonlyArray2<'py, T>,
    dense: bool,
    bilateral: Option<PyReadonlyArray2<'py, T>>,
    restitution: PyReadonlyArray2<'py, T>,
    threads: usize,
) -> PyResult<MapArrays<'py, T>> {
    let opts = Options {
        threads,
        ..Options::default()
    };
    let batch = batch(&normal, &mass, dense, bilateral.as_ref(), &restitution)?;
    let (p, st) = enter(py, || crate::driver::impact_map(&batch, &opts))?;
    Ok((p.into_pyarray(py), st.into_pyarray(py)))
}

macro_rules! entry_points {
    ($impact:ident, $into:ident, $map:ident, $t:ty) => {
        /// Solve a flattened batch into the caller's (flat, C-contiguous) output arrays.
        #[pyfunction]
        #[pyo3(signature = (v, normal, mass, dense, bilateral, restitution, method, precision, admissible_tol, threads, out))]
        #[allow(clippy::too_many_arguments)]
        fn $into<'py>(
            py: Python<'py>,
            v: PyReadonlyArray2<'py, $t>,
            normal: PyReadonlyArray2<'py, $t>,
            mass: PyReadonlyArray2<'py, $t>,
            dense: bool,
            bilateral: Option<PyReadonlyArray2<'py, $t>>,
            restitution: PyReadonlyArray2<'py, $t>,
            method: &str,
            precision: &str,
            admissible_tol: f64,
            threads: usize,
            out: OutBuffers<'py, $t>,
        ) -> PyResult<()> {
            impact_into_generic(
                py, v, normal, mass, dense, bilateral, restitution, method, precision,
                admissible_tol, threads, out,
            )
        }

        /// Solve a flattened batch of impacts (see `carom._inputs.Problem`).
        #[pyfunction]
        #[pyo3(signature = (v, normal, mass, dense, bilateral, restitution, method, precision, admissible_tol, threads, outputs))]
        #[allow(clippy::too_many_arguments)]
        fn $impact<'py>(
            py: Python<'py>,
            v: PyReadonlyArray2<'py, $t>,
            normal: PyReadonlyArray2<'py, $t>,
            mass: PyReadonlyArray2<'py, $t>,
            dense: bool,
            bilateral: Option<PyReadonlyArray2<'py, $t>>,
            restitution: PyReadonlyArray2<'py, $t>,
            method: &str,
            precision: &str,
            admissible_tol: f64,
            threads: usize,
            outputs: (bool, bool, bool, bool),
        ) -> PyResult<Arrays<'py, $t>> {
            impact_generic(
                py, v, normal, mass, dense, bilateral, restitution, method, precision,
                admissible_tol, threads, outputs,
            )
        }

        /// The impact map P of a flattened batch, with statuses.
        #[pyfunction]
        #[pyo3(signature = (normal, mass, dense, bilateral, restitution, threads))]
        fn $map<'py>(
            py: Python<'py>,
            normal: PyReadonlyArray2<'py, $t>,
            mass: PyReadonlyArray2<'py, $t>,
            dense: bool,
            bilateral: Option<PyReadonlyArray2<'py, $t>>,
            restitution: PyReadonlyArray2<'py, $t>,
            threads: usize,
        ) -> PyResult<MapArrays<'py, $t>> {
            map_generic(py, normal, mass, dense, bilateral, restitution, threads)
        }
    };
}

entry_points!(impact_f64, impact_into_f64, impact_map_f64, f64);
entry_points!(impact_f32, impact_into_f32, impact_map_f32, f32);

/// Call in a forked child: rayon's threads do not survive fork, so run serially there.
#[pyfunction]
fn _after_fork() {
    crate::driver::after_fork_in_child();
}

/// Which SIMD level runs and why: this CPU's best, the override asked for, the levels this
/// build holds and its baseline features, and the lanes a block holds (for
/// `carom.show_config`).
#[pyfunction]
fn simd_config(py: Python<'_>) -> PyResult<Bound<'_, pyo3::types::PyDict>> {
    let c = Config::here();
    let active = level::active().ok();
    let d = pyo3::types::PyDict::new(py);
    d.set_item("level", active.map(Level::name))?;
    d.set_item("asked", level::asked())?;
    d.set_item("build_level", c.compiled_level().name())?;
    d.set_item(
        "build_levels",
        Level::built().iter().map(|l| l.name()).collect::<Vec<_>>(),
    )?;
    d.set_item("build_features", c.compiled.clone())?;
    d.set_item("cpu_level", c.cpu_level().name())?;
    d.set_item("cpu_features", c.cpu.clone())?;
    let lanes = active.unwrap_or(Level::Portable);
    d.set_item("lanes_float64", lanes_at::<f64>(lanes))?;
    d.set_item("lanes_float32", lanes_at::<f32>(lanes))?;
    Ok(d)
}

/// Number of threads rayon's default pool uses.
#[pyfunction]
fn default_threads() -> usize {
    rayon::current_num_threads()
}

#[pymodule]
mod _core {
    #[pymodule_export]
    use super::direct::{impact_direct, impact_map_direct, impact_reduce_direct};
    #[pymodule_export]
    use super::events::simulate;
    #[pymodule_export]
    use super::montecarlo::{draw, fused, impact_reduce, merge_moments, reduce, tally};
    #[pymodule_export]
    use super::{
        _after_fork, default_threads, impact_f32, impact_f64, impact_into_f32, impact_into_f64,
        impact_map_f32, impact_map_f64, overlapping, release_buffers, simd_config,
    };

    /// Refuse, at import, a build this CPU cannot run or a `CAROM_SIMD` level that cannot
    /// run: before any kernel, so never an illegal instruction.
    #[pymodule_init]
    fn init(_m: &pyo3::Bound<'_, pyo3::types::PyModule>) -> pyo3::PyResult<()> {
        super::level::active()
            .map(|_| ())
            .map_err(pyo3::exceptions::PyImportError::new_err)
    }
}
