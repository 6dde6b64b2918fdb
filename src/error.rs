//! The library's one error type.
//!
//! Every error a user can cause by what they feed in names the file, the line
//! and the field, so that `maght` can print it and exit with code 2 without
//! the user having to guess what went wrong.

use std::path::PathBuf;

/// Everything that can go wrong in the library.
#[derive(Debug, thiserror::Error)]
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
    #[error("invalid parameter: {0}")]
    Param(String),
    /// The GPU backend could not be used or failed.
    #[error("gpu: {0}")]
    Gpu(String),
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

    /// Whether the error comes from what the user fed in (exit code 2) rather
    /// than from the machine (GPU failure).
    pub fn is_input_error(&self) -> bool {
        !matches!(self, Error::Gpu(_))
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
