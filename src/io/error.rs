use std::fmt;
use std::path::{Path, PathBuf};

/// A problem with an input file: names the file, the record inside it and what was expected.
#[derive(Debug)]
pub struct FormatError {
    pub path: PathBuf,
    /// Line, camera, frame or person — whatever locates the problem inside the file.
    pub record: Option<String>,
    pub message: String,
}

impl FormatError {
    pub fn new(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        FormatError { path: path.as_ref().to_path_buf(), record: None, message: message.into() }
    }
    pub fn at(path: impl AsRef<Path>, record: impl Into<String>, message: impl Into<String>) -> Self {
        FormatError { path: path.as_ref().to_path_buf(), record: Some(record.into()), message: message.into() }
    }
    pub fn io(path: impl AsRef<Path>, e: std::io::Error) -> Self {
        FormatError::new(path, format!("cannot read: {e}"))
    }
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some(r) = &self.record {
            write!(f, ": {r}")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for FormatError {}

pub type Result<T> = std::result::Result<T, FormatError>;

/// Reads a whole text file, naming it on failure.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| FormatError::io(path, e))
}

/// A JSON file read into `T`, or None when there is no such file; malformed JSON is an error naming
/// the file and line.
pub fn read_json_if_exists<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Option<T>> {
    if !path.exists() {
        return Ok(None);
    }
    let text = read_text(path)?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| FormatError::at(path, format!("line {}", e.line()), e.to_string()))
}

/// 1-based line number of a byte offset.
pub fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].bytes().filter(|b| *b == b'\n').count() + 1
}
