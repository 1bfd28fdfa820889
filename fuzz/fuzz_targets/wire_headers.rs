#![no_main]

//! Frame, depth, cloud and calibration headers built field by field, validated against a payload length.
//! What it exercises is defined once, in `fisheye_depth::fuzzing::wire_headers`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fisheye_depth::fuzzing::wire_headers(data));
