//! Python numbers, NumPy scalars and nested lists of numbers, read (and NumPy scalars made)
//! without a round trip through NumPy arrays, each exactly as NumPy would read it: the
//! direct path takes the arguments of one impact or a small batch given as lists, and
//! returns one impact's scalars in the result's dtype.

use numpy::npyffi::{get_type_object, NpyTypes, PY_ARRAY_API};
use numpy::{Element, PyArrayDescrMethods};
use pyo3::ffi;
use pyo3::prelude::*;
use pyo3::types::{PyFloat, PyInt, PyList, PyTuple};

/// Nested lists or tuples of numbers, as `numpy.asarray` reads them into a float64 array.
pub(super) struct Nested<const N: usize> {
    /// The dimensions, zero after `ndim`.
    pub shape: [usize; N],
    pub ndim: usize,
    /// The entries in C order.
    pub entries: Vec<f64>,
}

/// `x` if it is nested lists or tuples (exactly those types, as deep as its first entries
/// show, at most `N` levels, none empty) of Python floats and ints that NumPy reads as
/// float64 (not bools, ints within int64); `None` for anything else, ragged included.
pub(super) fn nested<const N: usize>(x: &Bound<'_, PyAny>) -> Option<Nested<N>> {
    let mut shape = [0; N];
    let mut ndim = 0;
    let mut probe = x.clone();
    while let Some(len) = sequence_len(&probe) {
        if len == 0 || ndim == N {
            return None;
        }
        shape[ndim] = len;
        ndim += 1;
        probe = probe.get_item(0).ok()?;
    }
    if ndim == 0 {
        return None;
    }
    let mut entries = Vec::with_capacity(shape[..ndim].iter().product());
    fill(x, &shape[..ndim], &mut entries)?;
    Some(Nested {
        shape,
        ndim,
        entries,
    })
}

fn sequence_len(x: &Bound<'_, PyAny>) -> Option<usize> {
    if let Ok(l) = x.cast_exact::<PyList>() {
        Some(l.len())
    } else {
        x.cast_exact::<PyTuple>().ok().map(|t| t.len())
    }
}

/// Append the entries of `x`, of shape `shape`, to `out`.
fn fill(x: &Bound<'_, PyAny>, shape: &[usize], out: &mut Vec<f64>) -> Option<()> {
    let Some((&len, inner)) = shape.split_first() else {
        out.push(element(x)?);
        return Some(());
    };
    if let Ok(l) = x.cast_exact::<PyList>() {
        if l.len() != len {
            return None;
        }
        l.iter().try_for_each(|item| fill(&item, inner, out))
    } else {
        let t = x.cast_exact::<PyTuple>().ok()?;
        if t.len() != len {
            return None;
        }
        t.iter().try_for_each(|item| fill(&item, inner, out))
    }
}

/// An entry of a list as NumPy reads it into float64: a float (or a subclass such as
/// `numpy.float64`) as it is, an int within int64 rounded to nearest (NumPy's cast).
fn element(x: &Bound<'_, PyAny>) -> Option<f64> {
    if let Ok(f) = x.cast::<PyFloat>() {
        return Some(f.value());
    }
    if x.is_exact_instance_of::<PyInt>() {
        return x.extract::<i64>().ok().map(|i| i as f64);
    }
    None
}

/// A number as `float(x)` reads it: a Python float (or `numpy.float64`), an int, a
/// `numpy.float32` or a NumPy integer; `None` for anything else (a bool included).
pub(super) fn real(x: &Bound<'_, PyAny>) -> Option<f64> {
    if let Ok(f) = x.cast::<PyFloat>() {
        return Some(f.value());
    }
    let ok = x.is_exact_instance_of::<PyInt>()
        || is_numpy(x, NpyTypes::PyFloatArrType_Type, true)
        || numpy_integer(x);
    ok.then(|| x.extract::<f64>().ok()).flatten()
}

/// A positive or zero integer given as a Python int or a NumPy integer (not a bool).
pub(super) fn count(x: &Bound<'_, PyAny>) -> Option<usize> {
    if x.is_exact_instance_of::<PyInt>() || numpy_integer(x) {
        x.extract().ok()
    } else {
        None
    }
}

fn numpy_integer(x: &Bound<'_, PyAny>) -> bool {
    is_numpy(x, NpyTypes::PyIntegerArrType_Type, false)
        && !is_numpy(x, NpyTypes::PyTimedeltaArrType_Type, false)
}

/// Whether `x` is of the NumPy scalar type `ty` (`exact`), or of a subclass of it.
fn is_numpy(x: &Bound<'_, PyAny>, ty: NpyTypes, exact: bool) -> bool {
    let py = x.py();
    // SAFETY: NumPy's C API (imported on first use by `get_type_object`) holds its scalar
    // type objects for the life of the interpreter; `x` is a live object, and the type
    // check only reads its type.
    unsafe {
        let t = get_type_object(py, ty);
        if exact {
            ffi::Py_TYPE(x.as_ptr()) == t
        } else {
            ffi::PyObject_TypeCheck(x.as_ptr(), t) != 0
        }
    }
}

/// A NumPy scalar of `T`'s dtype (`numpy.float64`, `numpy.float32`) holding `x`.
pub(super) fn scalar<T: Element>(py: Python<'_>, mut x: T) -> PyResult<Bound<'_, PyAny>> {
    let dtype = T::get_dtype(py);
    // SAFETY: `PyArray_Scalar` copies one element of `dtype` — `T`'s own, a plain number, so
    // no base object is needed — from `x`, which outlives the call; it borrows `dtype`
    // (kept alive by the binding) and returns a new reference or null with an exception
    // set, which `from_owned_ptr_or_err` takes over.
    unsafe {
        let p = PY_ARRAY_API.PyArray_Scalar(
            py,
            (&raw mut x).cast(),
            dtype.as_dtype_ptr(),
            std::ptr::null_mut(),
        );
        Bound::from_owned_ptr_or_err(py, p)
    }
}
