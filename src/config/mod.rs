//! The service's TOML configuration: parsed into raw structs that mirror the file (kebab-case,
//! unknown fields refused, every section defaulted), then validated into what the pipeline uses.

use std::path::{Path, PathBuf};

use glam::{DAffine3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

use crate::calibration::{self, CalibrationError, RigCamera};
use crate::camera::{KannalaBrandt, KannalaBrandtParams};
use crate::capture::retry::RetrySettings;
use crate::capture::v4l2::{
    DeviceSelector, FormatChoice, PixelFormat, V4l2Settings, BUFFER_COUNT_RANGE,
    DEFAULT_BUFFER_COUNT,
};
use crate::infer::{
    input_size_of, Backend, DepthKind, FrameFit, InputChannels, ModelSettings, OpenvinoSettings,
    OrtOptimization, OrtSettings, Precision,
};
use crate::publish::StreamSettings;

/// A quaternion whose norm is this far from 1 is refused rather than silently normalised.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// The config file as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawConfig {
    /// The cameras of the rig; the first is the default for single-camera commands.
    #[serde(default = "default_cameras", rename = "camera")]
    pub cameras: Vec<RawCamera>,
    #[serde(default)]
    pub model: RawModel,
    #[serde(default)]
    pub streams: RawStreams,
    #[serde(default)]
    pub capture: RawCapture,
}

impl Default for RawConfig {
    fn default() -> Self {
        Self {
            cameras: default_cameras(),
            model: RawModel::default(),
            streams: RawStreams::default(),
            capture: RawCapture::default(),
        }
    }
}

/// The `[capture]` section: how a failing source is tried again. After an error (an unreadable
/// replay frame, a lost V4L2 device) the next try waits `retry-initial-ms`, doubling per failure up
/// to `retry-max-ms`; the first frame that comes through starts the schedule over. A source is
/// retried for as long as the daemon runs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct RawCapture {
    pub retry_initial_ms: u64,
    pub retry_max_ms: u64,
}

impl Default for RawCapture {
    fn default() -> Self {
        let retry = RetrySettings::default();
        Self {
            retry_initial_ms: duration_ms(retry.initial),
            retry_max_ms: duration_ms(retry.max),
        }
    }
}

fn duration_ms(duration: std::time::Duration) -> u64 {
    u64::try_from(duration.as_millis()).unwrap_or(u64::MAX)
}

/// The `[streams]` section: the shared-memory services. iceoryx2 preallocates every sample these
/// counts allow when a service is created; the daemon logs the resulting budget at start.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct RawStreams {
    /// Services are named `<prefix>/<camera>/<stream>`.
    pub prefix: String,
    /// Subscribers one stream accepts at once.
    pub max_subscribers: usize,
    /// Samples queued per subscriber; when full, the oldest is overwritten (latest wins).
    pub subscriber_buffer_size: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_max_borrowed_samples: usize,
    /// Frame, depth and cloud samples a late subscriber gets at once (0: none).
    pub history_size: usize,
    /// Processes that may open one service.
    pub max_nodes: usize,
    /// Point cloud decimation: one point every `cloud-stride` pixels in each direction.
    pub cloud_stride: u32,
}

impl Default for RawStreams {
    fn default() -> Self {
        let settings = StreamSettings::default();
        Self {
            prefix: settings.service_prefix,
            max_subscribers: settings.max_subscribers,
            subscriber_buffer_size: settings.subscriber_buffer_size,
            subscriber_max_borrowed_samples: settings.subscriber_max_borrowed_samples,
            history_size: settings.data_history_size,
            max_nodes: settings.max_nodes,
            cloud_stride: 1,
        }
    }
}

/// The `[model]` section: the depth student and how frames are fed to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct RawModel {
    /// The ONNX student; a relative path is resolved from the config file's folder.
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
    pub fit: String,
    /// Depth bounds of D = 1 / (a s + b).
    pub min_depth_m: f32,
    pub max_depth_m: f32,
    /// What the model's depth measures: `z` (along the optical axis) or `range` (along the ray).
    pub depth_kind: String,
    /// Threads of the runtime: tract's matrix products, ONNX Runtime's intra-op pool.
    pub threads: usize,
    /// The ONNX Runtime library (`libonnxruntime.so.*`) for `backend = "ort"`; default:
    /// ORT_DYLIB_PATH, then the onnxruntime wheel of the project's venv.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ort_library: Option<PathBuf>,
    /// ONNX Runtime's graph optimisation: `disable`, `basic`, `extended` or `all`.
    pub ort_optimization: String,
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
            fit: "resize".to_owned(),
            min_depth_m: 0.1,
            max_depth_m: 100.0,
            depth_kind: "z".to_owned(),
            threads: 2,
            ort_library: None,
            ort_optimization: "all".to_owned(),
            ort_save_optimized: None,
            openvino_library: None,
        }
    }
}

/// One `[[camera]]` section: inline Kannala-Brandt intrinsics, or a calibration file to read them
/// from (any format that `calib check` reads, resolved relative to the config file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawCamera {
    /// Name used in service names and datasets (`cam0`, `cam1`, ...).
    pub name: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration_file: Option<PathBuf>,
    /// Which camera of `calibration-file` (by name); default: the one at this section's index.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration_camera: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub width: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fx_px: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fy_px: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cx_px: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cy_px: Option<f64>,
    /// Kannala-Brandt k1..k4.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distortion: Option<[f64; 4]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub body_from_camera: Option<RawPose>,
    /// The V4L2 device this camera is read from by `run` (and `infer` without `--source`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source: Option<RawSource>,
}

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

/// A rigid transform: rotation as a unit quaternion (w, x, y, z, EuRoC's order), then translation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawPose {
    pub translation_m: [f64; 3],
    pub rotation_wxyz: [f64; 4],
}

/// The built-in synthetic camera: 640x400, about 150 degrees diagonal.
pub fn synthetic_camera_params() -> KannalaBrandtParams {
    KannalaBrandtParams {
        fx: 294.0,
        fy: 294.0,
        cx: 319.2,
        cy: 200.4,
        k: [-0.013, 0.0021, -0.0005, 0.00003],
        width: 640,
        height: 400,
    }
}

fn default_cameras() -> Vec<RawCamera> {
    let p = synthetic_camera_params();
    vec![RawCamera {
        name: "cam0".to_owned(),
        width: Some(p.width),
        height: Some(p.height),
        fx_px: Some(p.fx),
        fy_px: Some(p.fy),
        cx_px: Some(p.cx),
        cy_px: Some(p.cy),
        distortion: Some(p.k),
        body_from_camera: Some(RawPose {
            translation_m: [0.0; 3],
            rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
        }),
        ..RawCamera::default()
    }]
}

/// The validated configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Where it was read from, `None` for the defaults.
    pub path: Option<PathBuf>,
    pub cameras: Vec<RigCamera>,
    /// The V4L2 device of each camera, in the order of `cameras`; `None` where the config names
    /// none.
    pub sources: Vec<Option<V4l2Settings>>,
    pub model: ModelSettings,
    /// The shared-memory services (the node name is set by the process that opens them).
    pub streams: StreamSettings,
    /// Point cloud decimation stride (1 = every pixel).
    pub cloud_stride: u32,
    /// How every camera's source is tried again after a failure (also the V4L2 reconnection).
    pub source_retry: RetrySettings,
}

/// Why a config file could not be used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("{path}: cannot read: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("{path}: missing field `{field}` (expected {expected})")]
    MissingField {
        path: PathBuf,
        field: String,
        expected: &'static str,
    },
    #[error("{path}: field `{field}`: expected {expected}, found {found}")]
    BadField {
        path: PathBuf,
        field: String,
        expected: &'static str,
        found: String,
    },
    #[error("{path}: camera `{camera}`: {error}")]
    InvalidCamera {
        path: PathBuf,
        camera: String,
        error: crate::camera::CameraError,
    },
    #[error("{path}: camera `{camera}`: calibration-file: {error}")]
    Calibration {
        path: PathBuf,
        camera: String,
        error: Box<CalibrationError>,
    },
}

impl Config {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Io {
            path: path.to_owned(),
            error,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates config text; `path` names it in errors and anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|error| ConfigError::Syntax {
            path: path.to_owned(),
            message: error.to_string().trim_end().to_owned(),
        })?;
        Self::validate(&raw, Some(path))
    }

    /// The defaults: the built-in synthetic camera.
    pub fn synthetic_default() -> Self {
        Self::validate(&RawConfig::default(), None).expect("the built-in defaults are valid")
    }

    /// Validates a raw config; `path` is the file it came from, if any.
    pub fn validate(raw: &RawConfig, path: Option<&Path>) -> Result<Self, ConfigError> {
        let shown = path.map_or_else(|| PathBuf::from("<defaults>"), Path::to_owned);
        let base_dir = path.and_then(Path::parent).unwrap_or(Path::new("."));
        if raw.cameras.is_empty() {
            return Err(ConfigError::MissingField {
                path: shown,
                field: "camera".to_owned(),
                expected: "at least one [[camera]] section",
            });
        }
        let source_retry = validate_capture(&raw.capture, &shown)?;
        let mut cameras = Vec::with_capacity(raw.cameras.len());
        let mut sources = Vec::with_capacity(raw.cameras.len());
        for (index, camera) in raw.cameras.iter().enumerate() {
            let validated = validate_camera(camera, index, &shown, base_dir)?;
            sources.push(
                camera
                    .source
                    .as_ref()
                    .map(|source| {
                        validate_source(source, index, &shown, base_dir).map(|mut settings| {
                            settings.reconnect = source_retry;
                            settings
                        })
                    })
                    .transpose()?,
            );
            if cameras.iter().any(|c: &RigCamera| c.name == validated.name) {
                return Err(ConfigError::BadField {
                    path: shown,
                    field: format!("camera[{index}].name"),
                    expected: "a name no other camera has",
                    found: format!("`{}` twice", validated.name),
                });
            }
            cameras.push(validated);
        }
        let model = validate_model(&raw.model, &shown, base_dir)?;
        let streams = validate_streams(&raw.streams, &shown)?;
        Ok(Self {
            path: path.map(Path::to_owned),
            cameras,
            sources,
            model,
            streams,
            cloud_stride: raw.streams.cloud_stride,
            source_retry,
        })
    }

    /// The default text of a config file, as `config print-default` prints it.
    pub fn default_text() -> String {
        let body =
            toml::to_string(&RawConfig::default()).expect("the default config serialises to TOML");
        format!(
            "# fisheye-depth configuration (defaults). Every field shown can be changed; unknown fields are refused.\n\
             # A [[camera]] section holds inline Kannala-Brandt intrinsics (pixels) or\n\
             # `calibration-file = \"...\"` naming a Kalibr, EuRoC, OpenCV, ROS or Basalt calibration.\n\n{body}"
        )
    }
}

fn validate_streams(raw: &RawStreams, path: &Path) -> Result<StreamSettings, ConfigError> {
    let bad = |field: &str, expected: &'static str, found: String| ConfigError::BadField {
        path: path.to_owned(),
        field: format!("streams.{field}"),
        expected,
        found,
    };
    let valid_prefix = !raw.prefix.is_empty()
        && raw.prefix.len() <= 64
        && raw
            .prefix
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '/'));
    if !valid_prefix {
        return Err(bad(
            "prefix",
            "1 to 64 letters, digits, '_', '-' or '/'",
            format!("{:?}", raw.prefix),
        ));
    }
    for (field, value, range, expected) in [
        ("max-subscribers", raw.max_subscribers, 1..=64, "1 to 64"),
        // Up to 2 s of frames at 30 Hz, for recorders and tests that must lose nothing.
        (
            "subscriber-buffer-size",
            raw.subscriber_buffer_size,
            1..=64,
            "1 to 64",
        ),
        (
            "subscriber-max-borrowed-samples",
            raw.subscriber_max_borrowed_samples,
            1..=16,
            "1 to 16",
        ),
        ("history-size", raw.history_size, 0..=16, "0 to 16"),
        ("max-nodes", raw.max_nodes, 2..=64, "2 to 64"),
        ("cloud-stride", raw.cloud_stride as usize, 1..=64, "1 to 64"),
    ] {
        if !range.contains(&value) {
            return Err(bad(field, expected, value.to_string()));
        }
    }
    Ok(StreamSettings {
        service_prefix: raw.prefix.clone(),
        max_subscribers: raw.max_subscribers,
        subscriber_buffer_size: raw.subscriber_buffer_size,
        subscriber_max_borrowed_samples: raw.subscriber_max_borrowed_samples,
        data_history_size: raw.history_size,
        max_nodes: raw.max_nodes,
        ..StreamSettings::default()
    })
}

/// The longest wait `[capture]` allows between tries: a minute.
const MAX_RETRY_MS: u64 = 60_000;

fn validate_capture(raw: &RawCapture, path: &Path) -> Result<RetrySettings, ConfigError> {
    let bad = |field: &str, expected: &'static str, value: u64| ConfigError::BadField {
        path: path.to_owned(),
        field: format!("capture.{field}"),
        expected,
        found: value.to_string(),
    };
    if !(1..=MAX_RETRY_MS).contains(&raw.retry_initial_ms) {
        return Err(bad(
            "retry-initial-ms",
            "1 to 60000 milliseconds",
            raw.retry_initial_ms,
        ));
    }
    if !(raw.retry_initial_ms..=MAX_RETRY_MS).contains(&raw.retry_max_ms) {
        return Err(bad(
            "retry-max-ms",
            "retry-initial-ms to 60000 milliseconds",
            raw.retry_max_ms,
        ));
    }
    Ok(RetrySettings {
        initial: std::time::Duration::from_millis(raw.retry_initial_ms),
        max: std::time::Duration::from_millis(raw.retry_max_ms),
    })
}

fn validate_camera(
    raw: &RawCamera,
    index: usize,
    path: &Path,
    base_dir: &Path,
) -> Result<RigCamera, ConfigError> {
    let field = |name: &str| format!("camera[{index}].{name}");
    if raw.name.trim().is_empty()
        || !raw
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(ConfigError::BadField {
            path: path.to_owned(),
            field: field("name"),
            expected: "a non-empty name of letters, digits, '_' and '-'",
            found: format!("{:?}", raw.name),
        });
    }
    let body_from_camera = raw
        .body_from_camera
        .map(|pose| validate_pose(&pose, &field("body-from-camera"), path))
        .transpose()?;
    if let Some(file) = &raw.calibration_file {
        return camera_from_file(raw, index, file, path, base_dir, body_from_camera);
    }
    let require = |value: Option<f64>, name: &str| {
        value.ok_or_else(|| ConfigError::MissingField {
            path: path.to_owned(),
            field: field(name),
            expected: "a number of pixels (or `calibration-file`)",
        })
    };
    let require_size = |value: Option<u32>, name: &str| {
        value.ok_or_else(|| ConfigError::MissingField {
            path: path.to_owned(),
            field: field(name),
            expected: "the image size in pixels (or `calibration-file`)",
        })
    };
    let params = KannalaBrandtParams {
        fx: require(raw.fx_px, "fx-px")?,
        fy: require(raw.fy_px, "fy-px")?,
        cx: require(raw.cx_px, "cx-px")?,
        cy: require(raw.cy_px, "cy-px")?,
        k: raw.distortion.ok_or_else(|| ConfigError::MissingField {
            path: path.to_owned(),
            field: field("distortion"),
            expected: "the Kannala-Brandt coefficients [k1, k2, k3, k4]",
        })?,
        width: require_size(raw.width, "width")?,
        height: require_size(raw.height, "height")?,
    };
    let model = KannalaBrandt::new(params).map_err(|error| ConfigError::InvalidCamera {
        path: path.to_owned(),
        camera: raw.name.clone(),
        error,
    })?;
    Ok(RigCamera {
        name: raw.name.clone(),
        model,
        body_from_camera: Some(body_from_camera.unwrap_or(DAffine3::IDENTITY)),
    })
}

fn camera_from_file(
    raw: &RawCamera,
    index: usize,
    file: &Path,
    path: &Path,
    base_dir: &Path,
    body_from_camera: Option<DAffine3>,
) -> Result<RigCamera, ConfigError> {
    let inline = [
        raw.width.is_some(),
        raw.height.is_some(),
        raw.fx_px.is_some(),
        raw.fy_px.is_some(),
        raw.cx_px.is_some(),
        raw.cy_px.is_some(),
        raw.distortion.is_some(),
    ];
    if inline.into_iter().any(|given| given) {
        return Err(ConfigError::BadField {
            path: path.to_owned(),
            field: format!("camera[{index}]"),
            expected: "either `calibration-file` or inline intrinsics, not both",
            found: "both".to_owned(),
        });
    }
    let resolved = base_dir.join(file);
    let calibration_error = |error: CalibrationError| ConfigError::Calibration {
        path: path.to_owned(),
        camera: raw.name.clone(),
        error: Box::new(error),
    };
    // A config here (itself or another) is refused by content in `calibration`, which reads
    // calibration formats only: configs cannot load one another.
    let rig = calibration::load(&resolved).map_err(calibration_error)?;
    let chosen = match &raw.calibration_camera {
        Some(name) => rig.cameras.iter().find(|c| &c.name == name),
        None => rig.cameras.get(index).or(rig.cameras.first()),
    };
    let Some(chosen) = chosen else {
        let names: Vec<_> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        return Err(ConfigError::BadField {
            path: path.to_owned(),
            field: format!("camera[{index}].calibration-camera"),
            expected: "the name of a camera in the calibration file",
            found: format!(
                "{:?}; the file has {}",
                raw.calibration_camera.as_deref().unwrap_or_default(),
                names.join(", ")
            ),
        });
    };
    Ok(RigCamera {
        name: raw.name.clone(),
        model: chosen.model,
        body_from_camera: Some(
            body_from_camera
                .or(chosen.body_from_camera)
                .unwrap_or(DAffine3::IDENTITY),
        ),
    })
}

/// `input-width` and `input-height`: both (a size in 1..=8192) or neither (the model's own).
fn configured_input_size(raw: &RawModel, path: &Path) -> Result<Option<(u32, u32)>, ConfigError> {
    let bad = |name: &str, expected: &'static str, found: String| ConfigError::BadField {
        path: path.to_owned(),
        field: format!("model.{name}"),
        expected,
        found,
    };
    let size = match (raw.input_width, raw.input_height) {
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
        if value == 0 || value > 8192 {
            return Err(bad(name, "a size in pixels, 1..=8192", value.to_string()));
        }
    }
    Ok(Some(size))
}

fn validate_model(
    raw: &RawModel,
    path: &Path,
    base_dir: &Path,
) -> Result<ModelSettings, ConfigError> {
    let bad = |name: &str, expected: &'static str, found: String| ConfigError::BadField {
        path: path.to_owned(),
        field: format!("model.{name}"),
        expected,
        found,
    };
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
    let fit = match raw.fit.as_str() {
        "resize" => FrameFit::Resize,
        "crop" => FrameFit::Crop,
        other => return Err(bad("fit", "`resize` or `crop`", format!("{other:?}"))),
    };
    let depth_kind = DepthKind::from_name(&raw.depth_kind).ok_or_else(|| {
        bad(
            "depth-kind",
            "`z` or `range`",
            format!("{:?}", raw.depth_kind),
        )
    })?;
    let configured_size = configured_input_size(raw, path)?;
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
    let optimization = match raw.ort_optimization.as_str() {
        "disable" => OrtOptimization::Disable,
        "basic" => OrtOptimization::Basic,
        "extended" => OrtOptimization::Extended,
        "all" => OrtOptimization::All,
        other => {
            return Err(bad(
                "ort-optimization",
                "`disable`, `basic`, `extended` or `all`",
                format!("{other:?}"),
            ))
        }
    };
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
        fit,
        min_depth_m: min,
        max_depth_m: max,
        depth_kind,
        threads: raw.threads,
        ort: OrtSettings {
            library: raw.ort_library.as_ref().map(|p| base_dir.join(p)),
            optimization,
            save_optimized: raw.ort_save_optimized.as_ref().map(|p| base_dir.join(p)),
        },
        openvino: OpenvinoSettings {
            library: raw.openvino_library.as_ref().map(|p| base_dir.join(p)),
        },
    })
}

fn validate_source(
    raw: &RawSource,
    index: usize,
    path: &Path,
    base_dir: &Path,
) -> Result<V4l2Settings, ConfigError> {
    let field = format!("camera[{index}].source");
    let bad = |name: &str, expected: &'static str, found: String| ConfigError::BadField {
        path: path.to_owned(),
        field: format!("{field}.{name}"),
        expected,
        found,
    };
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

fn validate_pose(pose: &RawPose, field: &str, path: &Path) -> Result<DAffine3, ConfigError> {
    let bad = |name: &str, expected: &'static str, found: String| ConfigError::BadField {
        path: path.to_owned(),
        field: format!("{field}.{name}"),
        expected,
        found,
    };
    if pose.translation_m.iter().any(|v| !v.is_finite()) {
        return Err(bad(
            "translation-m",
            "three finite numbers (metres)",
            format!("{:?}", pose.translation_m),
        ));
    }
    let [w, x, y, z] = pose.rotation_wxyz;
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(bad(
            "rotation-wxyz",
            "a unit quaternion [w, x, y, z]",
            format!("{:?} (norm {norm})", pose.rotation_wxyz),
        ));
    }
    let rotation = DQuat::from_xyzw(x, y, z, w).normalize();
    Ok(DAffine3::from_rotation_translation(
        rotation,
        DVec3::from_array(pose.translation_m),
    ))
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    #[test]
    fn default_text_parses_back_to_the_defaults() {
        let parsed = Config::parse(&Config::default_text(), Path::new("default.toml"))
            .expect("defaults parse");
        assert_eq!(parsed.cameras, Config::synthetic_default().cameras);
    }

    #[test]
    fn unknown_field_is_refused_with_its_name() {
        let text = "[[camera]]\nname = \"cam0\"\nfocal = 3\n";
        let error = Config::parse(text, Path::new("x.toml")).expect_err("must fail");
        let message = error.to_string();
        assert!(
            message.contains("x.toml") && message.contains("focal"),
            "{message}"
        );
    }

    #[test]
    fn missing_intrinsic_names_the_field() {
        let text = "[[camera]]\nname = \"cam0\"\nwidth = 640\nheight = 400\nfx-px = 300.0\n";
        let message = Config::parse(text, Path::new("x.toml"))
            .expect_err("must fail")
            .to_string();
        assert!(message.contains("camera[0].fy-px"), "{message}");
    }

    #[test]
    fn non_unit_quaternion_is_refused() {
        let mut raw = RawConfig::default();
        raw.cameras[0].body_from_camera = Some(RawPose {
            translation_m: [0.0; 3],
            rotation_wxyz: [2.0, 0.0, 0.0, 0.0],
        });
        let message = Config::validate(&raw, Some(Path::new("x.toml")))
            .expect_err("must fail")
            .to_string();
        assert!(message.contains("rotation-wxyz"), "{message}");
    }

    #[test]
    fn camera_source_section_validates_into_device_settings() {
        let text = "[[camera]]\nname = \"cam0\"\nwidth = 640\nheight = 400\nfx-px = 280.0\n\
                    fy-px = 280.0\ncx-px = 320.0\ncy-px = 200.0\ndistortion = [0.0, 0.0, 0.0, 0.0]\n\
                    [camera.source]\ncard = \"Fisheye Left\"\npixel-format = \"Y10\"\n\
                    frame-rate-hz = 30.0\nbuffers = 6\nexposure-us = 4000.0\n";
        let config = Config::parse(text, Path::new("x.toml")).expect("valid");
        let source = config.sources[0].as_ref().expect("a source");
        assert_eq!(
            source.device,
            DeviceSelector::Card("Fisheye Left".to_owned())
        );
        assert_eq!(source.pixel_format, FormatChoice::Only(PixelFormat::Y10));
        assert_eq!(source.buffer_count, 6);
        assert_eq!(source.exposure_us, Some(4000.0));
        assert_eq!(Config::synthetic_default().sources, vec![None]);

        let both = text.replace("card = ", "device = \"/dev/video2\"\ncard = ");
        let message = Config::parse(&both, Path::new("x.toml"))
            .expect_err("two selectors")
            .to_string();
        assert!(message.contains("camera[0].source"), "{message}");
        let bad_format = text.replace("\"Y10\"", "\"MJPG\"");
        let message = Config::parse(&bad_format, Path::new("x.toml"))
            .expect_err("bad format")
            .to_string();
        assert!(
            message.contains("pixel-format") && message.contains("MJPG"),
            "{message}"
        );
        let unknown = text.replace("buffers = 6", "bufers = 6");
        assert!(Config::parse(&unknown, Path::new("x.toml")).is_err());
    }

    #[test]
    fn invalid_camera_names_camera_and_field() {
        let mut raw = RawConfig::default();
        raw.cameras[0].fx_px = Some(f64::NAN);
        let message = Config::validate(&raw, Some(Path::new("x.toml")))
            .expect_err("must fail")
            .to_string();
        assert!(
            message.contains("cam0") && message.contains("fx"),
            "{message}"
        );
    }

    #[test]
    fn streams_section_sets_the_service_sizes_and_is_bounded() {
        let text = "[streams]\nmax-subscribers = 4\nhistory-size = 1\ncloud-stride = 2\n";
        let config = Config::parse(text, Path::new("x.toml")).expect("valid");
        assert_eq!(config.streams.max_subscribers, 4);
        assert_eq!(config.streams.data_history_size, 1);
        assert_eq!(config.cloud_stride, 2);
        let message = Config::parse("[streams]\nmax-subscribers = 0\n", Path::new("x.toml"))
            .expect_err("must fail")
            .to_string();
        assert!(
            message.contains("streams.max-subscribers") && message.contains("1 to 64"),
            "{message}"
        );
        let message = Config::parse("[streams]\nprefix = \"a b\"\n", Path::new("x.toml"))
            .expect_err("must fail")
            .to_string();
        assert!(message.contains("streams.prefix"), "{message}");
    }

    #[test]
    fn capture_section_sets_the_retry_of_every_source_and_is_bounded() {
        let text = "[[camera]]\nname = \"cam0\"\nwidth = 640\nheight = 400\nfx-px = 280.0\n\
                    fy-px = 280.0\ncx-px = 320.0\ncy-px = 200.0\ndistortion = [0.0, 0.0, 0.0, 0.0]\n\
                    [camera.source]\ndevice = \"/dev/video9\"\n\
                    [capture]\nretry-initial-ms = 20\nretry-max-ms = 800\n";
        let config = Config::parse(text, Path::new("x.toml")).expect("valid");
        let expected = RetrySettings {
            initial: Duration::from_millis(20),
            max: Duration::from_millis(800),
        };
        assert_eq!(config.source_retry, expected);
        assert_eq!(
            config.sources[0].as_ref().map(|source| source.reconnect),
            Some(expected),
            "a V4L2 camera reconnects on the same schedule"
        );
        assert_eq!(
            Config::synthetic_default().source_retry,
            RetrySettings::default()
        );
        for (text, field) in [
            (
                "[capture]\nretry-initial-ms = 0\n",
                "capture.retry-initial-ms",
            ),
            (
                "[capture]\nretry-initial-ms = 500\nretry-max-ms = 100\n",
                "capture.retry-max-ms",
            ),
            (
                "[capture]\nretry-max-ms = 3600000\n",
                "capture.retry-max-ms",
            ),
        ] {
            let message = Config::parse(text, Path::new("x.toml"))
                .expect_err("must fail")
                .to_string();
            assert!(
                message.contains(field) && message.contains("x.toml"),
                "{message}"
            );
        }
    }

    #[test]
    fn ort_fields_parse_and_resolve_from_the_config_folder() {
        let text = "[model]\nbackend = \"ort\"\nort-library = \"lib/libonnxruntime.so.1.31.1\"\n\
                    ort-optimization = \"basic\"\nort-save-optimized = \"out/opt.onnx\"\nthreads = 1\n";
        let config = Config::parse(text, Path::new("conf/x.toml")).expect("parses");
        assert_eq!(config.model.backend, Backend::Ort);
        assert_eq!(config.model.threads, 1);
        assert_eq!(
            config.model.ort,
            OrtSettings {
                library: Some(PathBuf::from("conf/lib/libonnxruntime.so.1.31.1")),
                optimization: OrtOptimization::Basic,
                save_optimized: Some(PathBuf::from("conf/out/opt.onnx")),
            }
        );
        assert_eq!(
            Config::synthetic_default().model.ort,
            OrtSettings::default()
        );
    }

    #[test]
    fn backend_precision_and_openvino_fields_parse_and_resolve_from_the_config_folder() {
        let defaults = Config::synthetic_default().model;
        assert_eq!(defaults.backend, Backend::Auto);
        assert_eq!(defaults.precision, Precision::Fp32);
        assert_eq!(defaults.openvino, OpenvinoSettings::default());
        let text = "[model]\nbackend = \"openvino\"\nprecision = \"int8\"\n\
                    int8-path = \"q/student.int8.onnx\"\n\
                    openvino-library = \"lib/libopenvino_c.so.2641\"\n";
        let config = Config::parse(text, Path::new("conf/x.toml")).expect("parses");
        assert_eq!(config.model.backend, Backend::Openvino);
        assert_eq!(config.model.precision, Precision::Int8);
        assert_eq!(
            config.model.int8_file(),
            PathBuf::from("conf/q/student.int8.onnx")
        );
        assert_eq!(
            config.model.openvino.library,
            Some(PathBuf::from("conf/lib/libopenvino_c.so.2641"))
        );
        for backend in ["auto", "tract", "ort"] {
            let text = format!("[model]\nbackend = \"{backend}\"\n");
            let config = Config::parse(&text, Path::new("x.toml")).expect("parses");
            assert_eq!(config.model.backend.name(), backend);
        }
    }

    #[test]
    fn the_int8_model_defaults_to_a_file_beside_the_model_and_must_exist() {
        let text = "[model]\npath = \"m/student.onnx\"\nprecision = \"int8\"\n";
        let config = Config::parse(text, Path::new("conf/x.toml")).expect("parses");
        let int8 = PathBuf::from("conf/m/student.int8.onnx");
        assert_eq!(config.model.int8_file(), int8);
        let message = config
            .model
            .runtime_path()
            .expect_err("not made")
            .to_string();
        assert!(
            message.contains("conf/m/student.int8.onnx")
                && message.contains("models/quantize.py --model conf/m/student.onnx"),
            "{message}"
        );
        let fp32 = Config::parse("[model]\npath = \"m/s.onnx\"\n", Path::new("conf/x.toml"))
            .expect("parses");
        assert_eq!(
            fp32.model.runtime_path().expect("fp32 path"),
            PathBuf::from("conf/m/s.onnx")
        );
    }

    #[test]
    fn unknown_backends_and_precisions_are_refused_with_the_choices() {
        for (text, choices) in [
            ("[model]\nbackend = \"onnx\"\n", "openvino"),
            ("[model]\nprecision = \"fp16\"\n", "int8"),
        ] {
            let message = Config::parse(text, Path::new("x.toml"))
                .expect_err("must fail")
                .to_string();
            assert!(
                message.contains("x.toml") && message.contains(choices),
                "{message}"
            );
        }
    }

    #[test]
    fn unknown_ort_optimization_is_refused() {
        let text = "[model]\nort-optimization = \"max\"\n";
        let message = Config::parse(text, Path::new("x.toml"))
            .expect_err("must fail")
            .to_string();
        assert!(
            message.contains("model.ort-optimization") && message.contains("extended"),
            "{message}"
        );
    }
}
