//! The one error type of the core.

use std::path::PathBuf;

/// Everything that can go wrong in the core, with a message a person can act on.
///
/// Every message names the argument (or file), the bad value and what would have been accepted.
/// The Python bindings map [`NbvError::InvalidArgument`], [`NbvError::LimitExceeded`] and
/// [`NbvError::Format`] to `applenbv.NbvError` (a `ValueError`) and [`NbvError::Io`] to `OSError`.
#[derive(Debug, thiserror::Error)]
pub enum NbvError {
    /// An argument has a value the function cannot work with.
    #[error("{name} {problem}")]
    InvalidArgument {
        /// The argument's name as the caller spells it (`voxel_size_m`, `points_in_world`).
        name: &'static str,
        /// What was wrong and what would have been accepted, e.g. `must be > 0, got -0.01`.
        problem: String,
    },
    /// The input is valid but would need more resources than the configured limit allows.
    #[error("{what} would need {needed}, more than the limit of {limit}; {hint}")]
    LimitExceeded {
        /// What would have grown (`the voxel map`).
        what: &'static str,
        /// How much it would have needed, with unit.
        needed: String,
        /// The limit in force, with unit.
        limit: String,
        /// How to raise the limit or shrink the input.
        hint: &'static str,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A file was read but its content is not what the format says.
    #[error("{path}: {problem}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What was wrong, with the byte offset or field where that helps.
        problem: String,
    },
}

impl NbvError {
    /// Shorthand for [`NbvError::InvalidArgument`].
    pub fn invalid(name: &'static str, problem: impl Into<String>) -> Self {
        Self::InvalidArgument {
            name,
            problem: problem.into(),
        }
    }
}

/// The core's result type.
pub type Result<T, E = NbvError> = std::result::Result<T, E>;

/// Checks that `value` is finite and strictly positive.
///
/// # Errors
/// [`NbvError::InvalidArgument`] naming `name` when `value` is NaN, infinite or `<= 0`.
pub fn check_positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(NbvError::invalid(
            name,
            format!("must be a finite number > 0, got {value}"),
        ))
    }
}

/// Checks that every coordinate of a 3-vector is finite.
///
/// # Errors
/// [`NbvError::InvalidArgument`] naming `name` when any coordinate is NaN or infinite.
pub fn check_finite3(name: &'static str, value: [f64; 3]) -> Result<[f64; 3]> {
    if value.iter().all(|v| v.is_finite()) {
        Ok(value)
    } else {
        Err(NbvError::invalid(
            name,
            format!("must have finite coordinates, got {value:?}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_argument_and_the_value() {
        let err = check_positive("voxel_size_m", -0.01).unwrap_err();
        assert_eq!(
            err.to_string(),
            "voxel_size_m must be a finite number > 0, got -0.01"
        );
        let err = check_finite3("sensor_origin_in_world", [0.0, f64::NAN, 1.0]).unwrap_err();
        assert!(err
            .to_string()
            .starts_with("sensor_origin_in_world must have finite"));
        assert!(check_positive("x", f64::NAN).is_err());
        assert!(check_positive("x", f64::INFINITY).is_err());
        assert_eq!(check_positive("x", 0.5).ok(), Some(0.5));
    }
}
