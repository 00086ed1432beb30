//! Fuzz the Zarr reader through `tricast::volume::load`: the first byte picks Zarr v2 (`.zarray`)
//! or v3 (`zarr.json`); the bytes up to the first NUL are that metadata, the rest the payload of
//! chunk (0, 0, 0) (`0.0.0`, `0/0/0` and `c/0/0/0`, whatever the key encoding). Loads are checked
//! against a 64 MiB budget, as the commands check memory before allocating: a small store may
//! declare a large array of fill values.
#![no_main]

use libfuzzer_sys::fuzz_target;

mod common;
use std::path::PathBuf;
use std::sync::OnceLock;

fn store() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("tricast_fuzz_zarr_{}.zarr", std::process::id()));
        std::fs::create_dir_all(&d).expect("create fuzz store");
        d
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else { return };
    let (meta, chunk) = match rest.iter().position(|&b| b == 0) {
        Some(i) => (&rest[..i], &rest[i + 1..]),
        None => (rest, &[][..]),
    };
    let d = store();
    for f in [".zarray", "zarr.json", ".zattrs", ".zgroup"] {
        let _ = std::fs::remove_file(d.join(f));
    }
    let name = if which & 1 == 0 { ".zarray" } else { "zarr.json" };
    std::fs::write(d.join(name), meta).expect("write metadata");
    for key in ["0.0.0", "0/0/0", "c/0/0/0"] {
        let p = d.join(key);
        std::fs::create_dir_all(p.parent().expect("parent")).expect("chunk dir");
        std::fs::write(p, chunk).expect("write chunk");
    }
    let budget = |dims: [usize; 3], item: usize| {
        if dims.iter().product::<usize>().saturating_mul(item) > 64 << 20 {
            Err("over the fuzzing budget".to_string())
        } else {
            Ok(())
        }
    };
    common::expect_sane(tricast::volume::load_checked(d, budget));
});
