#![no_main]

//! Any bytes as a whole MCAP file, opened and replayed to its end.
//! What it exercises is defined once, in `fisheye_depth::fuzzing::mcap_file`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fisheye_depth::fuzzing::mcap_file(data));
