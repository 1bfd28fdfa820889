#![no_main]

//! A raw Y8 stream of a small frame size (first two bytes), replayed twice.
//! What it exercises is defined once, in `fisheye_depth::fuzzing::raw_stream`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fisheye_depth::fuzzing::raw_stream(data));
