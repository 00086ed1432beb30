//! Fuzz the raw reader's JSON sidecar through `tricast::volume::load`: the input is the `.json`,
//! which may name `d.raw`, the fixed 512-byte data file beside it.
#![no_main]

use libfuzzer_sys::fuzz_target;

mod common;

fuzz_target!(|data: &[u8]| {
    common::check(data, "json");
});
