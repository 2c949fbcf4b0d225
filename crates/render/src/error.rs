//! One error type for every way a scene or a render can fail. Its `Display` is a single line that
//! names the file and, where known, the line.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in which file something went wrong.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Location {
    /// The file, if known.
    pub file: Option<PathBuf>,
    /// 1-based line number, if known.
    pub line: Option<u32>,
}

impl Location {
    /// A location in `file` at `line`.
    pub fn new(file: impl Into<PathBuf>, line: Option<u32>) -> Self {
        Location { file: Some(file.into()), line }
    }
    /// A location in `file` with no line.
    pub fn file(file: &Path) -> Self {
        Location { file: Some(file.to_path_buf()), line: None }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.file, self.line) {
            (Some(p), Some(l)) => write!(f, "{}:{}: ", p.display(), l),
            (Some(p), None) => write!(f, "{}: ", p.display()),
            (None, Some(l)) => write!(f, "line {}: ", l),
            (None, None) => Ok(()),
        }
    }
}

/// A renderer error: a message and where it arose.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Error {
    /// Where, if known.
    pub location: Location,
    /// What went wrong, one line.
    pub message: String,
}

impl Error {
    /// An error with no location.
    pub fn msg(message: impl Into<String>) -> Self {
        Error { location: Location::default(), message: message.into() }
    }
    /// An error at `location`.
    pub fn at(location: Location, message: impl Into<String>) -> Self {
        Error { location, message: message.into() }
    }
    /// An error about `file` (no line).
    pub fn in_file(file: &Path, message: impl Into<String>) -> Self {
        Error { location: Location::file(file), message: message.into() }
    }
    /// Fill in the file if this error has none yet.
    pub fn with_file(mut self, file: &Path) -> Self {
        if self.location.file.is_none() {
            self.location.file = Some(file.to_path_buf());
        }
        self
    }
    /// Fill in the line if this error has none yet.
    pub fn with_line(mut self, line: u32) -> Self {
        if self.location.line.is_none() {
            self.location.line = Some(line);
        }
        self
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Keep it on one line whatever the message holds.
        let msg = self.message.replace('\n', " ");
        write!(f, "{}{}", self.location, msg)
    }
}

impl std::error::Error for Error {}

/// Result with the renderer's error.
pub type Result<T> = std::result::Result<T, Error>;
