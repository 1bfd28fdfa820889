//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};

use fisheye_depth::calibration::RigCamera;
use fisheye_depth::config::Config;

/// The example configs whose cameras the camera-model tests cover.
pub const EXAMPLE_CONFIGS: [&str; 3] = [
    "configs/synthetic.toml",
    "configs/glasses.toml",
    "configs/tum-vi-512.toml",
];

/// A path relative to the repository root.
pub fn repo_path(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(relative)
}

/// Every camera of every example config, with the config it came from.
pub fn example_cameras() -> Vec<(&'static str, RigCamera)> {
    let mut cameras = Vec::new();
    for config_path in EXAMPLE_CONFIGS {
        let config = Config::load(&repo_path(config_path))
            .unwrap_or_else(|error| panic!("{config_path}: {error}"));
        cameras.extend(
            config
                .cameras
                .into_iter()
                .map(|camera| (config_path, camera)),
        );
    }
    cameras
}
