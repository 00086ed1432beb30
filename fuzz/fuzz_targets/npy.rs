//! Fuzz the npy reader through `tricast::volume::load`.
#![no_main]

use libfuzzer_sys::fuzz_target;

mod common;

fuzz_target!(|data: &[u8]| {
    common::check(data, "npy");
});
