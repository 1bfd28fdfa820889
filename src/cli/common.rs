//! What several commands share.

use std::path::Path;

use anyhow::Context;
use fisheye_depth::calibration::{self, CalibrationError, RigCamera};
use fisheye_depth::config::Config;

/// The cameras of a calibration file of any supported format, or of a config (which
/// `calibration` refuses by content: it never reads configs), with the format's name.
pub fn cameras_of(file: &Path) -> anyhow::Result<(Vec<RigCamera>, &'static str)> {
    match calibration::load(file) {
        Ok(rig) => Ok((rig.cameras, rig.format.name())),
        Err(CalibrationError::IsConfig { .. }) => {
            let config = Config::load(file).context("invalid config")?;
            Ok((config.cameras, "fisheye-depth config"))
        }
        Err(error) => Err(error.into()),
    }
}
