//! The `--source` strings every command that reads frames understands.

use std::path::Path;

use anyhow::Context;
use fisheye_depth::camera::KannalaBrandt;
use fisheye_depth::capture::replay::{open_replay, ReplayOptions};
use fisheye_depth::capture::synthetic::SyntheticSource;
use fisheye_depth::capture::FrameSource;
use fisheye_depth::synth::{Condition, SynthSettings};

/// Opens `spec`: `synthetic` (optionally `synthetic:<condition>`, e.g. `synthetic:low-light`)
/// or a recording path. `frames` limits an endless source.
pub fn open(
    spec: &str,
    camera: &KannalaBrandt,
    frames: Option<u64>,
    seed: u64,
) -> anyhow::Result<Box<dyn FrameSource>> {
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
