//! Record arrays handed to NumPy without a copy, over buffers that go back to
//! [`crate::pool`] when NumPy frees the last array viewing them.

use numpy::ndarray::{ArrayView1, ArrayView2};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::pool;

/// The owner of one record buffer: the base object of the NumPy array that views it. Rust
/// never reads or writes `data` while the object lives (it is frozen), so the array's memory
/// is the array's alone; when Python frees the object, the buffer goes back to the pool.
#[pyclass(frozen, module = "ppr_rs._core")]
pub struct RecordBuffer {
    data: Vec<f64>,
}

impl Drop for RecordBuffer {
    fn drop(&mut self) {
        pool::give(std::mem::take(&mut self.data));
    }
}

/// `data` as a NumPy array of shape `(len,)`, viewing it in place.
pub fn vector<'py>(py: Python<'py>, data: Vec<f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let owner = Bound::new(py, RecordBuffer { data })?;
    let view = ArrayView1::from(&owner.get().data[..]);
    // SAFETY: `owner` becomes the array's base object, which keeps it alive as long as the
    // array; the buffer is never reallocated, read or written by Rust while it lives.
    Ok(unsafe { PyArray1::borrow_from_array(&view, owner.clone().into_any()) })
}

/// `data` (row-major) as a NumPy array of shape `(len / cols, cols)`, viewing it in place.
pub fn matrix<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows = data.len() / cols.max(1);
    let owner = Bound::new(py, RecordBuffer { data })?;
    let view = ArrayView2::from_shape((rows, cols), &owner.get().data[..rows * cols])
        .map_err(|e| PyValueError::new_err(format!("record of {cols} columns: {e}")))?;
    // SAFETY: as in `vector`.
    Ok(unsafe { PyArray2::borrow_from_array(&view, owner.clone().into_any()) })
}
