//! The crate's error type: every variant names the file, field or value at fault.

use std::path::PathBuf;

/// Errors of the library; messages name the file, field, joint or value involved.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A file could be read but its content is wrong (the field or line is in `msg`).
    #[error("{path}: {msg}")]
    Parse { path: PathBuf, msg: String },
    /// A value given by the caller is out of range or inconsistent.
    #[error("invalid {what}: {msg}")]
    Invalid { what: String, msg: String },
    /// A pose the arm cannot reach within its joint limits.
    #[error("unreachable: {0}")]
    Unreachable(String),
    /// A motion or reply did not finish in time.
    #[error("timeout: {0}")]
    Timeout(String),
    /// A command that breaks a safety limit; it was not sent to the arm.
    #[error("refused: joint or axis {joint}: {msg}")]
    Limit { joint: String, msg: String },
    /// The hardware (or simulator) failed.
    #[error("hardware: {0}")]
    Hardware(String),
}

/// Result with the crate's error.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error tagged with its path.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    /// A content error tagged with its path.
    pub fn parse(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Parse {
            path: path.into(),
            msg: msg.into(),
        }
    }
    /// An invalid argument or value.
    pub fn invalid(what: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            msg: msg.into(),
        }
    }
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    f.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
    f.sync_all().map_err(|e| Error::io(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
