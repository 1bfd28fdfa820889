//! A camera's `[camera.source]` section: its V4L2 device and how to read it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::ConfigError;
use crate::capture::v4l2::{
    DeviceSelector, FormatChoice, PixelFormat, V4l2Settings, BUFFER_COUNT_RANGE,
    DEFAULT_BUFFER_COUNT,
};

/// A `[camera.source]` section: the camera's V4L2 device (exactly one of `device`, `card`,
/// `bus-info`) and how to read it. The frame size is the camera's calibration size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct RawSource {
    /// A device node: `/dev/video2`, or a stable `/dev/v4l/by-id/...` link.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device: Option<PathBuf>,
    /// The card name `fisheye-depth devices` shows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub card: Option<String>,
    /// The bus `fisheye-depth devices` shows (e.g. `usb-0000:00:14.0-2`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bus_info: Option<String>,
    /// `auto` (GREY, then Y10, Y12, Y16, YUYV) or one of those (`Y8` = GREY).
    pub pixel_format: String,
    /// The driver's rate when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame_rate_hz: Option<f64>,
    /// Memory-mapped driver buffers.
    pub buffers: u32,
    /// Manual exposure (the device's exposure_absolute control); absent: left as the device has it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exposure_us: Option<f32>,
    /// Gain in the driver's units (gain or analogue_gain control); absent: left alone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain: Option<f32>,
}

impl Default for RawSource {
    fn default() -> Self {
        Self {
            device: None,
            card: None,
            bus_info: None,
            pixel_format: "auto".to_owned(),
            frame_rate_hz: None,
            buffers: DEFAULT_BUFFER_COUNT,
            exposure_us: None,
            gain: None,
        }
    }
}

pub(super) fn validate_source(
    raw: &RawSource,
    index: usize,
    path: &Path,
    base_dir: &Path,
) -> Result<V4l2Settings, ConfigError> {
    let field = format!("camera[{index}].source");
    let bad = super::field_error(path, field.as_str());
    let device = match (&raw.device, &raw.card, &raw.bus_info) {
        (Some(device), None, None) => DeviceSelector::Path(base_dir.join(device)),
        (None, Some(card), None) => DeviceSelector::Card(card.clone()),
        (None, None, Some(bus)) => DeviceSelector::BusInfo(bus.clone()),
        (None, None, None) => {
            return Err(ConfigError::MissingField {
                path: path.to_owned(),
                field: format!("{field}.device"),
                expected: "one of `device` (/dev/videoN), `card` or `bus-info`",
            })
        }
        _ => {
            return Err(ConfigError::BadField {
                path: path.to_owned(),
                field,
                expected: "only one of `device`, `card` and `bus-info`",
                found: "more than one".to_owned(),
            })
        }
    };
    let pixel_format = match raw.pixel_format.as_str() {
        "auto" => FormatChoice::Auto,
        name => FormatChoice::Only(PixelFormat::from_name(name).ok_or_else(|| {
            bad(
                "pixel-format",
                "`auto`, `GREY` (`Y8`), `Y10`, `Y12`, `Y16` or `YUYV`",
                format!("{name:?}"),
            )
        })?),
    };
    if let Some(rate) = raw.frame_rate_hz {
        if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
            return Err(bad(
                "frame-rate-hz",
                "a rate in 0..=1000 Hz",
                rate.to_string(),
            ));
        }
    }
    if !BUFFER_COUNT_RANGE.contains(&raw.buffers) {
        return Err(bad("buffers", "2..=32", raw.buffers.to_string()));
    }
    if let Some(exposure) = raw.exposure_us {
        if !(exposure.is_finite() && exposure > 0.0) {
            return Err(bad(
                "exposure-us",
                "a positive number of microseconds",
                exposure.to_string(),
            ));
        }
    }
    if let Some(gain) = raw.gain {
        if !(gain.is_finite() && gain >= 0.0) {
            return Err(bad("gain", "a non-negative number", gain.to_string()));
        }
    }
    let mut settings = V4l2Settings::new(device);
    settings.pixel_format = pixel_format;
    settings.frame_rate_hz = raw.frame_rate_hz;
    settings.buffer_count = raw.buffers;
    settings.exposure_us = raw.exposure_us;
    settings.gain = raw.gain;
    Ok(settings)
}
