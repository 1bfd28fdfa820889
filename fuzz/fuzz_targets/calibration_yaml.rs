#![no_main]

//! Any text as a calibration file (YAML by content, JSON, project TOML).
//! What it exercises is defined once, in `fisheye_depth::fuzzing::calibration_yaml`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fisheye_depth::fuzzing::calibration_yaml(data));
