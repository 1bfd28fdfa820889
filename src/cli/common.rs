//! What several commands share.

use std::path::Path;

use anyhow::Context;
use clap::Args;
use fisheye_depth::calibration::{self, CalibrationError, RigCamera};
use fisheye_depth::config::Config;
use fisheye_depth::infer::{contract, Backend, DepthKind, ModelSettings, Precision};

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

/// `--backend auto|openvino|ort|tract`: flattened (`#[command(flatten)]`) into every command
/// that runs the model.
#[derive(Debug, Clone, Copy, Default, Args)]
pub struct BackendFlag {
    /// Runtime (overrides the config's `model.backend`; default `auto`: the fastest available,
    /// OpenVINO, then ONNX Runtime, then tract).
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
}

/// `--precision fp32|int8`: flattened beside `BackendFlag`.
#[derive(Debug, Clone, Copy, Default, Args)]
pub struct PrecisionFlag {
    /// Weights (overrides the config's `model.precision`): `int8` runs the quantized model made
    /// by models/quantize.py.
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
}

impl PrecisionFlag {
    pub fn apply(self, config: &mut Config) {
        if let Some(precision) = self.precision {
            config.model.precision = precision;
        }
    }
}

/// Loads the config (or the defaults) with the command line's overrides applied.
pub fn load_config(
    config: Option<&Path>,
    model: Option<&Path>,
    backend: Option<Backend>,
) -> anyhow::Result<Config> {
    let mut config = match config {
        Some(path) => Config::load(path)?,
        None => Config::synthetic_default(),
    };
    if let Some(model) = model {
        config.model.set_model(model);
    }
    if let Some(backend) = backend {
        config.model.backend = backend;
    }
    Ok(config)
}

/// Says loudly when the model declares untrained weights, or was trained at another input size
/// than the config runs it at.
pub fn warn_about_model(settings: &ModelSettings) {
    let Ok(signature) = contract::ModelSignature::read(&settings.path) else {
        return; // the runner reports an unreadable model
    };
    if signature.declares_untrained() {
        tracing::warn!(
            model = %settings.path.display(),
            "the model's weights are UNTRAINED: its output is not depth; use it for timing and plumbing only"
        );
    }
    if let Some((width, height)) =
        signature.trained_elsewhere(settings.network_width, settings.network_height)
    {
        tracing::warn!(
            model = %settings.path.display(),
            trained = %format!("{width}x{height}"),
            configured = %format!("{}x{}", settings.network_width, settings.network_height),
            "the model was trained at another input size than model.input-width x input-height: \
             its depth is much worse away from its training size; use a student trained at this size \
             or set the input size it was trained at"
        );
    }
}

/// A message's capture time for recordings and viewers: the realtime stamp (Unix nanoseconds),
/// else the monotonic one when the source had no realtime clock.
pub fn capture_time_ns(realtime_ns: u64, monotonic_ns: u64) -> u64 {
    if realtime_ns == 0 {
        monotonic_ns
    } else {
        realtime_ns
    }
}

/// What a client command does with a receive: an invalid message (counted by the subscriber) is
/// logged and passed over as `None`, so one bad message never ends an `echo`, a `record` or a
/// `bridge`; every other error stays an error.
pub fn skip_invalid<T>(
    received: Result<Option<T>, fisheye_depth_client::ClientError>,
) -> Result<Option<T>, fisheye_depth_client::ClientError> {
    match received {
        Err(error) if error.is_invalid_message() => {
            tracing::warn!(error = %fisheye_depth::errors::chain(&error), "invalid message skipped");
            Ok(None)
        }
        other => other,
    }
}

/// `z` or `range`: the names of `DepthKind` itself, so they are defined once.
pub fn depth_kind_parser() -> impl clap::builder::TypedValueParser<Value = DepthKind> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(DepthKind::ALL.map(DepthKind::name))
        .map(|name| DepthKind::from_name(&name).unwrap_or_default())
}

/// The stereo stage of camera `index` when the config gives it a partner (`stereo-partner`):
/// the partner's frames subscribed on `node`, the pair checked.
pub fn stereo_stage(
    node: &fisheye_depth::publish::StreamNode,
    config: &fisheye_depth::config::Config,
    index: usize,
) -> anyhow::Result<Option<fisheye_depth::pipeline::StereoStage>> {
    let Some(partner) = config.stereo_partners.get(index).copied().flatten() else {
        return Ok(None);
    };
    let (camera, partner) = (&config.cameras[index], &config.cameras[partner]);
    let subscriber = node.frame_subscriber(&partner.name).with_context(|| {
        format!(
            "camera `{}`: cannot subscribe to `{}`'s frames",
            camera.name, partner.name
        )
    })?;
    let stage =
        fisheye_depth::pipeline::StereoStage::new(camera, partner, subscriber, &config.stereo)
            .with_context(|| {
                format!(
                    "camera `{}`: no stereo scale from `{}`",
                    camera.name, partner.name
                )
            })?;
    tracing::info!(camera = %camera.name, partner = %partner.name, "metric depth: the scale comes from the stereo partner");
    Ok(Some(stage))
}
