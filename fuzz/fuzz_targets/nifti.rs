//! Fuzz the NIfTI-1 reader through `tricast::volume::load`: first byte even, the rest as a
//! `.nii`; odd, the rest gzip-compressed as a `.nii.gz` (so the mutations reach the header and
//! payload behind the gzip layer, and the layer's own checks run too).
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::io::Write;

mod common;

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    if selector % 2 == 0 {
        common::check(rest, "nii");
    } else {
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(rest).expect("gzip in memory");
        common::check(&gz.finish().expect("gzip in memory"), "nii.gz");
    }
});
