//! `carom.montecarlo`'s reductions: a chunk's observable (rows × columns, C-contiguous
//! float64, as the Python layer made it) and status codes reduced without the GIL; the
//! statistics returned as NumPy arrays, one entry per column.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::enter;
use crate::montecarlo;

fn slice<'a, T: numpy::Element>(a: &'a PyReadonlyArray1<'_, T>, name: &str) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| PyValueError::new_err(format!("{name}: a contiguous array is needed")))
}

/// How many of each status code (0–255) `codes` holds.
#[pyfunction]
pub(super) fn tally<'py>(
    py: Python<'py>,
    codes: PyReadonlyArray1<'py, u8>,
) -> PyResult<Bound<'py, numpy::PyArray1<u64>>> {
    let c = slice(&codes, "codes")?;
    let t = enter(py, || Ok(montecarlo::tally(c)))?;
    Ok(t.to_vec().into_pyarray(py))
}

/// Moments, extrema and histogram counts of each column of `x`, over the rows whose
/// `status` is 0 (all rows without it).
#[pyfunction]
#[pyo3(signature = (x, status, edges, threads))]
pub(super) fn reduce<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    status: Option<PyReadonlyArray1<'py, u8>>,
    edges: Option<PyReadonlyArray1<'py, f64>>,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = x.shape()[1];
    let xs = x
        .as_slice()
        .map_err(|_| PyValueError::new_err("x: a C-contiguous array is needed"))?;
    let st = status.as_ref().map(|s| slice(s, "status")).transpose()?;
    let ed = edges.as_ref().map(|e| slice(e, "edges")).transpose()?;
    let cols = enter(py, || montecarlo::reduce(xs, d, st, ed, threads))?;
    let bins = cols.first().map_or(0, |c| c.counts.len());
    let pick = |f: &dyn Fn(&montecarlo::Moments) -> f64| {
        cols.iter().map(|c| f(&c.moments)).collect::<Vec<f64>>()
    };
    let out = PyDict::new(py);
    let count: Vec<u64> = cols.iter().map(|c| c.moments.count).collect();
    let missing: Vec<u64> = cols.iter().map(|c| c.moments.missing).collect();
    out.set_item("count", count.into_pyarray(py))?;
    out.set_item("missing", missing.into_pyarray(py))?;
    out.set_item("mean", pick(&|m| m.mean).into_pyarray(py))?;
    out.set_item("m2", pick(&|m| m.m2).into_pyarray(py))?;
    out.set_item("min", pick(&|m| m.min).into_pyarray(py))?;
    out.set_item("max", pick(&|m| m.max).into_pyarray(py))?;
    if ed.is_some() {
        let mut h = Array2::<u64>::zeros((d, bins));
        for (j, c) in cols.iter().enumerate() {
            for (b, &k) in c.counts.iter().enumerate() {
                h[[j, b]] = k;
            }
        }
        out.set_item("counts", h.into_pyarray(py))?;
        let under: Vec<u64> = cols.iter().map(|c| c.under).collect();
        let over: Vec<u64> = cols.iter().map(|c| c.over).collect();
        out.set_item("under", under.into_pyarray(py))?;
        out.set_item("over", over.into_pyarray(py))?;
    }
    Ok(out)
}
