#![no_main]

//! Any text as a config file (Config::parse).
//! What it exercises is defined once, in `fisheye_depth::fuzzing::config_toml`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fisheye_depth::fuzzing::config_toml(data));
