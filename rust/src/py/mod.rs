//! Python bindings (`ppr_rs._core`): convert numpy arrays to core types, call the core with the
//! GIL released (one trajectory on the calling thread, batches on the shared worker pool), and
//! map core errors to Python exceptions.

use nalgebra::{Matrix4, Vector3, Vector4};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyUntypedArrayMethods,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use pyo3::exceptions::{
    PyKeyboardInterrupt, PyMemoryError, PyRuntimeError, PyTypeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::batch;
use crate::control::{Controller, Flatness, LoopState, Passivity};
use crate::disturbance::Disturbance;
use crate::error::{try_vec, Error};
use crate::flatness;
use crate::integrate::rk4_step;
use crate::model;
use crate::params::Params;
use crate::real::sin_cos;
use crate::sampled;

mod buffer;
mod law;
use crate::sim::{self, closed_loop, Options, Outcome, Recorder};
use crate::trajectory::{Flat, Trajectory, ORDER};
use crate::workers;
use law::PyLaw;

/// Core errors as Python exceptions: a bad input is a `ValueError` naming the field, a refused
/// allocation a `MemoryError`, a refused thread a `RuntimeError`, a cancelled run a
/// `KeyboardInterrupt`.
fn ve(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::InvalidArgument { .. } => PyValueError::new_err(msg),
        Error::OutOfMemory { .. } => PyMemoryError::new_err(msg),
        Error::Thread { .. } => PyRuntimeError::new_err(msg),
        Error::Cancelled => PyKeyboardInterrupt::new_err(msg),
    }
}

fn fixed<const N: usize>(field: &'static str, a: &PyReadonlyArray1<'_, f64>) -> PyResult<[f64; N]> {
    let s = a
        .as_slice()
        .map_err(|_| PyValueError::new_err(format!("{field}: must be a contiguous array")))?;
    s.try_into().map_err(|_| {
        PyValueError::new_err(format!("{field}: expected {N} values, got {}", s.len()))
    })
}

fn params(a: &PyReadonlyArray1<'_, f64>) -> PyResult<Params> {
    Params::from_array(fixed::<5>("params", a)?).map_err(ve)
}

fn vec4(field: &'static str, a: &PyReadonlyArray1<'_, f64>) -> PyResult<Vector4<f64>> {
    Ok(Vector4::from(fixed::<4>(field, a)?))
}

fn mat4_to_py<'py>(py: Python<'py>, m: &Matrix4<f64>) -> Bound<'py, PyArray2<f64>> {
    // nalgebra is column-major, numpy row-major: copy element by element.
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|i| (0..4).map(|j| m[(i, j)]).collect())
        .collect();
    PyArray2::from_vec2(py, &rows).expect("4x4 is rectangular")
}

fn flat_from_py(field: &'static str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Flat> {
    if a.shape() != [ORDER + 1, 3] {
        return Err(PyValueError::new_err(format!(
            "{field}: expected shape (5, 3), got {:?}",
            a.shape()
        )));
    }
    let v = a.as_array();
    let mut f = [[0.0; 3]; ORDER + 1];
    for (k, row) in f.iter_mut().enumerate() {
        for (i, x) in row.iter_mut().enumerate() {
            *x = v[[k, i]];
        }
    }
    Ok(f)
}

fn trajectory(
    breaks: &PyReadonlyArray1<'_, f64>,
    coeffs: &PyReadonlyArray3<'_, f64>,
    start: &PyReadonlyArray1<'_, f64>,
    goal: &PyReadonlyArray1<'_, f64>,
) -> PyResult<Trajectory> {
    let shape = coeffs.shape();
    let b = breaks
        .as_slice()
        .map_err(|_| PyValueError::new_err("breaks: must be contiguous"))?;
    if shape[1] != 3 || shape[0] + 1 != b.len() {
        return Err(PyValueError::new_err(format!(
            "coeffs: expected shape ({}, 3, ncoef), got {shape:?}",
            b.len().saturating_sub(1)
        )));
    }
    let c: Vec<f64> = coeffs.as_array().iter().copied().collect();
    let tr = Trajectory::new(b, &c, shape[2]).map_err(ve)?;
    tr.with_holds(fixed::<3>("start", start)?, fixed::<3>("goal", goal)?)
        .map_err(ve)
}

/// (4,4) D(q).
#[pyfunction]
fn mass_matrix<'py>(
    py: Python<'py>,
    params_: PyReadonlyArray1<'py, f64>,
    q: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    Ok(mat4_to_py(
        py,
        &model::mass_matrix(&params(&params_)?, &vec4("q", &q)?),
    ))
}

/// (4,4) C(q, qdot).
#[pyfunction]
fn coriolis<'py>(
    py: Python<'py>,
    params_: PyReadonlyArray1<'py, f64>,
    q: PyReadonlyArray1<'py, f64>,
    qdot: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    Ok(mat4_to_py(
        py,
        &model::coriolis(&params(&params_)?, &vec4("q", &q)?, &vec4("qdot", &qdot)?),
    ))
}

/// (4,4) stiffness matrix.
#[pyfunction]
fn stiffness_matrix<'py>(
    py: Python<'py>,
    params_: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    Ok(mat4_to_py(py, &model::stiffness_matrix(&params(&params_)?)))
}

/// (4,) accelerations for inputs u = (F1, F2, T).
#[pyfunction]
fn forward_dynamics<'py>(
    py: Python<'py>,
    params_: PyReadonlyArray1<'py, f64>,
    q: PyReadonlyArray1<'py, f64>,
    qdot: PyReadonlyArray1<'py, f64>,
    u: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let u = Vector3::from(fixed::<3>("u", &u)?);
    let a = model::forward_dynamics(
        &params(&params_)?,
        &vec4("q", &q)?,
        &vec4("qdot", &qdot)?,
        &u,
    );
    Ok(a.as_slice().to_vec().into_pyarray(py))
}

/// Total energy [J].
#[pyfunction]
fn energy(
    params_: PyReadonlyArray1<'_, f64>,
    q: PyReadonlyArray1<'_, f64>,
    qdot: PyReadonlyArray1<'_, f64>,
) -> PyResult<f64> {
    Ok(model::energy(
        &params(&params_)?,
        &vec4("q", &q)?,
        &vec4("qdot", &qdot)?,
    ))
}

/// (3,) theta_d and its first two derivatives from flat derivatives (5, 3).
#[pyfunction]
fn theta_d<'py>(
    py: Python<'py>,
    params_: PyReadonlyArray1<'py, f64>,
    flat: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let f = flat_from_py("flat", &flat)?;
    Ok(flatness::theta_d(&params(&params_)?, &f)
        .to_vec()
        .into_pyarray(py))
}

/// (4, 3) flat derivatives 0..3 from the state x (8) and extension (F1, F1dot, F2, F2dot).
#[pyfunction]
fn flat_from_state<'py>(
    py: Python<'py>,
    params_: PyReadonlyArray1<'py, f64>,
    x: PyReadonlyArray1<'py, f64>,
    ext: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let x = fixed::<8>("x", &x)?;
    let q = Vector4::new(x[0], x[1], x[2], x[3]);
    let qd = Vector4::new(x[4], x[5], x[6], x[7]);
    let (s, c) = sin_cos(q[3]);
    let f = flatness::flat_from_state(&params(&params_)?, &q, &qd, &vec4("ext", &ext)?, s, c);
    let rows: Vec<Vec<f64>> = f.iter().map(|r| r.to_vec()).collect();
    Ok(PyArray2::from_vec2(py, &rows).expect("rectangular"))
}

/// (3,) (F1ddot, F2ddot, T) from flat derivatives (5, 3).
#[pyfunction]
fn extension_inverse<'py>(
    py: Python<'py>,
    params_: PyReadonlyArray1<'py, f64>,
    flat: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let f = flat_from_py("flat", &flat)?;
    let (s, c) = sin_cos(f[0][2]);
    Ok(flatness::extension_inverse(&params(&params_)?, &f, s, c)
        .as_slice()
        .to_vec()
        .into_pyarray(py))
}

/// (n, 4) open-loop (theta, F1, F2, T) for flat derivatives (n, 5, 3).
#[pyfunction]
fn feedforward<'py>(
    py: Python<'py>,
    params_: PyReadonlyArray1<'py, f64>,
    derivs: PyReadonlyArray3<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let p = params(&params_)?;
    let sh = derivs.shape();
    if sh[1] != ORDER + 1 || sh[2] != 3 {
        return Err(PyValueError::new_err(format!(
            "derivs: expected shape (n, 5, 3), got {sh:?}"
        )));
    }
    let v = derivs.as_array();
    let rows: Vec<Vec<f64>> = (0..sh[0])
        .map(|n| {
            let mut f = [[0.0; 3]; ORDER + 1];
            for (k, row) in f.iter_mut().enumerate() {
                for (i, x) in row.iter_mut().enumerate() {
                    *x = v[[n, k, i]];
                }
            }
            flatness::feedforward(&p, &f).to_vec()
        })
        .collect();
    if rows.is_empty() {
        return Ok(PyArray2::zeros(py, [0, 4], false));
    }
    Ok(PyArray2::from_vec2(py, &rows).expect("rectangular"))
}

/// (n, 5, 3) plan evaluation at times t (n,).
#[pyfunction]
fn trajectory_eval<'py>(
    py: Python<'py>,
    breaks: PyReadonlyArray1<'py, f64>,
    coeffs: PyReadonlyArray3<'py, f64>,
    start: PyReadonlyArray1<'py, f64>,
    goal: PyReadonlyArray1<'py, f64>,
    t: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let tr = trajectory(&breaks, &coeffs, &start, &goal)?;
    let tv = t.as_array();
    let mut out = Vec::with_capacity(tv.len() * 15);
    for &ti in tv.iter() {
        for row in tr.eval(ti) {
            out.extend_from_slice(&row);
        }
    }
    out.into_pyarray(py).reshape([tv.len(), ORDER + 1, 3])
}

type Arr1<'py> = Bound<'py, PyArray1<f64>>;

/// Evaluate `$body` with `$c` bound to the concrete controller inside a [`Law`].
macro_rules! with_law {
    ($law:expr, $c:ident => $body:expr) => {
        match $law {
            Law::Pbc($c) => $body,
            Law::Flat($c) => $body,
            Law::Py($c) => $body,
        }
    };
}

enum Law {
    Pbc(Passivity),
    Flat(Flatness),
    Py(PyLaw),
}

/// A controller built once from plain numbers, then used for stepping, simulating and batches.
#[pyclass(frozen, module = "ppr_rs._core")]
struct CoreController {
    law: Law,
}

fn state_from<S: LoopState>(z: &[f64]) -> PyResult<S> {
    if z.len() != S::DIM {
        return Err(PyValueError::new_err(format!(
            "z: expected {} values, got {}",
            S::DIM,
            z.len()
        )));
    }
    let v = |o: usize| Vector4::new(z[o], z[o + 1], z[o + 2], z[o + 3]);
    let ext = if S::DIM == 12 { v(8) } else { Vector4::zeros() };
    Ok(S::from_parts(&v(0), &v(4), &ext))
}

fn disturbance(d: Option<PyReadonlyArray1<'_, f64>>) -> PyResult<Disturbance> {
    match d {
        None => Ok(Disturbance::none()),
        Some(a) => {
            let s = a
                .as_slice()
                .map_err(|_| PyValueError::new_err("disturbance: must be contiguous"))?;
            Ok(Disturbance::from_slice(s).map_err(ve)?)
        }
    }
}

fn record_dict<'py>(
    py: Python<'py>,
    rec: Recorder,
    outcome: Outcome,
    has_ext: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let n = rec.len();
    let d = PyDict::new(py);
    debug_assert_eq!(rec.q.len(), 4 * n);
    d.set_item("t", buffer::vector(py, rec.t)?)?;
    d.set_item("q", buffer::matrix(py, rec.q, 4)?)?;
    d.set_item("qdot", buffer::matrix(py, rec.qd, 4)?)?;
    d.set_item("u", buffer::matrix(py, rec.u, 3)?)?;
    d.set_item("q_ref", buffer::matrix(py, rec.q_ref, 4)?)?;
    if has_ext {
        d.set_item("extension", buffer::matrix(py, rec.ext, 4)?)?;
    } else {
        d.set_item("extension", py.None())?;
    }
    match outcome {
        Outcome::Completed => {
            d.set_item("status", "ok")?;
            d.set_item("t_diverged", py.None())?;
        }
        Outcome::Diverged { step, t } => {
            d.set_item("status", "diverged")?;
            d.set_item("t_diverged", t)?;
            d.set_item("step_diverged", step)?;
        }
        Outcome::Cancelled { .. } => {
            return Err(PyKeyboardInterrupt::new_err("the run was cancelled"));
        }
    }
    Ok(d)
}

/// The plant, initial state, disturbance and options of one run, validated.
fn run_inputs(
    plant: &PyReadonlyArray1<'_, f64>,
    x0: &PyReadonlyArray1<'_, f64>,
    dt: f64,
    n_steps: u64,
    state_bound: f64,
    disturbance: Option<PyReadonlyArray1<'_, f64>>,
) -> PyResult<(Params, [f64; 8], Disturbance, Options)> {
    let plant = params(plant)?;
    let x0 = fixed::<8>("x0", x0)?;
    if x0.iter().any(|v| !v.is_finite()) {
        return Err(PyValueError::new_err("x0: must be finite"));
    }
    let dist = self::disturbance(disturbance)?;
    let opts = Options::new(dt, n_steps, state_bound).map_err(ve)?;
    Ok((plant, x0, dist, opts))
}

/// One RK4 step of the closed loop from the flat state `zs`.
fn step_once<C: Controller>(
    c: &C,
    plant: &Params,
    dist: &Disturbance,
    t: f64,
    zs: &[f64],
    dt: f64,
) -> PyResult<Vec<f64>> {
    let mut f = |t: f64, z: &C::State| closed_loop(c, plant, dist, t, z).0;
    let z: C::State = state_from(zs)?;
    Ok(rk4_step(&mut f, t, &z, dt).as_slice().to_vec())
}

#[allow(clippy::too_many_arguments)]
fn simulate_with<C: Controller>(
    py: Python<'_>,
    ctrl: &C,
    plant: &Params,
    dist: &Disturbance,
    x0: &[f64; 8],
    opts: &Options,
    every: u64,
    has_ext: bool,
) -> PyResult<(Recorder, Outcome)> {
    let mut rec = Recorder::new(opts, every, has_ext).map_err(ve)?;
    let out = on_this_thread(py, opts, |opts| {
        Ok(sim::run(ctrl, plant, dist, x0, opts, &mut rec))
    })?;
    Ok((rec, out))
}

/// Run `work` (one trajectory, or a batch on one thread) on the calling thread with the GIL
/// released, looking for signals from inside the runs: the core calls [`sim::Options::poll`]
/// every 1024 steps, which takes the GIL back to check for signals once
/// [`workers::POLL_INTERVAL`] has passed since the last look. On Ctrl-C the run stops within
/// 1024 steps (and every later run of the batch at its first step) and the `KeyboardInterrupt`
/// is returned. The work thus starts at once, on a core that is already running, with no
/// hand-off to a pool worker and back (which cost 0.1-0.3 ms a call, and a worker's idle core
/// is slower to start).
fn on_this_thread<T: Send>(
    py: Python<'_>,
    opts: &Options,
    work: impl FnOnce(&Options) -> crate::Result<T> + Send,
) -> PyResult<T> {
    let signal: Arc<Mutex<Option<PyErr>>> = Arc::new(Mutex::new(None));
    let mut opts = opts.clone();
    let last = Mutex::new(std::time::Instant::now());
    let seen = Arc::clone(&signal);
    opts.poll = Some(sim::Poll(Arc::new(move || {
        // Once interrupted, every later look says stop (a batch's remaining runs too).
        if seen
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .is_some()
        {
            return false;
        }
        {
            let mut last = last.lock().unwrap_or_else(PoisonError::into_inner);
            if last.elapsed() < workers::POLL_INTERVAL {
                return true;
            }
            *last = std::time::Instant::now();
        }
        Python::attach(|py| match py.check_signals() {
            Ok(()) => true,
            Err(e) => {
                *seen.lock().unwrap_or_else(PoisonError::into_inner) = Some(e);
                false
            }
        })
    })));
    let out = py.detach(|| work(&opts));
    let caught = signal.lock().unwrap_or_else(PoisonError::into_inner).take();
    if let Some(e) = caught {
        return Err(e);
    }
    out.map_err(ve)
}

/// Run `work` with the GIL released (it runs on the shared worker pool, see [`workers::map`])
/// while this thread looks for signals every 50 ms through the `poll` function it hands to
/// `work`: on Ctrl-C it raises the run's cancel flag (the core stops within 1024 steps), waits
/// for the workers and returns the `KeyboardInterrupt`, leaving the interpreter usable.
fn interruptible<T: Send>(
    py: Python<'_>,
    opts: &Options,
    work: impl FnOnce(&Options, &mut dyn FnMut() -> bool) -> crate::Result<T> + Send,
) -> PyResult<T> {
    let flag = Arc::new(AtomicBool::new(false));
    let mut opts = opts.clone();
    opts.cancel = Some(Arc::clone(&flag));
    let mut signal: Option<PyErr> = None;
    let out = py.detach(|| {
        let mut poll = || {
            Python::attach(|py| match py.check_signals() {
                Ok(()) => true,
                Err(e) => {
                    flag.store(true, Ordering::Relaxed);
                    signal = Some(e);
                    false
                }
            })
        };
        work(&opts, &mut poll)
    });
    if let Some(e) = signal {
        return Err(e);
    }
    out.map_err(ve)
}

/// Run a batch, `work(opts, threads, poll)`: on one thread on the calling thread
/// ([`on_this_thread`]: the runs look for signals themselves, no worker is waited on), on more
/// on the shared pool while this thread looks for signals ([`interruptible`]).
fn batch_call<T: Send>(
    py: Python<'_>,
    opts: &Options,
    threads: usize,
    work: impl FnOnce(&Options, usize, &mut dyn FnMut() -> bool) -> crate::Result<T> + Send,
) -> PyResult<T> {
    if threads == 1 {
        on_this_thread(py, opts, |opts| work(opts, 1, &mut || true))
    } else {
        interruptible(py, opts, |opts, poll| work(opts, threads, poll))
    }
}

/// `a` as a row-major `Vec`, copied fallibly.
fn copied(field: &'static str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<f64>> {
    let mut v = try_vec(field, a.len()).map_err(ve)?;
    v.extend(a.as_array().iter().copied());
    Ok(v)
}

/// Validate the arrays of a batch call into core samples and options.
fn batch_inputs(
    plants: &PyReadonlyArray2<'_, f64>,
    x0: &PyReadonlyArray2<'_, f64>,
    dt: f64,
    n_steps: u64,
    state_bound: f64,
    disturbance: Option<PyReadonlyArray2<'_, f64>>,
) -> PyResult<(Vec<batch::Sample>, Options)> {
    if plants.shape()[1] != 5 {
        return Err(PyValueError::new_err(format!(
            "plant: expected shape (n, 5), got {:?}",
            plants.shape()
        )));
    }
    if x0.shape()[1] != 8 || x0.shape()[0] != plants.shape()[0] {
        return Err(PyValueError::new_err(format!(
            "x0: expected shape ({}, 8), got {:?}",
            plants.shape()[0],
            x0.shape()
        )));
    }
    let pl = copied("plant", plants)?;
    let xs = copied("x0", x0)?;
    let ds = match disturbance {
        Some(d) => Some(copied("disturbance", &d)?),
        None => None,
    };
    let samples = batch::samples(&pl, &xs, ds.as_deref()).map_err(ve)?;
    let opts = Options::new(dt, n_steps, state_bound).map_err(ve)?;
    Ok((samples, opts))
}

/// Switch batch samples to the sampled-data loop with the hardware array `hw` (n, 17) and
/// `(steps_per_period, rate, delay, seed, first_sample)`.
fn sampling_inputs(
    samples: &mut [batch::Sample],
    hw: &PyReadonlyArray2<'_, f64>,
    (steps_per_period, rate, delay, seed, first): (u64, f64, u64, u64, u64),
) -> PyResult<()> {
    if hw.shape() != [samples.len(), sampled::HARDWARE_LEN] {
        return Err(PyValueError::new_err(format!(
            "hardware: expected shape ({}, {}), got {:?}",
            samples.len(),
            sampled::HARDWARE_LEN,
            hw.shape()
        )));
    }
    let v = copied("hardware", hw)?;
    batch::with_sampling(samples, &v, steps_per_period, rate, delay, seed, first).map_err(ve)
}

/// Per-sample gains `(n, 7 or 12)` and noise stream indices `(n,)` of a batch call.
struct PerSample<'py> {
    gains: Option<Bound<'py, PyAny>>,
    noise_index: Option<Bound<'py, PyAny>>,
}

/// The error for `a`, which is not the array `field` should be: a ValueError naming the shape
/// when it is a numpy array of the right type but the wrong number of dimensions, else a
/// TypeError.
fn not_array(field: &str, a: &Bound<'_, PyAny>, ndim: usize, want: &str) -> PyErr {
    if let Ok(arr) = a.cast::<numpy::PyUntypedArray>() {
        if arr.ndim() != ndim {
            return PyValueError::new_err(format!(
                "{field}: expected {want}, got shape {:?}",
                arr.shape()
            ));
        }
    }
    PyTypeError::new_err(format!("{field}: expected {want}"))
}

impl CoreController {
    /// Validate the arrays of a batch call (see [`batch_inputs`], [`sampling_inputs`]) and
    /// apply the per-sample gains and noise streams.
    #[allow(clippy::too_many_arguments)]
    fn batch_samples(
        &self,
        plants: &PyReadonlyArray2<'_, f64>,
        x0: &PyReadonlyArray2<'_, f64>,
        (dt, n_steps, state_bound): (f64, u64, f64),
        disturbance: Option<PyReadonlyArray2<'_, f64>>,
        hardware: Option<PyReadonlyArray2<'_, f64>>,
        smp: (u64, f64, u64, u64, u64),
        per: PerSample<'_>,
    ) -> PyResult<(Vec<batch::Sample>, Options)> {
        let (mut samples, opts) = batch_inputs(plants, x0, dt, n_steps, state_bound, disturbance)?;
        if let Some(hw) = hardware {
            sampling_inputs(&mut samples, &hw, smp)?;
        }
        let n = samples.len();
        if let Some(g) = per.gains {
            let g: PyReadonlyArray2<'_, f64> = g.extract().map_err(|_| {
                not_array("gains", &g, 2, "a 2-D float64 array, one row per sample")
            })?;
            if g.shape()[0] != n {
                return Err(PyValueError::new_err(format!(
                    "gains: expected one row per sample, shape ({n}, {}), got {:?}",
                    g.shape()[1],
                    g.shape()
                )));
            }
            let v = copied("gains", &g)?;
            let first = smp.4;
            with_law!(
                &self.law,
                c => batch::with_gains(c, &mut samples, &v, g.shape()[1], first)
            )
            .map_err(ve)?;
        }
        if let Some(ix) = per.noise_index {
            let ix: PyReadonlyArray1<'_, u64> = ix.extract().map_err(|_| {
                not_array(
                    "noise_index",
                    &ix,
                    1,
                    "a 1-D uint64 array, one index per sample",
                )
            })?;
            let mut v = try_vec("noise_index", ix.len()).map_err(ve)?;
            v.extend(ix.as_array().iter().copied());
            batch::with_noise_index(&mut samples, &v).map_err(ve)?;
        }
        Ok((samples, opts))
    }

    /// The first failure of a Python law during the last run, if any (taken).
    fn law_failure(&self) -> Option<PyErr> {
        match &self.law {
            Law::Py(l) => l.take_failure(),
            _ => None,
        }
    }

    /// Raise a Python law's failure with the partial record `d` attached as `.partial`.
    fn finish_record<'py>(
        &self,
        py: Python<'py>,
        d: Bound<'py, PyDict>,
    ) -> PyResult<Bound<'py, PyDict>> {
        match self.law_failure() {
            Some(err) => {
                err.value(py).setattr("partial", &d)?;
                Err(err)
            }
            None => Ok(d),
        }
    }
}

#[pymethods]
impl CoreController {
    /// The passivity-based controller (3.2).
    #[staticmethod]
    #[allow(clippy::too_many_arguments)]
    fn pbc(
        params_: PyReadonlyArray1<'_, f64>,
        breaks: PyReadonlyArray1<'_, f64>,
        coeffs: PyReadonlyArray3<'_, f64>,
        start: PyReadonlyArray1<'_, f64>,
        goal: PyReadonlyArray1<'_, f64>,
        lam: PyReadonlyArray1<'_, f64>,
        kv: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Self> {
        let law = Passivity::new(
            params(&params_)?,
            trajectory(&breaks, &coeffs, &start, &goal)?,
            fixed::<4>("lam", &lam)?,
            fixed::<3>("kv", &kv)?,
        )
        .map_err(ve)?;
        Ok(CoreController { law: Law::Pbc(law) })
    }

    /// The flatness controller (Proposition 4.1); `beta` is (3, 4).
    #[staticmethod]
    #[allow(clippy::too_many_arguments)]
    fn flatness(
        params_: PyReadonlyArray1<'_, f64>,
        breaks: PyReadonlyArray1<'_, f64>,
        coeffs: PyReadonlyArray3<'_, f64>,
        start: PyReadonlyArray1<'_, f64>,
        goal: PyReadonlyArray1<'_, f64>,
        beta: PyReadonlyArray2<'_, f64>,
        extension0: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Self> {
        if beta.shape() != [3, 4] {
            return Err(PyValueError::new_err(format!(
                "beta: expected shape (3, 4), got {:?}",
                beta.shape()
            )));
        }
        let b = beta.as_array();
        let mut rows = [[0.0; 4]; 3];
        for (i, r) in rows.iter_mut().enumerate() {
            for (j, x) in r.iter_mut().enumerate() {
                *x = b[[i, j]];
            }
        }
        let law = Flatness::new(
            params(&params_)?,
            trajectory(&breaks, &coeffs, &start, &goal)?,
            rows,
            fixed::<4>("extension0", &extension0)?,
        )
        .map_err(ve)?;
        Ok(CoreController {
            law: Law::Flat(law),
        })
    }

    /// A law written in Python, `law(t, q, qdot) -> (F1, F2, T)`, with the controller's model
    /// and an optional plan (for `q_ref`).
    #[staticmethod]
    #[pyo3(signature = (params_, law, breaks=None, coeffs=None, start=None, goal=None))]
    fn python(
        params_: PyReadonlyArray1<'_, f64>,
        law: Bound<'_, PyAny>,
        breaks: Option<PyReadonlyArray1<'_, f64>>,
        coeffs: Option<PyReadonlyArray3<'_, f64>>,
        start: Option<PyReadonlyArray1<'_, f64>>,
        goal: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Self> {
        if !law.is_callable() {
            return Err(pyo3::exceptions::PyTypeError::new_err(
                "law must be callable as law(t, q, qdot)",
            ));
        }
        let traj = match (breaks, coeffs, start, goal) {
            (Some(b), Some(c), Some(s), Some(g)) => Some(trajectory(&b, &c, &s, &g)?),
            (None, None, None, None) => None,
            _ => {
                return Err(PyValueError::new_err(
                    "traj: give breaks, coeffs, start and goal together",
                ))
            }
        };
        Ok(CoreController {
            law: Law::Py(PyLaw::new(law.unbind(), params(&params_)?, traj)),
        })
    }

    /// Closed-loop state size (8 for the PBC, 12 with the dynamic extension).
    #[getter]
    fn state_dim(&self) -> usize {
        match &self.law {
            Law::Pbc(_) | Law::Py(_) => 8,
            Law::Flat(_) => 12,
        }
    }

    /// The control law at `(t, z)`: `(u (3,), ext_dot (4,), q_ref (4,))`.
    fn control<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        z: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Arr1<'py>, Arr1<'py>, Arr1<'py>)> {
        let zs = z
            .as_slice()
            .map_err(|_| PyValueError::new_err("z: must be contiguous"))?;
        let ev = with_law!(&self.law, c => c.eval(t, &state_from(zs)?));
        Ok((
            ev.u.as_slice().to_vec().into_pyarray(py),
            ev.ext_dot.as_slice().to_vec().into_pyarray(py),
            ev.q_ref.as_slice().to_vec().into_pyarray(py),
        ))
    }

    /// PBC only: the full Q of (3.2) (4th component included) and s at `(t, q, qdot)`.
    fn pbc_full_law<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        q: PyReadonlyArray1<'py, f64>,
        qdot: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Arr1<'py>, Arr1<'py>)> {
        match &self.law {
            Law::Pbc(c) => {
                let (big_q, s, _) = c.full_law(t, &vec4("q", &q)?, &vec4("qdot", &qdot)?);
                Ok((
                    big_q.as_slice().to_vec().into_pyarray(py),
                    s.as_slice().to_vec().into_pyarray(py),
                ))
            }
            Law::Flat(_) | Law::Py(_) => Err(PyValueError::new_err(
                "pbc_full_law: not a passivity controller",
            )),
        }
    }

    /// One RK4 step of the closed loop with `plant` parameters.
    #[pyo3(signature = (plant, t, z, dt, disturbance=None))]
    fn rk4_step<'py>(
        &self,
        py: Python<'py>,
        plant: PyReadonlyArray1<'py, f64>,
        t: f64,
        z: PyReadonlyArray1<'py, f64>,
        dt: f64,
        disturbance: Option<PyReadonlyArray1<'py, f64>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let plant = params(&plant)?;
        let dist = self::disturbance(disturbance)?;
        let zs = z
            .as_slice()
            .map_err(|_| PyValueError::new_err("z: must be contiguous"))?;
        let out = with_law!(&self.law, c => step_once(c, &plant, &dist, t, zs, dt)?);
        Ok(out.into_pyarray(py))
    }

    /// Simulate from `x0` for `n_steps` of `dt`; returns a dict of arrays and the status.
    #[pyo3(signature = (plant, x0, dt, n_steps, record_every, state_bound, disturbance=None))]
    #[allow(clippy::too_many_arguments)]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        plant: PyReadonlyArray1<'py, f64>,
        x0: PyReadonlyArray1<'py, f64>,
        dt: f64,
        n_steps: u64,
        record_every: u64,
        state_bound: f64,
        disturbance: Option<PyReadonlyArray1<'py, f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (plant, x0, dist, opts) =
            run_inputs(&plant, &x0, dt, n_steps, state_bound, disturbance)?;
        let ext = self.state_dim() == 12;
        let (rec, out) = with_law!(
            &self.law,
            c => simulate_with(py, c, &plant, &dist, &x0, &opts, record_every, ext)?
        );
        let d = record_dict(py, rec, out, ext)?;
        self.finish_record(py, d)
    }

    /// Sampled-data simulation (see `docs/sampled_data.md`): the law every `steps_per_period`
    /// steps at `rate` [Hz], delayed by `delay` periods, with the hardware array
    /// `[noise_q (4), noise_qdot (4), resolution_q (4), difference (0/1), limit (3), tau]` and
    /// the noise stream of (`seed`, `sample`). Returns the dict of [`simulate`] plus `u_cmd`,
    /// `q_meas` and `qdot_meas`, and `records_finite`: true when every recorded value is
    /// finite (the loop keeps finite points, commands and extension states only; a non-finite
    /// measurement makes it false, the arrays then to be searched).
    #[pyo3(signature = (plant, x0, dt, n_steps, record_every, state_bound, steps_per_period, rate, delay, hardware, seed, sample=0, disturbance=None))]
    #[allow(clippy::too_many_arguments)]
    fn simulate_sampled<'py>(
        &self,
        py: Python<'py>,
        plant: PyReadonlyArray1<'py, f64>,
        x0: PyReadonlyArray1<'py, f64>,
        dt: f64,
        n_steps: u64,
        record_every: u64,
        state_bound: f64,
        steps_per_period: u64,
        rate: f64,
        delay: u64,
        hardware: PyReadonlyArray1<'py, f64>,
        seed: u64,
        sample: u64,
        disturbance: Option<PyReadonlyArray1<'py, f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (plant, x0, dist, opts) =
            run_inputs(&plant, &x0, dt, n_steps, state_bound, disturbance)?;
        let hw = fixed::<{ sampled::HARDWARE_LEN }>("hardware", &hardware)?;
        let smp =
            sampled::Sampling::from_slice(steps_per_period, rate, delay, &hw, seed).map_err(ve)?;
        let ext = self.state_dim() == 12;
        let mut rec = sampled::IoRecorder::new(&opts, record_every, ext).map_err(ve)?;
        let out = on_this_thread(py, &opts, |opts| {
            with_law!(
                &self.law,
                c => sampled::run_sampled(c, &plant, &dist, &x0, opts, &smp, sample, &mut rec)
            )
        })?;
        let records_finite = rec.io_finite();
        let (u_cmd, q_meas, qd_meas) = rec.take_io();
        let d = record_dict(py, rec.rec, out, ext)?;
        d.set_item("records_finite", records_finite)?;
        d.set_item("u_cmd", buffer::matrix(py, u_cmd, 3)?)?;
        d.set_item("q_meas", buffer::matrix(py, q_meas, 4)?)?;
        d.set_item("qdot_meas", buffer::matrix(py, qd_meas, 4)?)?;
        self.finish_record(py, d)
    }

    /// Metrics of many runs, (n, 9): rms_error, max_error, final_error, effort_l2, effort_peak,
    /// max_deflection, diverged (0/1), t_diverged, t_settle_theta2 (band `settle_band` [rad]).
    /// `plants` (n, 5), `x0` (n, 8), `disturbance` (n, 18) or None.
    /// `kernel` is `"lanes"` (the faster SIMD kernel for the law and the mode on this CPU, the
    /// default: eight samples per group with AVX-512F; with AVX2 only, eight for the flatness
    /// law and for sampled-data mode, four for the PBC's continuous loop), `"lanes8"`,
    /// `"lanes4"` or `"scalar"`; all give bitwise-identical results (`"lanes8"` runs on any
    /// CPU, compiled for the widest instruction set it has).
    ///
    /// Sampled-data mode when `hardware` (n, 17) is given (see `simulate_sampled`): sample `i`
    /// runs with row `i` of `hardware`, `steps_per_period`, `rate`, `delay` and the noise stream
    /// of (`seed`, `first_sample + i`), or of (`seed`, `noise_index[i]`) when `noise_index`
    /// (n,) uint64 is given; both kernels run it, with bitwise-identical results.
    ///
    /// `gains` (n, 7) for the passivity-based law (`lam`, `kv`) or (n, 12) for the flatness
    /// law (`beta` row-major), the `gains()` layout: sample `i` runs with row `i` (checked as
    /// the constructor checks its gains), bitwise as a controller built with it.
    #[pyo3(signature = (plants, x0, dt, n_steps, state_bound, threads, disturbance=None, kernel="lanes", hardware=None, steps_per_period=1, rate=1.0, delay=0, seed=0, first_sample=0, gains=None, noise_index=None, settle_band=0.01))]
    #[allow(clippy::too_many_arguments)]
    fn batch<'py>(
        &self,
        py: Python<'py>,
        plants: PyReadonlyArray2<'py, f64>,
        x0: PyReadonlyArray2<'py, f64>,
        dt: f64,
        n_steps: u64,
        state_bound: f64,
        threads: usize,
        disturbance: Option<PyReadonlyArray2<'py, f64>>,
        kernel: &str,
        hardware: Option<PyReadonlyArray2<'py, f64>>,
        steps_per_period: u64,
        rate: f64,
        delay: u64,
        seed: u64,
        first_sample: u64,
        gains: Option<Bound<'py, PyAny>>,
        noise_index: Option<Bound<'py, PyAny>>,
        settle_band: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let kernel = match kernel {
            "lanes" => batch::Kernel::Lanes,
            "lanes4" => batch::Kernel::Lanes4,
            "lanes8" => batch::Kernel::Lanes8,
            "scalar" => batch::Kernel::Scalar,
            other => {
                return Err(PyValueError::new_err(format!(
                    "kernel: expected \"lanes\", \"lanes8\", \"lanes4\" or \"scalar\", \
                     got {other:?}"
                )))
            }
        };
        let (samples, opts) = self.batch_samples(
            &plants,
            &x0,
            (dt, n_steps, state_bound),
            disturbance,
            hardware,
            (steps_per_period, rate, delay, seed, first_sample),
            PerSample { gains, noise_index },
        )?;
        let opts = opts.with_settle_band(settle_band).map_err(ve)?;
        let metrics = batch_call(py, &opts, threads, |opts, threads, poll| {
            with_law!(
                &self.law,
                c => batch::run_batch_polled(c, &samples, opts, threads, kernel, poll)
            )
        })?;
        if let Some(err) = self.law_failure() {
            return Err(err);
        }
        metrics_array(py, &metrics)
    }

    /// Metrics (n, 9) plus every `record_every`-th point of each trajectory:
    /// `(metrics, t (n_rec,), q (n, n_rec, 4), qdot (n, n_rec, 4), u (n, n_rec, 3),
    /// q_ref (n_rec, 4))`; entries after a sample diverged are NaN.
    /// Sampled-data mode with `hardware` as in [`batch`] (`u` is then the input the plant
    /// receives, after delay, limit and lag); `gains` and `noise_index` as in [`batch`].
    #[pyo3(signature = (plants, x0, dt, n_steps, state_bound, threads, record_every, disturbance=None, hardware=None, steps_per_period=1, rate=1.0, delay=0, seed=0, first_sample=0, gains=None, noise_index=None, settle_band=0.01))]
    #[allow(clippy::too_many_arguments)]
    fn batch_record<'py>(
        &self,
        py: Python<'py>,
        plants: PyReadonlyArray2<'py, f64>,
        x0: PyReadonlyArray2<'py, f64>,
        dt: f64,
        n_steps: u64,
        state_bound: f64,
        threads: usize,
        record_every: u64,
        disturbance: Option<PyReadonlyArray2<'py, f64>>,
        hardware: Option<PyReadonlyArray2<'py, f64>>,
        steps_per_period: u64,
        rate: f64,
        delay: u64,
        seed: u64,
        first_sample: u64,
        gains: Option<Bound<'py, PyAny>>,
        noise_index: Option<Bound<'py, PyAny>>,
        settle_band: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (samples, opts) = self.batch_samples(
            &plants,
            &x0,
            (dt, n_steps, state_bound),
            disturbance,
            hardware,
            (steps_per_period, rate, delay, seed, first_sample),
            PerSample { gains, noise_index },
        )?;
        let opts = opts.with_settle_band(settle_band).map_err(ve)?;
        let (metrics, rec) = batch_call(py, &opts, threads, |opts, threads, poll| {
            with_law!(
                &self.law,
                c => batch::run_batch_record_polled(c, &samples, opts, threads, record_every, poll)
            )
        })?;
        let n = metrics.len();
        let n_rec = rec.n_rec;
        let mut t = try_vec("t", n_rec).map_err(ve)?;
        t.extend((0..n_rec).map(|r| r as f64 * dt * record_every as f64));
        let d = PyDict::new(py);
        d.set_item("metrics", metrics_array(py, &metrics)?)?;
        d.set_item("t", t.into_pyarray(py))?;
        d.set_item("q", rec.q.into_pyarray(py).reshape([n, n_rec, 4])?)?;
        d.set_item("qdot", rec.qd.into_pyarray(py).reshape([n, n_rec, 4])?)?;
        d.set_item("u", rec.u.into_pyarray(py).reshape([n, n_rec, 3])?)?;
        d.set_item("q_ref", rec.q_ref.into_pyarray(py).reshape([n_rec, 4])?)?;
        Ok(d)
    }
}

/// Metrics as an (n, 9) array, allocated fallibly.
fn metrics_array<'py>(
    py: Python<'py>,
    metrics: &[sim::Metrics],
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = metrics.len();
    let mut flat = try_vec("metrics", n * sim::Metrics::COUNT).map_err(ve)?;
    for m in metrics {
        flat.extend_from_slice(&m.to_array());
    }
    flat.into_pyarray(py).reshape([n, sim::Metrics::COUNT])
}

/// Threads of the shared worker pool (0 before the first run): it has as many as the largest
/// `threads` asked so far, at least the machine's parallelism.
#[pyfunction]
fn pool_threads() -> usize {
    workers::pool_size()
}

/// Bytes of freed record buffers kept for the next recorded runs to write into (at most
/// 64 MiB).
#[pyfunction]
fn record_pool_bytes() -> usize {
    crate::pool::pooled_bytes()
}

/// Free the record buffers kept for reuse; returns the bytes freed.
#[pyfunction]
fn release_record_buffers() -> usize {
    crate::pool::release()
}

/// The compiled core of ppr_rs.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(mass_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(coriolis, m)?)?;
    m.add_function(wrap_pyfunction!(stiffness_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(forward_dynamics, m)?)?;
    m.add_function(wrap_pyfunction!(energy, m)?)?;
    m.add_function(wrap_pyfunction!(theta_d, m)?)?;
    m.add_function(wrap_pyfunction!(flat_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(extension_inverse, m)?)?;
    m.add_function(wrap_pyfunction!(feedforward, m)?)?;
    m.add_function(wrap_pyfunction!(trajectory_eval, m)?)?;
    m.add_function(wrap_pyfunction!(pool_threads, m)?)?;
    m.add_function(wrap_pyfunction!(record_pool_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(release_record_buffers, m)?)?;
    m.add_class::<CoreController>()?;
    m.add("MAX_THREADS", workers::MAX_THREADS)?;
    m.add("MAX_STEPS", sim::MAX_STEPS)?;
    m.add("MAX_RECORDS", sim::MAX_RECORDS)?;
    Ok(())
}
