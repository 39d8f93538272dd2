//! The one error type of the library.
//!
//! Categories follow image-rs: what went wrong is in the variant, *where* it
//! went wrong (a file, a line, a field) is always in the message, so a user
//! who feeds thousands of archive files can tell which one was bad.

use std::path::{Path, PathBuf};

/// Every fallible function of the library returns this.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The operating system refused a read or a write.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file (or an in-memory buffer named by `path`) is not what it claims to be.
    #[error("{}{}: {message}", path.display(), location.as_deref().map(|l| format!(" ({l})")).unwrap_or_default())]
    Decode {
        path: PathBuf,
        /// "line 12", "EXIF DateTimeOriginal", "band 1", … when known.
        location: Option<String>,
        message: String,
    },
    /// A caller-supplied value is out of its allowed range.
    #[error("invalid {name}: {message}")]
    Parameter { name: String, message: String },
    /// Input that would need more memory or time than the configured limits allow.
    #[error("limit exceeded: {message}")]
    Limits { message: String },
    /// A valid request that the data cannot answer (no TLE near a time, no
    /// ray hits the Earth, …).
    #[error("{message}")]
    NoData { message: String },
    /// An error reported by GDAL.
    #[error("GDAL: {}: {message}", path.display())]
    Gdal { path: PathBuf, message: String },
    /// The learned models could not be loaded or run.
    #[error("model {}: {message}", path.display())]
    Model { path: PathBuf, message: String },
    /// The caller's progress callback asked to stop.
    #[error("cancelled: {message}")]
    Cancelled { message: String },
}

/// Library result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// A decoding error in `path` without a finer location.
    pub fn decode(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::Decode {
            path: path.as_ref().to_path_buf(),
            location: None,
            message: message.into(),
        }
    }

    /// A decoding error in `path` at `location` ("line 3", "EXIF FocalLength").
    pub fn decode_at(
        path: impl AsRef<Path>,
        location: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Error::Decode {
            path: path.as_ref().to_path_buf(),
            location: Some(location.into()),
            message: message.into(),
        }
    }

    /// A caller-supplied value `name` is invalid.
    pub fn param(name: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Parameter {
            name: name.into(),
            message: message.into(),
        }
    }

    /// The caller cancelled the operation (`message` says where).
    pub fn cancelled(message: impl Into<String>) -> Self {
        Error::Cancelled {
            message: message.into(),
        }
    }

    /// The data cannot answer a valid request.
    pub fn no_data(message: impl Into<String>) -> Self {
        Error::NoData {
            message: message.into(),
        }
    }
}
