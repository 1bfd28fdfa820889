//! The project's own TOML config: its `[[camera]]` sections are the rig.

use std::path::Path;

use super::{CalibrationError, RigCamera};
use crate::config::Config;

pub(crate) fn read(path: &Path, text: &str) -> Result<Vec<RigCamera>, CalibrationError> {
    let config =
        Config::parse(text, path).map_err(|error| CalibrationError::Config(Box::new(error)))?;
    Ok(config.cameras)
}
