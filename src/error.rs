//! The one error type of the library. Every message names the offending file, value or position,
//! so the command-line tool can print it as a single line.

use std::path::PathBuf;

/// Everything that can go wrong reading a volume, checking parameters or computing a light volume.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file was read but its contents are malformed, inconsistent or unsupported.
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    /// A voxel holds NaN or an infinity; vicinity shading needs an order on every value.
    #[error("{}non-finite value {value} at voxel ({}, {}, {})", origin_prefix(origin), voxel[0], voxel[1], voxel[2])]
    NonFinite {
        /// The file the volume came from, when there is one.
        origin: Option<PathBuf>,
        voxel: [usize; 3],
        value: f64,
    },
    /// A parameter is out of its range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// The volume itself is unusable (empty, too large, samples not matching the sizes).
    #[error("invalid volume: {0}")]
    InvalidVolume(String),
    /// The requested backend cannot run here.
    #[error("backend unavailable: {0}")]
    BackendUnavailable(String),
}

fn origin_prefix(origin: &Option<PathBuf>) -> String {
    origin
        .as_ref()
        .map(|p| format!("{}: ", p.display()))
        .unwrap_or_default()
}

impl Error {
    pub(crate) fn format(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            message: message.into(),
        }
    }

    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// Attaches the file a volume was read from to an error that lacks it.
    pub fn with_origin(self, path: &std::path::Path) -> Self {
        match self {
            Error::NonFinite {
                origin: None,
                voxel,
                value,
            } => Error::NonFinite {
                origin: Some(path.to_path_buf()),
                voxel,
                value,
            },
            other => other,
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
