//! The `--source` strings every command that reads frames understands.

use std::path::{Path, PathBuf};

use anyhow::Context;
use fisheye_depth::camera::KannalaBrandt;
use fisheye_depth::capture::replay::{open_replay, ReplayOptions};
use fisheye_depth::capture::retry::RetrySettings;
use fisheye_depth::capture::synthetic::SyntheticSource;
use fisheye_depth::capture::v4l2::{is_device_path, DeviceSelector, V4l2Settings, V4l2Source};
use fisheye_depth::capture::FrameSource;
use fisheye_depth::synth::{Condition, SynthSettings};

/// Opens `spec`: `synthetic` (optionally `synthetic:<condition>`, e.g. `synthetic:low-light`),
/// a V4L2 device (`/dev/video2`, `/dev/v4l/by-id/...`) or a recording path. A device is read
/// with `configured` (the camera's `[camera.source]`, its device replaced by `spec`) or the
/// defaults with the config's `retry`. `frames` limits an endless source.
pub fn open(
    spec: &str,
    camera: &KannalaBrandt,
    configured: Option<&V4l2Settings>,
    retry: RetrySettings,
    frames: Option<u64>,
    seed: u64,
) -> anyhow::Result<Box<dyn FrameSource>> {
    if is_device_path(spec) {
        let device = DeviceSelector::Path(PathBuf::from(spec));
        let settings = match configured {
            Some(settings) => V4l2Settings {
                device,
                ..settings.clone()
            },
            None => V4l2Settings {
                reconnect: retry,
                ..V4l2Settings::new(device)
            },
        };
        return open_device(&settings, camera, frames);
    }
    if let Some(rest) = spec.strip_prefix("synthetic") {
        let condition = match rest.strip_prefix(':') {
            None if rest.is_empty() => Condition::Normal,
            Some(name) => Condition::from_name(name).with_context(|| {
                format!(
                    "source `{spec}`: unknown condition `{name}` (expected normal, low-light, over-exposed or textureless)"
                )
            })?,
            None => anyhow::bail!("source `{spec}`: expected `synthetic` or `synthetic:<condition>`"),
        };
        let settings = SynthSettings {
            seed,
            room: seed,
            condition,
            supersample: false,
        };
        return Ok(Box::new(SyntheticSource::new(camera, settings, frames)));
    }
    let options = ReplayOptions {
        frame_size: Some((camera.width(), camera.height())),
        ..ReplayOptions::default()
    };
    let source = open_replay(Path::new(spec), &options)
        .with_context(|| format!("cannot open the recording `{spec}`"))?;
    Ok(source)
}

/// Opens a V4L2 camera at the calibration size of `camera`.
pub fn open_device(
    settings: &V4l2Settings,
    camera: &KannalaBrandt,
    frames: Option<u64>,
) -> anyhow::Result<Box<dyn FrameSource>> {
    let source = V4l2Source::open(settings.clone(), camera.width(), camera.height(), frames)
        .context("cannot start V4L2 capture")?;
    Ok(Box::new(source))
}
