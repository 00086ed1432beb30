//! Fuzz the nrrd reader through `tricast::volume::load`.
#![no_main]

use libfuzzer_sys::fuzz_target;

mod common;

fuzz_target!(|data: &[u8]| {
    // The first byte picks attached or detached naming; the rest is the file.
    if let Some((&sel, rest)) = data.split_first() {
        common::check(rest, if sel & 1 == 0 { "nrrd" } else { "nhdr" });
    }
});
