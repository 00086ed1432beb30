//! Fuzz the store reader through `tricast::field::store::open`, `open_share` (the blocks of
//! one share of the bricks, for sort-last rendering) and `open_mask` (the mask and labels
//! alone, for another field kind): a small, sound store is written
//! once; each input replaces its group header (`zarr.json`: the bytes up to the first NUL) and the
//! first chunk of its block table (`field/slot/c/0/0/0`: the rest). Opens are checked against a
//! 64 MiB budget (`TRICAST_MEMORY_LIMIT_MB`), as a lying header may declare a huge grid. A panic,
//! an error of more than one line, or an opened field whose blocks disagree with its grid is a
//! finding.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;
use tricast::field::store;
use tricast::field::{Field, FieldKind};
use tricast::progress::NoProgress;
use tricast::volume::Mask;

fn base() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        std::env::set_var("TRICAST_MEMORY_LIMIT_MB", "64");
        let d = std::env::temp_dir().join(format!("tricast_fuzz_store_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("fuzz dir");
        let mask = Mask::from_fn([14, 12, 10], glam::DMat4::IDENTITY, |i, j, k| {
            (i as f64 - 6.5).powi(2) + (j as f64 - 5.5).powi(2) + (k as f64 - 4.5).powi(2) < 16.0
        });
        let field = Field::from_mask(&mask, FieldKind::default());
        let p = d.join("s.tricast");
        store::write(&p, &field, &mask, None, "fuzz", store::Overwrite::Never, &NoProgress)
            .expect("the base store");
        p
    })
}

fuzz_target!(|data: &[u8]| {
    let p = base();
    let (header, chunk) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    std::fs::write(p.join("zarr.json"), header).expect("write the header");
    std::fs::write(p.join("field/slot/c/0/0/0"), chunk).expect("write the chunk");
    match store::open(p, true, &NoProgress) {
        Ok(s) => {
            assert_eq!(s.field.values.dims(), s.field.dims);
            let m = s.mask.expect("asked for the mask");
            assert_eq!(m.inside.len(), m.dims.iter().product::<usize>());
        }
        Err(e) => {
            let m = e.to_string();
            assert!(!m.contains('\n'), "{m}");
        }
    }
    match store::open_share(p, 1, 2, &NoProgress) {
        Ok((s, share)) => {
            assert_eq!(s.field.values.dims(), s.field.dims);
            assert!(s.mask.is_none());
            let bd = tricast::field::share::brick_dims(&s.field);
            assert!((0..3).all(|a| share.lo[a] <= share.hi[a] && share.hi[a] <= bd[a]));
        }
        Err(e) => {
            let m = e.to_string();
            assert!(!m.contains('\n'), "{m}");
        }
    }
    match store::open_mask(p, &NoProgress) {
        Ok(s) => assert_eq!(s.mask.inside.len(), s.mask.dims.iter().product::<usize>()),
        Err(e) => {
            let m = e.to_string();
            assert!(!m.contains('\n'), "{m}");
        }
    }
});
