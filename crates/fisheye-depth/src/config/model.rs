//! The `[model]` section: the depth student, its runtime and how frames are fed to it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::ConfigError;
use crate::infer::{
    input_size_of, Backend, DepthKind, FrameFit, InputChannels, ModelSettings, OpenvinoSettings,
    OrtOptimization, OrtSettings, Precision,
};

/// The `[model]` section: the depth student and how frames are fed to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct RawModel {
    /// The ONNX student; a relative path is resolved from the config file's folder (the default
    /// too: a config outside the repository root names its model).
    pub path: PathBuf,
    /// `auto` (the fastest available: `openvino`, then `ort`, then `tract`), `openvino`
    /// (OpenVINO), `ort` (ONNX Runtime) or `tract` (pure Rust, always built in).
    pub backend: Backend,
    /// `fp32` (the model file) or `int8` (its static quantization by models/quantize.py).
    pub precision: Precision,
    /// The int8 model for `precision = "int8"`; default: `<model stem>.int8.onnx` beside `path`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub int8_path: Option<PathBuf>,
    /// The network input size; both or neither. Unset: the size the model file declares (a
    /// student's size is part of its contract), else 640x384.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_width: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_height: Option<u32>,
    /// `auto` (what the model declares), `3` (gray replicated) or `1`.
    pub input_channels: String,
    /// `resize` the whole frame to the input (the paper) or `crop` its centre.
    pub fit: FrameFit,
    /// Depth bounds of D = 1 / (a s + b).
    pub min_depth_m: f32,
    pub max_depth_m: f32,
    /// What the model's depth measures: `z` (along the optical axis) or `range` (along the ray).
    pub depth_kind: String,
    /// Resample a camera whose lens is not the student's training camera (the model's
    /// `training_camera` metadata) into it, and the depth back (docs/lenses.md).
    pub lens_resampling: bool,
    /// Threads of the runtime: tract's matrix products, ONNX Runtime's intra-op pool.
    pub threads: usize,
    /// The ONNX Runtime library (`libonnxruntime.so.*`) for `backend = "ort"`; default:
    /// ORT_DYLIB_PATH, then the onnxruntime wheel of the project's venv.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ort_library: Option<PathBuf>,
    /// ONNX Runtime's graph optimisation: `disable`, `basic`, `extended` or `all`.
    pub ort_optimization: OrtOptimization,
    /// Where ONNX Runtime writes the optimised graph at load (optional).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ort_save_optimized: Option<PathBuf>,
    /// The OpenVINO C library (`libopenvino_c.so.*`) for `backend = "openvino"` (and `auto`);
    /// default: OPENVINO_LIB_PATH, then the openvino wheel of the project's venv.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub openvino_library: Option<PathBuf>,
}

impl Default for RawModel {
    fn default() -> Self {
        Self {
            path: PathBuf::from("models/student-r18-320x192.onnx"),
            backend: Backend::Auto,
            precision: Precision::Fp32,
            int8_path: None,
            input_width: None,
            input_height: None,
            input_channels: "auto".to_owned(),
            fit: FrameFit::Resize,
            min_depth_m: 0.1,
            max_depth_m: 100.0,
            depth_kind: "z".to_owned(),
            lens_resampling: true,
            threads: 2,
            ort_library: None,
            ort_optimization: OrtOptimization::All,
            ort_save_optimized: None,
            openvino_library: None,
        }
    }
}

/// `input-width` and `input-height` of `section` (`model`, `teacher`): both (a size in
/// 1..=8192) or neither (the model's own).
pub(super) fn input_size(
    width: Option<u32>,
    height: Option<u32>,
    path: &Path,
    section: &str,
) -> Result<Option<(u32, u32)>, ConfigError> {
    let bad = super::field_error(path, section);
    let size = match (width, height) {
        (Some(width), Some(height)) => (width, height),
        (None, None) => return Ok(None),
        (Some(_), None) => {
            return Err(bad(
                "input-height",
                "a size in pixels beside input-width (or neither)",
                "nothing".to_owned(),
            ))
        }
        (None, Some(_)) => {
            return Err(bad(
                "input-width",
                "a size in pixels beside input-height (or neither)",
                "nothing".to_owned(),
            ))
        }
    };
    for (name, value) in [("input-width", size.0), ("input-height", size.1)] {
        if value == 0 || value > crate::infer::contract::MAX_INPUT_SIDE {
            return Err(bad(name, "a size in pixels, 1..=8192", value.to_string()));
        }
    }
    Ok(Some(size))
}

pub(super) fn validate_model(
    raw: &RawModel,
    path: &Path,
    base_dir: &Path,
) -> Result<ModelSettings, ConfigError> {
    let bad = super::field_error(path, "model");
    let channels = match raw.input_channels.as_str() {
        "auto" => None,
        "3" => Some(InputChannels::Gray3),
        "1" => Some(InputChannels::Gray1),
        other => {
            return Err(bad(
                "input-channels",
                "`auto`, `3` or `1`",
                format!("{other:?}"),
            ))
        }
    };
    let depth_kind = DepthKind::from_name(&raw.depth_kind).ok_or_else(|| {
        bad(
            "depth-kind",
            "`z` or `range`",
            format!("{:?}", raw.depth_kind),
        )
    })?;
    let configured_size = input_size(raw.input_width, raw.input_height, path, "model")?;
    let (min, max) = (raw.min_depth_m, raw.max_depth_m);
    if !(min.is_finite() && min > 0.0) {
        return Err(bad(
            "min-depth-m",
            "a positive number of metres",
            min.to_string(),
        ));
    }
    if !(max.is_finite() && max > min) {
        return Err(bad(
            "max-depth-m",
            "a finite number of metres above min-depth-m",
            max.to_string(),
        ));
    }
    if raw.threads == 0 || raw.threads > 256 {
        return Err(bad("threads", "1..=256", raw.threads.to_string()));
    }
    let model_path = base_dir.join(&raw.path);
    let (network_width, network_height) =
        configured_size.unwrap_or_else(|| input_size_of(&model_path));
    Ok(ModelSettings {
        path: model_path,
        backend: raw.backend,
        precision: raw.precision,
        int8_path: raw.int8_path.as_ref().map(|p| base_dir.join(p)),
        network_width,
        network_height,
        input_size_from_model: configured_size.is_none(),
        channels,
        fit: raw.fit,
        min_depth_m: min,
        max_depth_m: max,
        depth_kind,
        lens_resampling: raw.lens_resampling,
        threads: raw.threads,
        ort: OrtSettings {
            library: raw.ort_library.as_ref().map(|p| base_dir.join(p)),
            optimization: raw.ort_optimization,
            save_optimized: raw.ort_save_optimized.as_ref().map(|p| base_dir.join(p)),
        },
        openvino: OpenvinoSettings {
            library: raw.openvino_library.as_ref().map(|p| base_dir.join(p)),
        },
    })
}
