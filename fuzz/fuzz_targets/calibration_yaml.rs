#![no_main]

//! Any bytes as a calibration file (sensor.yaml, camchain, OpenCV, ROS, Basalt): detection and
//! parsing return an error or a valid rig, never panic.

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz/sensor.yaml");
    if let Ok(format) = fisheye_depth::calibration::detect(path, text) {
        if let Ok(rig) = fisheye_depth::calibration::parse(path, text, format) {
            for camera in rig.cameras {
                assert!(camera.model.theta_max() > 0.0);
            }
        }
    }
});
