use std::path::{Path, PathBuf};

/// Why a scan could not be read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FormatError {
    /// The file or folder could not be read.
    #[error("{}: cannot read", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A header field or tag is missing, malformed or out of range.
    #[error("{}: field `{field}`: {reason}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// The header field or DICOM tag.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The file holds fewer bytes than its header promises.
    #[error("{}: truncated: {what} needs {expected} bytes, {actual} available", path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// What was being read.
        what: String,
        /// Bytes needed.
        expected: u64,
        /// Bytes present.
        actual: u64,
    },
    /// A valid file using a feature brickcast does not read.
    #[error("{}: unsupported {what}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is not supported.
        what: String,
    },
    /// Nothing in the input makes a volume.
    #[error("{}: no volume: {reason}", path.display())]
    NoVolume {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The slices of a series do not form a consistent volume.
    #[error("{}: inconsistent series: {reason}", path.display())]
    Inconsistent {
        /// The folder or first file.
        path: PathBuf,
        /// What does not agree.
        reason: String,
    },
    /// The header describes a volume the storage refuses (too large, zero dims, bad geometry).
    #[error("{}: not a usable volume", path.display())]
    Volume {
        /// The file.
        path: PathBuf,
        /// The volume error.
        source: brickcast_volume::VolumeError,
    },
}

impl FormatError {
    /// The error and its causes on one line, `: `-separated (which file, which field, and why), as the
    /// command line prints it with `{:#}`.
    pub fn chain(&self) -> String {
        error_chain(self)
    }

    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
    pub(crate) fn field(path: &Path, field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Field {
            path: path.to_path_buf(),
            field: field.into(),
            reason: reason.into(),
        }
    }
    pub(crate) fn volume(path: &Path, source: brickcast_volume::VolumeError) -> Self {
        Self::Volume {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Any error and its causes on one line, `error: cause: cause …`, as the command line prints them.
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        let t = c.to_string();
        // A wrapper whose message already ends with its source's (`"…: {0}"`) is not repeated.
        if !s.ends_with(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        src = c.source();
    }
    s
}
