//! The direct path of `carom.impact`: a call whose arrays the core can read as they are —
//! one dtype (float64 or float32), C-contiguous, each either one entry per impact of a
//! 1-D batch or one shared by the whole batch — goes straight from NumPy to the core,
//! without the Python layer's checking and broadcasting (~10 µs, which is most of the cost
//! of a small batch). Anything else returns `None`, and the general path handles it,
//! raising its errors: this path only ever accepts calls the general one would accept, and
//! gives them the same arrays, so the results are the same bits.

use numpy::{Element, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyFloat, PyInt, PyTuple};

use std::panic::{catch_unwind, AssertUnwindSafe};

use super::{caught, enter, method, precision, recycled, Recyclable};
use crate::batch::Extend;
use crate::real::Real;
use crate::scene::{Mass, Method, Operand, Options, Precision, Scene};

/// An array argument the core can read in place: of `T`, C-contiguous, aligned, with
/// `core` trailing dimensions and at most one batch dimension before them.
struct Arg<'py, T: Element> {
    a: PyReadonlyArrayDyn<'py, T>,
    /// The batch dimension's length, `None` for an operand shared by the batch.
    batch: Option<usize>,
}

impl<'py, T: Element> Arg<'py, T> {
    fn new(x: &Bound<'py, PyAny>, core: usize) -> Option<Self> {
        let a = x.cast::<PyArrayDyn<T>>().ok()?;
        let nd = a.ndim();
        let aligned = (a.data() as usize).is_multiple_of(std::mem::align_of::<T>());
        if !(nd == core || nd == core + 1) || !a.is_c_contiguous() || !aligned {
            return None;
        }
        let batch = (nd > core).then(|| a.shape()[0]);
        Some(Self {
            a: a.try_readonly().ok()?,
            batch,
        })
    }

    /// The trailing (per-impact) dimensions.
    fn core(&self) -> &[usize] {
        let s = self.a.shape();
        &s[usize::from(self.batch.is_some())..]
    }

    /// The core's view: one row per impact, or the one shared row.
    fn operand(&self, len: usize) -> Option<Operand<'_, T>> {
        let data = self.a.as_slice().ok()?;
        match self.batch {
            Some(_) => Operand::new(data, len).ok(),
            None => Some(Operand::shared(data)),
        }
    }
}

/// `restitution`: a Python number in `[0, 1]` (shared), or an array of `T` of one entry
/// per impact (1-D) or one in all (0-D), every entry in `[0, 1]`.
enum Restitution<'py, T: Element> {
    Number([T; 1]),
    Array(Arg<'py, T>),
}

impl<'py, T: Element + Real> Restitution<'py, T> {
    fn new(x: &Bound<'py, PyAny>) -> Option<Self> {
        // Exact ints only: a bool goes the general way.
        if x.is_instance_of::<PyFloat>() || x.is_exact_instance_of::<PyInt>() {
            let e: f64 = x.extract().ok()?;
            return (0.0..=1.0)
                .contains(&e)
                .then(|| Self::Number([T::from_f64(e)]));
        }
        let e = Arg::new(x, 0)?;
        let zero_one = T::ZERO..=T::ONE;
        e.a.as_slice()
            .ok()?
            .iter()
            .all(|x| zero_one.contains(x))
            .then_some(Self::Array(e))
    }

    fn batch(&self) -> Option<usize> {
        match self {
            Self::Number(_) => None,
            Self::Array(a) => a.batch,
        }
    }

    fn operand(&self) -> Option<Operand<'_, T>> {
        match self {
            Self::Number(e) => Some(Operand::shared(e)),
            Self::Array(a) => a.operand(1),
        }
    }
}

/// The batch length all the per-impact arguments agree on: `Some(None)` for one impact
/// (every operand shared), `None` if they disagree or the batch is empty.
fn batch_of(batches: impl IntoIterator<Item = Option<usize>>) -> Option<Option<usize>> {
    let mut n = None;
    for b in batches.into_iter().flatten() {
        if b == 0 || n.is_some_and(|n| n != b) {
            return None;
        }
        n = Some(b);
    }
    Some(n)
}

/// The arguments of `carom.impact` as the Python layer received them.
pub(super) struct Call<'a, 'py> {
    pub v: &'a Bound<'py, PyAny>,
    pub normal: &'a Bound<'py, PyAny>,
    pub mass: &'a Bound<'py, PyAny>,
    pub mass_matrix: &'a Bound<'py, PyAny>,
    pub bilateral: &'a Bound<'py, PyAny>,
    pub restitution: &'a Bound<'py, PyAny>,
    pub method: Method,
    pub precision: Precision,
    pub threads: usize,
}

/// Solve `call` in `T` if its arrays can be read as they are; `None` otherwise.
fn solve<'py, T: Recyclable + Real + Extend>(
    py: Python<'py>,
    call: &Call<'_, 'py>,
) -> PyResult<Option<Bound<'py, PyTuple>>> {
    let bail = Ok(None);
    if T::EPSILON.to_f64() == f64::EPSILON
        && matches!(call.method, Method::Schur | Method::Kkt)
        && call.precision == Precision::Extended
    {
        return bail; // not available: the general path raises
    }
    let (Some(v), Some(normal)) = (Arg::<T>::new(call.v, 1), Arg::<T>::new(call.normal, 1)) else {
        return bail;
    };
    let m = v.core()[0];
    if m == 0 || normal.core() != [m] {
        return bail;
    }
    let (metric, dense) = match (call.mass.is_none(), call.mass_matrix.is_none()) {
        (false, true) => match Arg::<T>::new(call.mass, 1) {
            Some(a) if a.core() == [m] => (a, false),
            _ => return bail,
        },
        (true, false) => match Arg::<T>::new(call.mass_matrix, 2) {
            Some(a) if a.core() == [m, m] => (a, true),
            _ => return bail,
        },
        _ => return bail,
    };
    let g = if call.bilateral.is_none() {
        None
    } else {
        match Arg::<T>::new(call.bilateral, 2) {
            Some(a) if a.core()[1] == m && a.core()[0] < m => Some(a),
            _ => return bail,
        }
    };
    let Some(e) = Restitution::<T>::new(call.restitution) else {
        return bail;
    };
    let k = g.as_ref().map_or(0, |g| g.core()[0]);
    let g_batch = g.as_ref().and_then(|g| g.batch);
    let rows = [v.batch, normal.batch, metric.batch, e.batch()];
    let Some(n) = batch_of(rows.into_iter().chain([g_batch.filter(|_| k > 0)])) else {
        return bail;
    };
    if k == 0 && g_batch.is_some() && g_batch != n {
        // A batch carried by rows the core never reads: the general path broadcasts.
        return bail;
    }
    let operands = (
        v.operand(m),
        normal.operand(m),
        metric.operand(if dense { m * m } else { m }),
        e.operand(),
    );
    let (Some(vo), Some(no), Some(mo), Some(eo)) = operands else {
        return bail;
    };
    let bilateral = match &g {
        Some(g) if k > 0 => match g.operand(k * m) {
            Some(o) => Some(o),
            None => return bail,
        },
        _ => None,
    };
    let scene = Scene {
        m,
        k,
        mass: if dense {
            Mass::Dense(mo)
        } else {
            Mass::Diagonal(mo)
        },
        bilateral,
        normal: no,
        restitution: eo,
    };
    let opts = Options {
        method: call.method,
        precision: call.precision,
        threads: call.threads,
        ..Options::default()
    };
    let run = || crate::batch::solve(&scene, &vo, &opts);
    // One impact (~1 µs) keeps the GIL: releasing and taking it back would cost a tenth of
    // the call.
    let o = match n {
        None => caught(catch_unwind(AssertUnwindSafe(run)))?,
        Some(_) => enter(py, run)?,
    };
    let out = match n {
        // One impact: Python numbers, a `Status` code.
        None => (
            recycled(py, o.v, [m])?,
            recycled(py, o.dv, [m])?,
            o.mu[0].to_f64(),
            recycled(py, o.lam, [k])?,
            o.status[0],
            o.energy_error[0].to_f64(),
            o.cond[0].to_f64(),
        )
            .into_pyobject(py)?,
        Some(n) => (
            recycled(py, o.v, [n, m])?,
            recycled(py, o.dv, [n, m])?,
            recycled(py, o.mu, [n])?,
            recycled(py, o.lam, [n, k])?,
            recycled(py, o.status, [n])?,
            recycled(py, o.energy_error, [n])?,
            recycled(py, o.cond, [n])?,
        )
            .into_pyobject(py)?,
    };
    Ok(Some(out))
}

/// The direct path of `carom.impact` (see the module docs): the results as
/// `(v, dv, mu, lam, status, energy_error, cond)` — arrays over the batch, or for one
/// impact `v`, `dv`, `lam` arrays and the rest Python numbers — or `None` if the call
/// needs the general path.
#[pyfunction]
#[pyo3(signature = (v, normal, mass, mass_matrix, bilateral, restitution, method_name, precision_name, threads))]
#[allow(clippy::too_many_arguments)]
pub(super) fn impact_direct<'py>(
    py: Python<'py>,
    v: &Bound<'py, PyAny>,
    normal: &Bound<'py, PyAny>,
    mass: &Bound<'py, PyAny>,
    mass_matrix: &Bound<'py, PyAny>,
    bilateral: &Bound<'py, PyAny>,
    restitution: &Bound<'py, PyAny>,
    method_name: &str,
    precision_name: &str,
    threads: usize,
) -> PyResult<Option<Bound<'py, PyTuple>>> {
    let (Ok(method), Ok(precision)) = (method(method_name), precision(precision_name)) else {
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
    };
    if v.cast::<PyArrayDyn<f64>>().is_ok() {
        solve::<f64>(py, &call)
    } else if v.cast::<PyArrayDyn<f32>>().is_ok() {
        solve::<f32>(py, &call)
    } else {
        Ok(None)
    }
}
