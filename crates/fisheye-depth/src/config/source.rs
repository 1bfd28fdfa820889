//! A camera's `[camera.source]` section: its V4L2 device and how to read it, or a recording to
//! replay as this camera (a stereo recording is two cameras naming the same file).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::ConfigError;
use crate::capture::replay::ReplayOptions;
use crate::capture::v4l2::{
    DeviceSelector, FormatChoice, PixelFormat, V4l2Settings, BUFFER_COUNT_RANGE,
    DEFAULT_BUFFER_COUNT,
};

/// A `[camera.source]` section: the camera's V4L2 device (exactly one of `device`, `card`,
/// `bus-info`) and how to read it, or a `recording` and how to replay it. The frame size is the
/// camera's calibration size.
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
    /// A recording to replay as this camera instead of a device: an ASL/EuRoC or TUM VI folder,
    /// an MCAP file, an image folder or a raw stream (relative to the config's folder).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<PathBuf>,
    /// MCAP recordings: the image topic of this camera (default: the file's only one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub topic: Option<String>,
    /// ASL/EuRoC folders: the camera folder of this camera (`cam0`, `cam1`, ...).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub asl_camera: Option<String>,
    /// Recordings without timestamps: frames per second (default 30).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// Log and skip a frame that cannot be read instead of stopping the replay.
    pub skip_bad_frames: bool,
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
            recording: None,
            topic: None,
            asl_camera: None,
            rate_hz: None,
            skip_bad_frames: false,
        }
    }
}

/// Where a configured camera's frames come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraSource {
    Device(V4l2Settings),
    Recording(RecordingSource),
}

impl CameraSource {
    /// The V4L2 settings, if this is a device.
    pub fn device(&self) -> Option<&V4l2Settings> {
        match self {
            Self::Device(settings) => Some(settings),
            Self::Recording(_) => None,
        }
    }
}

/// A recording replayed as one camera, with the options of [`ReplayOptions`] a config sets.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingSource {
    pub path: PathBuf,
    pub topic: Option<String>,
    pub camera_index: Option<usize>,
    pub rate_hz: Option<f64>,
    pub skip_bad_frames: bool,
}

impl RecordingSource {
    /// The replay options for a camera of `size` pixels.
    pub fn options(&self, size: (u32, u32)) -> ReplayOptions {
        let defaults = ReplayOptions::default();
        ReplayOptions {
            frame_size: Some(size),
            topic: self.topic.clone(),
            camera_index: self.camera_index.unwrap_or(defaults.camera_index),
            rate_hz: self.rate_hz.unwrap_or(defaults.rate_hz),
            skip_bad_frames: self.skip_bad_frames,
            ..defaults
        }
    }
}

/// `camN` (or `N`) to N: the camera folder of an ASL/EuRoC recording.
pub fn parse_camera_folder(text: &str) -> Result<usize, String> {
    let digits = text.strip_prefix("cam").unwrap_or(text);
    digits
        .parse::<usize>()
        .ok()
        .filter(|n| *n < 64)
        .ok_or_else(|| format!("expected a camera folder `cam0` .. `cam63`, found `{text}`"))
}

/// A rate of frames per second the replay and V4L2 accept.
fn valid_rate(rate: f64) -> bool {
    crate::capture::pacing::valid_rate_hz(rate)
}

pub(super) fn validate_source(
    raw: &RawSource,
    index: usize,
    path: &Path,
    base_dir: &Path,
) -> Result<CameraSource, ConfigError> {
    let field = format!("camera[{index}].source");
    let bad = super::field_error(path, field.as_str());
    let device = match (&raw.device, &raw.card, &raw.bus_info, &raw.recording) {
        (Some(device), None, None, None) => DeviceSelector::Path(base_dir.join(device)),
        (None, Some(card), None, None) => DeviceSelector::Card(card.clone()),
        (None, None, Some(bus), None) => DeviceSelector::BusInfo(bus.clone()),
        (None, None, None, Some(recording)) => {
            return validate_recording(raw, base_dir.join(recording), &bad)
        }
        (None, None, None, None) => {
            return Err(ConfigError::MissingField {
                path: path.to_owned(),
                field: format!("{field}.device"),
                expected: "one of `device` (/dev/videoN), `card`, `bus-info` or `recording`",
            })
        }
        _ => {
            return Err(ConfigError::BadField {
                path: path.to_owned(),
                field,
                expected: "only one of `device`, `card`, `bus-info` and `recording`",
                found: "more than one".to_owned(),
            })
        }
    };
    for (name, given) in [
        ("topic", raw.topic.is_some()),
        ("asl-camera", raw.asl_camera.is_some()),
        ("rate-hz", raw.rate_hz.is_some()),
        ("skip-bad-frames", raw.skip_bad_frames),
    ] {
        if given {
            return Err(bad(
                name,
                "replay settings only beside `recording`",
                "a V4L2 device".to_owned(),
            ));
        }
    }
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
        if !valid_rate(rate) {
            return Err(bad(
                "frame-rate-hz",
                crate::capture::pacing::RATE_RANGE,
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
    Ok(CameraSource::Device(settings))
}

fn validate_recording(
    raw: &RawSource,
    recording: PathBuf,
    bad: &impl Fn(&str, &'static str, String) -> ConfigError,
) -> Result<CameraSource, ConfigError> {
    let defaults = RawSource::default();
    for (name, given) in [
        ("pixel-format", raw.pixel_format != defaults.pixel_format),
        ("frame-rate-hz", raw.frame_rate_hz.is_some()),
        ("buffers", raw.buffers != defaults.buffers),
        ("exposure-us", raw.exposure_us.is_some()),
        ("gain", raw.gain.is_some()),
    ] {
        if given {
            return Err(bad(
                name,
                "V4L2 settings only beside a device (a recording's rate is `rate-hz`)",
                "a recording".to_owned(),
            ));
        }
    }
    let camera_index = raw
        .asl_camera
        .as_deref()
        .map(parse_camera_folder)
        .transpose()
        .map_err(|found| bad("asl-camera", "`cam0` .. `cam63`", found))?;
    if let Some(rate) = raw.rate_hz {
        if !valid_rate(rate) {
            return Err(bad(
                "rate-hz",
                crate::capture::pacing::RATE_RANGE,
                rate.to_string(),
            ));
        }
    }
    Ok(CameraSource::Recording(RecordingSource {
        path: recording,
        topic: raw.topic.clone(),
        camera_index,
        rate_hz: raw.rate_hz,
        skip_bad_frames: raw.skip_bad_frames,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_folders_are_read_with_or_without_their_prefix() {
        assert_eq!(parse_camera_folder("cam1"), Ok(1));
        assert_eq!(parse_camera_folder("2"), Ok(2));
        for bad in ["cam", "camx", "-1", "cam64", ""] {
            assert!(parse_camera_folder(bad).is_err(), "{bad}");
        }
    }
}
