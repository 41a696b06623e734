//! A control law written in Python, `law(t, q, qdot) -> (F1, F2, T)`, run on the Rust plant.
//!
//! [`PyLaw`] is a [`Controller`] like the built-in laws, so the continuous loop (a call per RK4
//! stage), the sampled-data loop (a call per sampling instant) and the batch drive it unchanged.
//! The GIL is taken only around each call. The first failure (an exception in the law, or a
//! value that is not three finite numbers) is kept, the law answers NaN from then on so that
//! the run stops there, and the binding raises the kept exception with the partial result.

use std::sync::Mutex;

use nalgebra::{SVector, Vector4};
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::control::{desired_q_block, Controller, GAIN_LEN};
use crate::flatness::desired_q;
use crate::params::Params;
use crate::real::{Real, LANES};
use crate::trajectory::Trajectory;

/// A Python callable as a control law, with the controller's model and an optional plan (for
/// `q_ref` and the tracking metrics; zeros without one).
pub struct PyLaw {
    law: Py<PyAny>,
    params: Params,
    traj: Option<Trajectory>,
    failure: Mutex<Option<PyErr>>,
}

impl PyLaw {
    /// Wrap `law`.
    pub fn new(law: Py<PyAny>, params: Params, traj: Option<Trajectory>) -> Self {
        PyLaw {
            law,
            params,
            traj,
            failure: Mutex::new(None),
        }
    }

    /// The first failure of the law, if any (taken: a second call returns None).
    pub fn take_failure(&self) -> Option<PyErr> {
        self.failure
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .take()
    }

    fn failed(&self) -> bool {
        self.failure
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .is_some()
    }

    fn fail(&self, e: PyErr) {
        let mut slot = self
            .failure
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if slot.is_none() {
            *slot = Some(e);
        }
    }

    /// One call of the law; NaN inputs after a failure.
    fn call(&self, t: f64, q: [f64; 4], qd: [f64; 4]) -> [f64; 3] {
        const NAN3: [f64; 3] = [f64::NAN; 3];
        if self.failed() {
            return NAN3;
        }
        let got = Python::attach(|py| -> PyResult<[f64; 3]> {
            let qa = PyArray1::from_slice(py, &q);
            let qda = PyArray1::from_slice(py, &qd);
            let out = self.law.bind(py).call1((t, qa, qda))?;
            // A float64 array is read directly; anything else through the sequence protocol.
            let v: Vec<f64> = match out.extract::<PyReadonlyArray1<'_, f64>>() {
                Ok(a) => a.as_array().iter().copied().collect(),
                Err(_) => out.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "law must return 3 real numbers (F1, F2, T), got {}",
                        out.get_type()
                            .name()
                            .map(|n| n.to_string())
                            .unwrap_or_else(|_| "an unknown type".into())
                    ))
                })?,
            };
            let u: [f64; 3] = v.as_slice().try_into().map_err(|_| {
                PyValueError::new_err(format!(
                    "law must return 3 values (F1, F2, T), got {} at t = {t}",
                    v.len()
                ))
            })?;
            if !u.iter().all(|x| x.is_finite()) {
                return Err(PyValueError::new_err(format!(
                    "law returned a non-finite input {u:?} at t = {t}"
                )));
            }
            Ok(u)
        });
        match got {
            Ok(u) => u,
            Err(e) => {
                self.fail(e);
                NAN3
            }
        }
    }
}

impl Controller for PyLaw {
    type State = SVector<f64, 8>;
    /// The time and the plan's desired q there.
    type Ref = (f64, Vector4<f64>);

    fn params(&self) -> &Params {
        &self.params
    }

    fn initial(&self, x0: &[f64; 8]) -> Self::State {
        SVector::<f64, 8>::from_column_slice(x0)
    }

    fn reference(&self, t: f64) -> Self::Ref {
        let q_ref = match &self.traj {
            Some(tr) => desired_q(&self.params, &tr.eval(t))[0],
            None => Vector4::zeros(),
        };
        (t, q_ref)
    }

    /// The desired q four times at once ([`Controller::q_ref_block`]), paired with the times.
    fn reference_block(&self, ts: &[f64], out: &mut [Self::Ref]) {
        for (tc, oc) in ts.chunks(LANES).zip(out.chunks_mut(LANES)) {
            let mut q = [Vector4::zeros(); LANES];
            self.q_ref_block(tc, &mut q[..tc.len()]);
            for ((o, &t), q) in oc.iter_mut().zip(tc).zip(q) {
                *o = (t, q);
            }
        }
    }

    fn q_ref(r: &Self::Ref) -> Vector4<f64> {
        r.1
    }

    /// The desired q alone, four times at once where the plan is in motion (the law is given
    /// `t`, `q` and `qdot`, so the reference is the time and the desired q): bitwise
    /// [`Controller::reference`]'s.
    fn q_ref_block(&self, ts: &[f64], out: &mut [Vector4<f64>]) {
        match &self.traj {
            Some(tr) => {
                desired_q_block(tr, &self.params, ts, out, |t| self.reference(t).1);
            }
            None => out.iter_mut().for_each(|q| *q = Vector4::zeros()),
        }
    }

    fn check_gains(&self, _g: &[f64; GAIN_LEN]) -> crate::error::Result<()> {
        Err(crate::error::Error::invalid(
            "gains",
            "a control law written in Python has no gains to set per sample",
        ))
    }

    /// A Python law has no gains: `g` is ignored (and per-sample gains are refused by
    /// [`Controller::check_gains`]).
    fn law_with<T: Real>(
        &self,
        _g: &[T; GAIN_LEN],
        r: &Self::Ref,
        z: &[T; 12],
        _s: T,
        _c: T,
    ) -> ([T; 3], [T; 4]) {
        let zero = T::splat(0.0);
        let mut u = [zero; 3];
        for lane in 0..T::WIDTH {
            let q = std::array::from_fn(|i| z[i].lane(lane));
            let qd = std::array::from_fn(|i| z[4 + i].lane(lane));
            let ui = self.call(r.0, q, qd);
            for (j, v) in ui.iter().enumerate() {
                u[j].set_lane(lane, *v);
            }
        }
        (u, [zero; 4])
    }
}
