//! Fixture helpers shared by the volume reader tests (`readers/`) and others:
//! scratch directories, file writing, compression, and the one-line error check.
#![allow(dead_code)]

use flate2::write::GzEncoder;
use flate2::Compression;
use std::io::Write;
use std::path::{Path, PathBuf};
use tricast::volume::load;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fresh, empty scratch directory unique to this process, test file (`suite`) and test.
pub fn scratch(suite: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tricast_{suite}_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create scratch dir");
    d
}

pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).expect("write test file");
    p
}

pub fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = GzEncoder::new(Vec::new(), Compression::default());
    e.write_all(bytes).expect("gzip");
    e.finish().expect("gzip")
}

/// Expect an error whose message names `path` and is one line; returns the message.
#[track_caller]
pub fn expect_err(path: &Path, what: &str) -> String {
    match load(path) {
        Ok(v) => panic!(
            "{what}: expected an error for {}, got dims {:?}",
            path.display(),
            v.dims
        ),
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains(&path.display().to_string()),
                "{what}: message does not name the file: {msg}"
            );
            assert!(
                !msg.contains('\n'),
                "{what}: message is not one line: {msg}"
            );
            msg
        }
    }
}
