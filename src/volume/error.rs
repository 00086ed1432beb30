use std::path::{Path, PathBuf};

/// A problem with an input file: always names the file and says what is wrong, in one line
/// (control characters from the file — a newline in a quoted header value, in a file name it
/// names — are shown escaped, as `\n`).
#[derive(Debug, thiserror::Error)]
#[error("{}: {}", one_line(&path.display().to_string()), one_line(message))]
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

/// `s` with its control characters escaped (`\n`, `\t`, `\u{1b}`, …).
fn one_line(s: &str) -> String {
    if !s.chars().any(char::is_control) {
        return s.to_string();
    }
    s.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_stay_on_one_line() {
        // Found by the raw target's fuzzing: a byte order value with a newline in it.
        let e = VolumeError::new(
            Path::new("/tmp/a\nb.json"),
            "unknown byte order \"big\nlittle\" (use \"little\" or \"big\")",
        );
        assert_eq!(
            e.to_string(),
            "/tmp/a\\nb.json: unknown byte order \"big\\nlittle\" (use \"little\" or \"big\")"
        );
        assert_eq!(
            VolumeError::new(Path::new("x.nii"), "plain").to_string(),
            "x.nii: plain"
        );
    }
}
