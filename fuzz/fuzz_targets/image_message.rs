#![no_main]

//! A ROS 2 CDR or foxglove.RawImage message (first byte picks), converted to gray in bounds.
//! What it exercises is defined once, in `fisheye_depth::fuzzing::image_message`.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fisheye_depth::fuzzing::image_message(data));
