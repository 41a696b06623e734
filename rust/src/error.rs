//! One error type for the core; the Python bindings map each variant to a Python exception
//! (`ValueError`, `MemoryError`, `RuntimeError`, `KeyboardInterrupt`).

use std::fmt;

/// Everything the core can reject or fail at. Every variant names what it is about.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// An input value is out of its documented domain.
    InvalidArgument {
        /// Name of the argument or field (as in the Python API).
        field: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// An output buffer could not be allocated.
    OutOfMemory {
        /// What the buffer was for.
        field: &'static str,
        /// Bytes asked for (saturated at `usize::MAX`).
        bytes: usize,
    },
    /// The operating system refused to start a worker thread.
    Thread {
        /// The operating system's reason.
        message: String,
    },
    /// The run was stopped from outside (Ctrl-C) before it finished.
    Cancelled,
}

impl Error {
    /// Shorthand for [`Error::InvalidArgument`].
    pub fn invalid(field: &'static str, message: impl Into<String>) -> Self {
        Error::InvalidArgument {
            field,
            message: message.into(),
        }
    }

    /// The name of the offending field (`"threads"` for a refused thread, `""` when cancelled).
    pub fn field(&self) -> &'static str {
        match self {
            Error::InvalidArgument { field, .. } | Error::OutOfMemory { field, .. } => field,
            Error::Thread { .. } => "threads",
            Error::Cancelled => "",
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::InvalidArgument { field, message } => write!(f, "{field}: {message}"),
            Error::OutOfMemory { field, bytes } => write!(
                f,
                "{field}: could not allocate {:.3} GB for the output; record fewer points \
                 (raise record_every) or run fewer samples per call",
                *bytes as f64 / 1e9
            ),
            Error::Thread { message } => {
                write!(f, "threads: the system refused a worker thread ({message})")
            }
            Error::Cancelled => write!(f, "the run was cancelled"),
        }
    }
}

impl std::error::Error for Error {}

/// Result alias for the core.
pub type Result<T> = std::result::Result<T, Error>;

/// Check that `v` is finite and strictly positive.
pub fn positive(field: &'static str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::invalid(
            field,
            format!("must be finite and > 0, got {v}"),
        ))
    }
}

/// Check that every entry of `v` is finite.
pub fn all_finite(field: &'static str, v: &[f64]) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::invalid(field, "must be finite"))
    }
}

/// An empty vector with room for `len` values, or [`Error::OutOfMemory`] naming `field`
/// (never an abort).
pub fn try_vec<T>(field: &'static str, len: usize) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| Error::OutOfMemory {
        field,
        bytes: len.saturating_mul(std::mem::size_of::<T>()),
    })?;
    Ok(v)
}

/// `len` copies of `value`, allocated as [`try_vec`].
pub fn try_filled<T: Clone>(field: &'static str, len: usize, value: T) -> Result<Vec<T>> {
    let mut v = try_vec(field, len)?;
    v.resize(len, value);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_impossible_allocation_is_an_error() {
        let e = try_vec::<f64>("q", usize::MAX / 4).unwrap_err();
        assert_eq!(e.field(), "q");
        assert!(matches!(e, Error::OutOfMemory { .. }));
        assert!(e.to_string().starts_with("q: could not allocate"));
        assert_eq!(try_filled("q", 3, 1.5).unwrap(), vec![1.5; 3]);
    }
}
