//! The `--source` strings every command that reads frames understands.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use fisheye_depth::calibration::RigCamera;
use fisheye_depth::camera::KannalaBrandt;
use fisheye_depth::capture::replay::{open_replay, ReplayOptions};
use fisheye_depth::capture::retry::RetrySettings;
use fisheye_depth::capture::synthetic::SyntheticSource;
use fisheye_depth::capture::v4l2::{is_device_path, DeviceSelector, V4l2Settings, V4l2Source};
use fisheye_depth::capture::FrameSource;
use fisheye_depth::config::{parse_camera_folder, CameraSource};
use fisheye_depth::synth::{Condition, SynthSettings};
use glam::DAffine3;

/// What the synthetic camera renders: its scene (the seed) and where the camera sits on the
/// head (`None`: at the head's origin; the cameras of a stereo pair each at their pose, one scene).
#[derive(Clone, Copy, Debug, Default)]
pub struct SyntheticView {
    pub seed: u64,
    pub pose: Option<DAffine3>,
}

impl SyntheticView {
    /// The view of camera `index` of `config` under the command line's `seed`.
    pub fn of(config: &fisheye_depth::config::Config, index: usize, seed: u64) -> Self {
        match config.stereo_group(index) {
            Some(group) => Self {
                seed: seed + group as u64,
                pose: config.cameras[index].body_from_camera,
            },
            None => Self {
                seed: seed + index as u64,
                pose: None,
            },
        }
    }

    pub fn seed(seed: u64) -> Self {
        Self { seed, pose: None }
    }
}

/// How a recording is read: the options of [`ReplayOptions`] a command line can set.
#[derive(Clone, Debug, Default, Args)]
pub struct ReplayFlags {
    /// MCAP recordings: the image topic to read (default: the file's only image topic).
    #[arg(long)]
    pub topic: Option<String>,
    /// ASL / EuRoC folders: the camera folder to read (`cam0`, `cam1`, ...; default `cam0`).
    #[arg(long, value_parser = parse_camera_folder)]
    pub asl_camera: Option<usize>,
    /// Recordings without timestamps (image folders, raw streams): frames per second
    /// (default 30).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Log and skip a frame that cannot be read or decoded instead of stopping the replay.
    #[arg(long)]
    pub skip_bad_frames: bool,
}

impl ReplayFlags {
    /// The replay options for a camera of `size` pixels.
    pub fn options(&self, size: (u32, u32)) -> ReplayOptions {
        self.over(ReplayOptions {
            frame_size: Some(size),
            ..ReplayOptions::default()
        })
    }

    /// `options` with what the command line sets put over it.
    fn over(&self, options: ReplayOptions) -> ReplayOptions {
        ReplayOptions {
            topic: self.topic.clone().or(options.topic),
            camera_index: self.asl_camera.unwrap_or(options.camera_index),
            rate_hz: self.rate_hz.unwrap_or(options.rate_hz),
            skip_bad_frames: self.skip_bad_frames || options.skip_bad_frames,
            ..options
        }
    }
}

/// Opens a configured camera's frames: `spec` (the command line's `--source`) where given,
/// else the camera's `[camera.source]` (a V4L2 device, or a recording with its replay settings
/// under the command line's), else the synthetic camera. Returns what was opened, for messages.
#[allow(clippy::too_many_arguments)]
pub fn open_for_camera(
    spec: Option<&str>,
    configured: Option<&CameraSource>,
    camera: &RigCamera,
    replay: &ReplayFlags,
    retry: RetrySettings,
    frames: Option<u64>,
    view: SyntheticView,
) -> anyhow::Result<(String, Box<dyn FrameSource>)> {
    let device = configured.and_then(CameraSource::device);
    let in_camera = || format!("camera `{}`", camera.name);
    match (spec, configured) {
        (Some(spec), _) => {
            let source = open(spec, &camera.model, replay, device, retry, frames, view)?;
            Ok((spec.to_owned(), source))
        }
        (None, Some(CameraSource::Device(settings))) => Ok((
            settings.device.to_string(),
            open_device(settings, &camera.model, frames).with_context(in_camera)?,
        )),
        (None, Some(CameraSource::Recording(recording))) => {
            let size = (camera.model.width(), camera.model.height());
            let options = replay.over(recording.options(size));
            let source = open_replay(&recording.path, &options)
                .with_context(|| {
                    format!("cannot open the recording `{}`", recording.path.display())
                })
                .with_context(in_camera)?;
            Ok((recording.path.display().to_string(), source))
        }
        (None, None) => {
            let source = open(
                "synthetic",
                &camera.model,
                replay,
                None,
                retry,
                frames,
                view,
            )?;
            Ok(("synthetic".to_owned(), source))
        }
    }
}

/// Opens `spec`: `synthetic` (optionally `synthetic:<condition>`, e.g. `synthetic:low-light`),
/// a V4L2 device (`/dev/video2`, `/dev/v4l/by-id/...`) or a recording path. A device is read
/// with `configured` (the camera's `[camera.source]`, its device replaced by `spec`) or the
/// defaults with the config's `retry`; a recording with `replay`. `frames` limits an endless
/// source.
#[allow(clippy::too_many_arguments)]
pub fn open(
    spec: &str,
    camera: &KannalaBrandt,
    replay: &ReplayFlags,
    configured: Option<&V4l2Settings>,
    retry: RetrySettings,
    frames: Option<u64>,
    view: SyntheticView,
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
            seed: view.seed,
            room: view.seed,
            condition,
            supersample: false,
            ..SynthSettings::default()
        };
        let pose = view.pose.unwrap_or(DAffine3::IDENTITY);
        return Ok(Box::new(SyntheticSource::at_pose(
            camera, pose, settings, frames,
        )));
    }
    let options = replay.options((camera.width(), camera.height()));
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

#[cfg(test)]
#[allow(clippy::float_cmp)] // the rates compared are copied through, not computed
mod tests {
    use super::*;
    use fisheye_depth::config::RecordingSource;

    #[test]
    fn flags_reach_the_replay_options() {
        let flags = ReplayFlags {
            topic: Some("/cam1/image_raw".to_owned()),
            asl_camera: Some(1),
            rate_hz: Some(10.0),
            skip_bad_frames: true,
        };
        let options = flags.options((640, 400));
        assert_eq!(options.topic.as_deref(), Some("/cam1/image_raw"));
        assert_eq!(
            (
                options.camera_index,
                options.rate_hz,
                options.skip_bad_frames
            ),
            (1, 10.0, true)
        );
        assert_eq!(options.frame_size, Some((640, 400)));
        let defaults = ReplayFlags::default().options((1, 1));
        assert_eq!(defaults.rate_hz, ReplayOptions::default().rate_hz);
    }

    #[test]
    fn the_command_line_goes_over_a_configured_recording() {
        let recording = RecordingSource {
            path: PathBuf::from("walk.mcap"),
            topic: Some("/cam1/image_raw".to_owned()),
            camera_index: Some(1),
            rate_hz: Some(20.0),
            skip_bad_frames: true,
        };
        let configured = recording.options((640, 400));
        let kept = ReplayFlags::default().over(configured.clone());
        assert_eq!(kept.topic.as_deref(), Some("/cam1/image_raw"));
        assert_eq!(
            (kept.camera_index, kept.rate_hz, kept.skip_bad_frames),
            (1, 20.0, true)
        );
        let flags = ReplayFlags {
            topic: Some("/cam0/image".to_owned()),
            rate_hz: Some(5.0),
            ..ReplayFlags::default()
        };
        let over = flags.over(configured);
        assert_eq!(over.topic.as_deref(), Some("/cam0/image"));
        assert_eq!((over.camera_index, over.rate_hz), (1, 5.0));
        assert_eq!(over.frame_size, Some((640, 400)));
    }
}
