//! `carom.events.simulate`'s entry point: the operands as the Python layer flattened them
//! (rows per system, or one shared), the constraints as `(kind, first, second, parameters,
//! restitution)`, run without the GIL; the results handed to NumPy without copying, the
//! log's columns in memory a later run reuses.

use numpy::{IntoPyArray, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{enter, flat, operand};
use crate::api::Mass;
use crate::events::{simulate as run, Constraint, Kind, Options, Systems};

/// A constraint as the Python layer describes it.
type Spec<'py> = (
    String,
    Vec<usize>,
    Vec<usize>,
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
);

fn kind(name: &str) -> PyResult<Kind> {
    Ok(match name {
        "plane" => Kind::Plane,
        "distance" => Kind::Distance,
        "inside" => Kind::Inside,
        "capsule" => Kind::Capsule,
        _ => {
            return Err(PyValueError::new_err(format!(
                "unknown constraint kind {name:?}"
            )))
        }
    })
}

/// Run a flattened batch of systems (see `carom.events._simulate`).
#[pyfunction]
#[pyo3(signature = (q, v, mass, dense, bilateral, acceleration, constraints, t_final, max_events, log, states, threads))]
#[allow(clippy::too_many_arguments)]
pub(super) fn simulate<'py>(
    py: Python<'py>,
    q: PyReadonlyArray2<'py, f64>,
    v: PyReadonlyArray2<'py, f64>,
    mass: PyReadonlyArray2<'py, f64>,
    dense: bool,
    bilateral: Option<PyReadonlyArray2<'py, f64>>,
    acceleration: Option<PyReadonlyArray2<'py, f64>>,
    constraints: Vec<Spec<'py>>,
    t_final: Option<PyReadonlyArray2<'py, f64>>,
    max_events: Option<u64>,
    log: bool,
    states: bool,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let m = q.shape()[1];
    let mo = operand(&mass, if dense { "mass_matrix" } else { "mass" })?;
    let k = bilateral.as_ref().map_or(0, |g| g.shape()[1] / m.max(1));
    let mut cons = Vec::with_capacity(constraints.len());
    for (name, first, second, params, e) in &constraints {
        cons.push(Constraint {
            kind: kind(name)?,
            first: first.clone(),
            second: second.clone(),
            params: operand(params, "constraint parameters")?,
            restitution: operand(e, "restitution")?,
        });
    }
    let sys = Systems {
        m,
        k,
        q: operand(&q, "q")?,
        v: operand(&v, "v")?,
        mass: if dense {
            Mass::Dense(mo)
        } else {
            Mass::Diagonal(mo)
        },
        bilateral: bilateral
            .as_ref()
            .map(|g| operand(g, "bilateral"))
            .transpose()?,
        acceleration: acceleration
            .as_ref()
            .map(|a| operand(a, "acceleration"))
            .transpose()?,
        constraints: cons,
        t_final: t_final
            .as_ref()
            .map(|t| operand(t, "t_final"))
            .transpose()?,
        max_events,
    };
    let opts = Options {
        log,
        states,
        threads,
        ..Options::default()
    };
    let f = enter(py, || run(&sys, &opts))?;
    let d = PyDict::new(py);
    d.set_item("q", f.q.into_pyarray(py))?;
    d.set_item("v", f.v.into_pyarray(py))?;
    d.set_item("t", f.t.into_pyarray(py))?;
    d.set_item("events", f.events.into_pyarray(py))?;
    d.set_item("outcome", f.outcome.into_pyarray(py))?;
    d.set_item("energy_error", f.energy_error.into_pyarray(py))?;
    if log {
        let l = f.log;
        d.set_item("log_system", flat(py, l.system)?)?;
        d.set_item("log_time", flat(py, l.time)?)?;
        d.set_item("log_constraint", flat(py, l.constraint)?)?;
        d.set_item("log_mu", flat(py, l.mu)?)?;
        d.set_item("log_status", flat(py, l.status)?)?;
        if states {
            d.set_item("log_q", flat(py, l.q)?)?;
            d.set_item("log_v", flat(py, l.v)?)?;
        }
    }
    Ok(d)
}
