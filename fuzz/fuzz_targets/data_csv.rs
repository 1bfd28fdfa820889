#![no_main]

//! An ASL/EuRoC data.csv: every accepted row names a file.
//! What it exercises is defined once, in `fisheye_depth::fuzzing::data_csv`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fisheye_depth::fuzzing::data_csv(data));
