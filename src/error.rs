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
    #[error("{}: {}", path.display(), library_names(message))]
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
    #[error("invalid parameter: {}", library_names(.0))]
    InvalidParameter(String),
    /// The volume itself is unusable (empty, too large, samples not matching the sizes).
    #[error("invalid volume: {0}")]
    InvalidVolume(String),
    /// The run needs more memory than the machine has free: refused before allocating.
    #[error("the run needs about {} MiB of memory and {} MiB are available (free memory, or less where a cgroup or address-space limit leaves less); use a smaller volume or a larger machine", needed >> 20, available >> 20)]
    OutOfMemory { needed: u64, available: u64 },
    /// The requested backend cannot run here (no adapter, a build without it).
    #[error("backend unavailable: {0}")]
    BackendUnavailable(String),
    /// The GPU backend failed while running: never turned into a CPU result behind the caller's
    /// back, whatever the backend choice.
    #[error("GPU {0}")]
    Gpu(#[from] GpuError),
    /// The run's [`crate::cancel::Cancel`] switch was set: it stopped, writing nothing.
    #[error("the run was cancelled")]
    Cancelled,
}

/// How a GPU run failed. Messages name the adapter's limit or wgpu's words; they name no CLI flag
/// (the command-line tool adds its own hint).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum GpuError {
    /// wgpu rejected a shader, pipeline, binding or command: a bug in vicinity (or in the
    /// driver), not in the input.
    #[error("validation error: {0}")]
    Validation(String),
    /// The device could not allocate what the run needs.
    #[error("out of memory: {0}")]
    OutOfMemory(String),
    /// The device was lost or stopped answering.
    #[error("device lost: {0}")]
    Lost(String),
    /// The run needs more than this adapter allows (bindings, binding sizes, loop iterations).
    #[error("limit exceeded: {0}")]
    Limit(String),
    /// Any other error wgpu reported.
    #[error("error: {0}")]
    Other(String),
}

/// The choices a caller makes (a frame, a series, the direction count) that a `Format` or
/// `InvalidParameter` message can name: the message holds the setting's [`Setting::marker`];
/// `Display` writes the library's name for it and the command-line tool its flag
/// ([`Error::naming`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Setting {
    /// `io::ReadOptions::frame`.
    Frame,
    /// `io::ReadOptions::series`.
    Series,
    /// `Params::directions`.
    Directions,
    /// The layout of a headerless file (`io::raw::RawSpec`).
    RawLayout,
    /// The brick of a plan whose sums a run computes (`run::Part`).
    Part,
    /// The brick size of a plan (`run::Part::size`).
    Brick,
}

impl Setting {
    pub const ALL: [Setting; 6] = [
        Setting::Frame,
        Setting::Series,
        Setting::Directions,
        Setting::RawLayout,
        Setting::Part,
        Setting::Brick,
    ];

    /// What a message holds where it names this setting.
    pub fn marker(self) -> &'static str {
        match self {
            Setting::Frame => "{setting:frame}",
            Setting::Series => "{setting:series}",
            Setting::Directions => "{setting:directions}",
            Setting::RawLayout => "{setting:raw}",
            Setting::Part => "{setting:part}",
            Setting::Brick => "{setting:brick}",
        }
    }

    pub fn library_name(self) -> &'static str {
        match self {
            Setting::Frame => "ReadOptions.frame",
            Setting::Series => "ReadOptions.series",
            Setting::Directions => "Params.directions",
            Setting::RawLayout => "a RawSpec (io::raw::read)",
            Setting::Part => "run::Part",
            Setting::Brick => "run::Part.size",
        }
    }
}

/// `message` with every setting marker replaced by `name(setting)`.
fn named(message: &str, name: impl Fn(Setting) -> &'static str) -> String {
    Setting::ALL
        .iter()
        .fold(message.to_string(), |m, &s| m.replace(s.marker(), name(s)))
}

fn library_names(message: &str) -> String {
    named(message, Setting::library_name)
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

    /// A `Format` error about a file (or, without one, an `InvalidParameter`) whose `message`
    /// names `setting` by its marker wherever it holds [`SETTING`].
    pub(crate) fn setting(
        path: Option<&std::path::Path>,
        setting: Setting,
        message: String,
    ) -> Self {
        let message = message.replace(SETTING, setting.marker());
        match path {
            Some(path) => Error::format(path, message),
            None => Error::InvalidParameter(message),
        }
    }

    /// The message with each setting named by `name` (the CLI's flags) instead of the library's
    /// names; otherwise as `Display` writes it.
    pub fn naming(&self, name: impl Fn(Setting) -> &'static str + Copy) -> String {
        match self {
            Error::Format { path, message } => {
                format!("{}: {}", path.display(), named(message, name))
            }
            Error::InvalidParameter(m) => format!("invalid parameter: {}", named(m, name)),
            other => other.to_string(),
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

/// Where a message passed to `Error::setting` names its setting.
pub(crate) const SETTING: &str = "{setting}";

pub type Result<T, E = Error> = std::result::Result<T, E>;
