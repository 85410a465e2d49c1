//! `carom.montecarlo`'s reductions: a chunk's observable (rows × columns, C-contiguous
//! float64, as the Python layer made it) and status codes reduced without the GIL; the
//! statistics returned as NumPy arrays, one entry per column.

use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::enter;
use crate::montecarlo::{self, Law, Projection, Sampler};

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

/// A run's moments so far, column by column (the arrays a statistic keeps).
type Running<'py> = (
    PyReadwriteArray1<'py, u64>,
    PyReadwriteArray1<'py, u64>,
    PyReadwriteArray1<'py, f64>,
    PyReadwriteArray1<'py, f64>,
    PyReadwriteArray1<'py, f64>,
    PyReadwriteArray1<'py, f64>,
);

/// A chunk's moments (`reduce`'s dict) merged in place after the run's so far, column by
/// column, by [`montecarlo::Moments::merge`].
#[pyfunction]
pub(super) fn merge_moments(run: Running<'_>, part: &Bound<'_, PyDict>) -> PyResult<()> {
    let (mut count, mut missing, mut mean, mut m2, mut min, mut max) = run;
    let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
        part.get_item(k)?
            .ok_or_else(|| PyValueError::new_err(format!("part: no {k:?}")))
    };
    let (pc, pmiss) = (get("count")?, get("missing")?);
    let (pc, pmiss): (PyReadonlyArray1<u64>, PyReadonlyArray1<u64>) =
        (pc.extract()?, pmiss.extract()?);
    let f = |k: &str| -> PyResult<Vec<f64>> {
        let a: PyReadonlyArray1<f64> = get(k)?.extract()?;
        Ok(slice(&a, k)?.to_vec())
    };
    let (pmean, pm2, pmin, pmax) = (f("mean")?, f("m2")?, f("min")?, f("max")?);
    let (pc, pmiss) = (slice(&pc, "count")?, slice(&pmiss, "missing")?);
    let mut_slice = |name: &str, n: usize| {
        PyValueError::new_err(format!("{name}: {n} columns expected, contiguous"))
    };
    let d = pc.len();
    let (c, ms, me, mm, lo, hi) = (
        count.as_slice_mut().map_err(|_| mut_slice("count", d))?,
        missing
            .as_slice_mut()
            .map_err(|_| mut_slice("missing", d))?,
        mean.as_slice_mut().map_err(|_| mut_slice("mean", d))?,
        m2.as_slice_mut().map_err(|_| mut_slice("m2", d))?,
        min.as_slice_mut().map_err(|_| mut_slice("min", d))?,
        max.as_slice_mut().map_err(|_| mut_slice("max", d))?,
    );
    let lens = [
        c.len(),
        ms.len(),
        me.len(),
        mm.len(),
        lo.len(),
        hi.len(),
        pmiss.len(),
        pmean.len(),
        pm2.len(),
        pmin.len(),
        pmax.len(),
    ];
    if lens.iter().any(|&l| l != d) {
        return Err(PyValueError::new_err(format!(
            "merge_moments: columns of lengths {lens:?}, not all {d}"
        )));
    }
    for j in 0..d {
        let mut a = montecarlo::Moments {
            count: c[j],
            missing: ms[j],
            mean: me[j],
            m2: mm[j],
            min: lo[j],
            max: hi[j],
        };
        a.merge(&montecarlo::Moments {
            count: pc[j],
            missing: pmiss[j],
            mean: pmean[j],
            m2: pm2[j],
            min: pmin[j],
            max: pmax[j],
        });
        (c[j], ms[j], me[j], mm[j], lo[j], hi[j]) =
            (a.count, a.missing, a.mean, a.m2, a.min, a.max);
    }
    Ok(())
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
    columns(py, &cols, ed.is_some())
}

/// A reduction's columns as `reduce` returns them: per statistic an array over the columns.
fn columns<'py>(
    py: Python<'py>,
    cols: &[montecarlo::Column],
    hist: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let d = cols.len();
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
    if hist {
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

/// A law as the Python layer describes it: its kind, its parameters (flat float64 vectors)
/// and its integers (`[m]`, and for a pair its two index lists).
type LawSpec = (String, Vec<Vec<f64>>, Vec<Vec<usize>>);

/// A sampler: `(m, k, normal, mass, dense, restitution, v, bilateral, projection, P)`.
type SamplerSpec = (
    usize,
    usize,
    LawSpec,
    LawSpec,
    bool,
    LawSpec,
    LawSpec,
    Option<Vec<f64>>,
    String,
    Option<Vec<f64>>,
);

fn law((kind, p, ints): LawSpec, name: &str) -> PyResult<Law> {
    let mut p = p.into_iter();
    let mut next = || p.next().unwrap_or_default();
    let m = ints.first().and_then(|x| x.first()).copied().unwrap_or(0);
    Ok(match kind.as_str() {
        "fixed" => Law::Fixed(next()),
        "normal" => Law::Normal {
            mean: next(),
            scale: next(),
        },
        "normal_cov" => Law::NormalCov {
            mean: next(),
            root: next(),
        },
        "uniform" => Law::Uniform {
            low: next(),
            high: next(),
        },
        "log_uniform" => Law::LogUniform {
            a: next(),
            b: next(),
        },
        "direction" => Law::Direction { m },
        "pair" => Law::Pair {
            m,
            first: ints.get(1).cloned().unwrap_or_default(),
            second: ints.get(2).cloned().unwrap_or_default(),
        },
        _ => {
            return Err(PyValueError::new_err(format!(
                "{name}: unknown law {kind:?}"
            )))
        }
    })
}

fn sampler(spec: SamplerSpec) -> PyResult<Sampler> {
    let (m, k, normal, mass, dense, restitution, v, bilateral, projection, p) = spec;
    let s = Sampler {
        m,
        k,
        normal: law(normal, "normal")?,
        mass: law(mass, if dense { "mass_matrix" } else { "mass" })?,
        dense,
        restitution: law(restitution, "restitution")?,
        v: law(v, "v")?,
        bilateral,
        projection: match (projection.as_str(), p) {
            ("none", _) => Projection::None,
            ("fixed", Some(p)) => Projection::Fixed(p),
            ("per_sample", _) => Projection::PerSample,
            _ => return Err(PyValueError::new_err("bilateral: unknown projection")),
        },
    };
    s.check()?;
    Ok(s)
}

/// Samples `start..start + n` of a sampler under `key`: the drawn operands (fixed ones are
/// left out), as arrays of `n` rows.
#[pyfunction]
pub(super) fn draw<'py>(
    py: Python<'py>,
    spec: SamplerSpec,
    key: (u64, u64),
    start: u64,
    n: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let s = sampler(spec)?;
    let d = enter(py, || s.draw([key.0, key.1], start, n, 0))?;
    let out = PyDict::new(py);
    let (m, v) = (s.m, d.v);
    out.set_item(
        "v",
        Array2::from_shape_vec((n, m), v)
            .expect("n × m")
            .into_pyarray(py),
    )?;
    for (name, x, w) in [
        ("normal", d.normal, m),
        ("mass", d.mass, m),
        ("restitution", d.restitution, 1),
    ] {
        if !x.is_empty() {
            if w == 1 {
                out.set_item(name, x.into_pyarray(py))?;
            } else {
                let a = Array2::from_shape_vec((n, w), x).expect("n × w");
                out.set_item(name, a.into_pyarray(py))?;
            }
        }
    }
    Ok(out)
}

/// Counts of each status code.
type Counts<'py> = Bound<'py, numpy::PyArray1<u64>>;

/// A chunk's statistics for Python: per observable `reduce`'s dict, and the status counts.
pub(super) type Reduced<'py> = (Vec<Bound<'py, PyDict>>, Counts<'py>);

/// A fused chunk: samples `start..start + n` drawn, struck and reduced in the core; per
/// observable (v, dv, mu, lam when k > 0, energy_error, cond) `reduce`'s dict, and the
/// status counts.
#[pyfunction]
#[pyo3(signature = (spec, key, start, n, edges, threads))]
pub(super) fn fused<'py>(
    py: Python<'py>,
    spec: SamplerSpec,
    key: (u64, u64),
    start: u64,
    n: usize,
    edges: Vec<Option<Vec<f64>>>,
    threads: usize,
) -> PyResult<Reduced<'py>> {
    let s = sampler(spec)?;
    let f = enter(py, || s.fused([key.0, key.1], start, n, &edges, threads))?;
    reduced(py, &f, &edges)
}

/// A flattened batch (as `impact_f64` takes it) struck and reduced block by block in the core:
/// per observable `reduce`'s dict, and the status counts — the bits of `impact_f64` and then
/// `reduce` over its outputs, without the outputs.
#[pyfunction]
#[pyo3(signature = (v, normal, mass, dense, bilateral, restitution, method, precision, admissible_tol, threads, edges))]
#[allow(clippy::too_many_arguments)]
pub(super) fn impact_reduce<'py>(
    py: Python<'py>,
    v: PyReadonlyArray2<'py, f64>,
    normal: PyReadonlyArray2<'py, f64>,
    mass: PyReadonlyArray2<'py, f64>,
    dense: bool,
    bilateral: Option<PyReadonlyArray2<'py, f64>>,
    restitution: PyReadonlyArray2<'py, f64>,
    method: &str,
    precision: &str,
    admissible_tol: f64,
    threads: usize,
    edges: Vec<Option<Vec<f64>>>,
) -> PyResult<Reduced<'py>> {
    let (opts, batch, v) = super::prepared(
        &v,
        &normal,
        &mass,
        dense,
        bilateral.as_ref(),
        &restitution,
        method,
        precision,
        admissible_tol,
        threads,
        crate::api::Outputs::default(),
    )?;
    let f = enter(py, || montecarlo::struck(&batch, &v, &opts, &edges))?;
    reduced(py, &f, &edges)
}

/// A chunk reduced in the core, for Python: per observable `reduce`'s dict, and the status
/// counts.
pub(super) fn reduced<'py>(
    py: Python<'py>,
    f: &montecarlo::Fused,
    edges: &[Option<Vec<f64>>],
) -> PyResult<Reduced<'py>> {
    let cols = f
        .columns
        .iter()
        .zip(edges)
        .map(|(c, e)| columns(py, c, e.is_some()))
        .collect::<PyResult<Vec<_>>>()?;
    Ok((cols, f.tally.to_vec().into_pyarray(py)))
}
