use std::path::{Path, PathBuf};

/// A problem with an input file: always names the file and says what is wrong, in one line.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct VolumeError {
    pub path: PathBuf,
    pub message: String,
}

impl VolumeError {
    pub fn new(path: &Path, message: impl Into<String>) -> Self {
        VolumeError {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}
