//! Typed errors of the dataset crate. Every variant names the file (or argument) at fault.

use std::path::PathBuf;

/// Result alias for this crate.
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;

/// Everything that can go wrong reading or writing a phasebench dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// An operating-system I/O error on a specific file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory the operation was on.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },

    /// A JSON metadata file that does not parse or does not match its schema.
    #[error("{}: invalid JSON: {source}", path.display())]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// The underlying error.
        source: serde_json::Error,
    },

    /// A Parquet shard that cannot be read or written (truncated, not Parquet, bad schema...).
    #[error("{}: {message}", path.display())]
    Parquet {
        /// The shard.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },

    /// An MCAP episode log that cannot be read or written.
    #[error("{}: {message}", path.display())]
    Mcap {
        /// The episode log.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },

    /// An image that does not decode, or decodes at the wrong size.
    #[error("{location}: {message}")]
    Image {
        /// Where the image lives (file and row).
        location: String,
        /// What is wrong.
        message: String,
    },

    /// The dataset was written by a newer, incompatible format version.
    #[error(
        "{}: format_version {found} is not supported: this phasebench reads format {supported_major}.x; upgrade phasebench to read it",
        path.display()
    )]
    UnsupportedVersion {
        /// The `info.json` file.
        path: PathBuf,
        /// The version string found in the file.
        found: String,
        /// The major version this build supports.
        supported_major: u32,
    },

    /// A manifest (or other metadata) names a path that would escape the dataset directory.
    #[error("{}: unsafe path {entry:?} ({reason}); refusing to read or write outside the dataset", manifest.display())]
    UnsafePath {
        /// The file that holds the bad entry.
        manifest: PathBuf,
        /// The entry as written.
        entry: String,
        /// Why it is refused.
        reason: &'static str,
    },

    /// Refusing to write into an existing dataset.
    #[error("{}: already exists and is not empty; pass --force to overwrite it", path.display())]
    AlreadyExists {
        /// The output directory.
        path: PathBuf,
    },

    /// A caller handed the writer data that contradicts the dataset's declared layout.
    #[error("invalid {what}: {message}")]
    InvalidInput {
        /// Which argument or record.
        what: String,
        /// What is wrong with it.
        message: String,
    },

    /// The dataset does not have the split that was asked for.
    #[error("{}: no split named {split:?} (available: {available})", path.display())]
    NoSuchSplit {
        /// The dataset directory.
        path: PathBuf,
        /// The requested split.
        split: String,
        /// Comma-separated list of the splits it has.
        available: String,
    },
}

impl DatasetError {
    /// Wraps an I/O error with the path it happened on.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// Wraps a JSON error with the file it happened in.
    pub fn json(path: impl Into<PathBuf>, source: serde_json::Error) -> Self {
        Self::Json {
            path: path.into(),
            source,
        }
    }

    /// A Parquet error for `path`.
    pub fn parquet(path: impl Into<PathBuf>, message: impl std::fmt::Display) -> Self {
        Self::Parquet {
            path: path.into(),
            message: message.to_string(),
        }
    }

    /// An MCAP error for `path`.
    pub fn mcap(path: impl Into<PathBuf>, message: impl std::fmt::Display) -> Self {
        Self::Mcap {
            path: path.into(),
            message: message.to_string(),
        }
    }

    /// Invalid input handed to a writer.
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Self::InvalidInput {
            what: what.into(),
            message: message.into(),
        }
    }
}
