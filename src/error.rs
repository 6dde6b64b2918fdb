//! The library's one error type.
//!
//! Every error a user can cause by what they feed in names the file, the line
//! and the field, so that `maght` can print it and exit with code 2 without
//! the user having to guess what went wrong. Parameters are named as the
//! library names them (`lambda`, `yaw_scale`); the command line turns those
//! names into its flags. Failures that are not the user's doing (a GPU that
//! fails, a broken invariant) are kept apart, so the command line can exit
//! with 1 for them instead of blaming the input.

use std::path::PathBuf;

/// Everything that can go wrong in the library.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// A line of an input file is malformed (bad number, NaN, missing column,
    /// wrong header, timestamps going backwards, ...).
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file concerned.
        path: PathBuf,
        /// 1-based line number in the file.
        line: u64,
        /// What is wrong with that line.
        message: String,
    },
    /// The input is well formed but cannot be used as a whole (an empty file,
    /// a recording too short for one window, no overlap between odometry and
    /// magnetometer timestamps, ...).
    #[error("{path}: {message}")]
    Input {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A parameter is out of its valid range.
    #[error("invalid parameter: {field} {reason}")]
    Param {
        /// The parameter, as the library names it (`lambda`, `yaw_scale`,
        /// `particles`): the field of the options struct it belongs to.
        field: String,
        /// What is wrong with its value ("must be a positive number, got -1").
        reason: String,
    },
    /// A map without a single (usable) node.
    #[error("the map has no nodes")]
    EmptyMap,
    /// A value could not be turned into JSON (an output the library writes).
    #[error("cannot write {what} as JSON: {source}")]
    Json {
        /// What was being written.
        what: String,
        /// What serde said.
        #[source]
        source: serde_json::Error,
    },
    /// The GPU backend could not be used or failed.
    #[error("gpu: {0}")]
    Gpu(String),
    /// A failure that is not the input's fault: a thread pool that cannot
    /// start, an index that cannot be built, a broken invariant.
    #[error("internal error: {0}")]
    Internal(String),
}

impl Error {
    /// An [`Error::Parse`] for `path` at 1-based `line`.
    pub fn parse(path: impl Into<PathBuf>, line: u64, message: impl Into<String>) -> Self {
        Error::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }

    /// An [`Error::Input`] for `path`.
    pub fn input(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Input {
            path: path.into(),
            message: message.into(),
        }
    }

    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// An [`Error::Param`] for the parameter `field`.
    pub fn param(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Param {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Whether the error comes from what the user fed in (files, flags:
    /// exit code 2) rather than from the machine or the library itself
    /// (GPU failures, internal errors, unwritable JSON: exit code 1).
    pub fn is_input_error(&self) -> bool {
        match self {
            Error::Io { .. }
            | Error::Parse { .. }
            | Error::Input { .. }
            | Error::Param { .. }
            | Error::EmptyMap => true,
            Error::Json { .. } | Error::Gpu(_) | Error::Internal(_) => false,
        }
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
