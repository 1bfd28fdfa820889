#![no_main]

//! Any bytes as a .npy file; what decodes must round-trip.
//! What it exercises is defined once, in `fisheye_depth::fuzzing::npy`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fisheye_depth::fuzzing::npy(data));
