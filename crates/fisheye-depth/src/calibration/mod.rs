//! Calibration files in the formats headset teams already have (Kalibr camchain / EuRoC
//! sensor.yaml, OpenCV FileStorage YAML, ROS camera_info YAML, Basalt JSON), all read into one
//! [`Rig`] of Kannala-Brandt cameras. The format is recognised by the content, never by the
//! file's name. This module reads calibration formats only: the project's TOML config is read by
//! `config` (which names calibration files), never from here, so no file can make the two load
//! each other.

mod basalt;
mod euroc;
mod fields;
mod kalibr;
mod opencv;
pub mod report;
mod ros;

use std::io::Read;
use std::path::{Path, PathBuf};

use glam::DAffine3;

use yaml_serde::Value;

use crate::camera::{CameraError, KannalaBrandt};
use fields::Fields;

pub use euroc::sensor_yaml as euroc_sensor_yaml;

/// One camera read from a calibration file.
#[derive(Clone, Debug, PartialEq)]
pub struct RigCamera {
    /// The camera's name (`cam0`, `cam1`, ... where the file gives none).
    pub name: String,
    pub model: KannalaBrandt,
    /// Pose of the camera in the rig's body frame, where the file gives one.
    pub body_from_camera: Option<DAffine3>,
}

/// The cameras of one calibration file.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    pub path: PathBuf,
    pub format: CalibrationFormat,
    pub cameras: Vec<RigCamera>,
}

/// The file formats that calibrations are read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CalibrationFormat {
    /// A Kalibr camchain YAML (`cam0: {camera_model, intrinsics, ...}`).
    KalibrCamchain,
    /// A EuRoC / ASL `sensor.yaml` of one camera.
    EurocSensor,
    /// An OpenCV FileStorage YAML as written after `cv::fisheye::calibrate` (K and D matrices).
    OpencvYaml,
    /// A ROS `camera_info` YAML.
    RosCameraInfo,
    /// A Basalt calibration JSON.
    BasaltJson,
}

impl CalibrationFormat {
    pub fn name(self) -> &'static str {
        match self {
            Self::KalibrCamchain => "Kalibr camchain YAML",
            Self::EurocSensor => "EuRoC sensor.yaml",
            Self::OpencvYaml => "OpenCV FileStorage YAML",
            Self::RosCameraInfo => "ROS camera_info YAML",
            Self::BasaltJson => "Basalt calibration JSON",
        }
    }
}

/// Why a calibration file could not be read. Every variant names the file; an underlying error is
/// the `source()` (print the whole chain with [`crate::errors::chain`]).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrationError {
    #[error("{path}: cannot read")]
    Io {
        path: PathBuf,
        #[source]
        error: std::io::Error,
    },
    #[error("{path}: more than {max_bytes} bytes, expected a calibration file (a few KiB)")]
    TooLarge { path: PathBuf, max_bytes: u64 },
    #[error("{path}: {format} syntax error: {message}")]
    Syntax {
        path: PathBuf,
        format: &'static str,
        message: String,
    },
    #[error("{path}: not a calibration format this tool reads ({reason})")]
    UnknownFormat { path: PathBuf, reason: String },
    #[error(
        "{path}: a fisheye-depth config (TOML), not a calibration file: expected {expected} \
         (`config check` reads configs)"
    )]
    IsConfig {
        path: PathBuf,
        expected: &'static str,
    },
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
    #[error(
        "{path}: field `{field}`: camera model `{model}` is not supported (supported: the Kannala-Brandt \
         fisheye model, named equidistant, equi, pinhole-equi, kannala_brandt, kb4 or fisheye)"
    )]
    UnsupportedModel {
        path: PathBuf,
        field: String,
        model: String,
    },
    #[error("{path}: the file is empty (expected a calibration: {expected})")]
    Empty {
        path: PathBuf,
        expected: &'static str,
    },
    #[error("{path}: holds no camera")]
    NoCamera { path: PathBuf },
    #[error("{path}: camera `{camera}`")]
    InvalidCamera {
        path: PathBuf,
        camera: String,
        #[source]
        error: CameraError,
    },
}

/// Names of the Kannala-Brandt model across tools, lower-cased.
pub const KANNALA_BRANDT_NAMES: [&str; 7] = [
    "equidistant",
    "equi",
    "pinhole-equi",
    "kannala_brandt",
    "kannala-brandt",
    "kb4",
    "fisheye",
];

/// Whether `name` (any case) is one of the Kannala-Brandt model's names.
pub fn is_kannala_brandt_name(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    KANNALA_BRANDT_NAMES.contains(&lower.as_str())
}

/// What every format reader is told when a file is empty or unknown.
const FORMATS_READ: &str = "a Kalibr camchain, EuRoC sensor.yaml, OpenCV FileStorage YAML, ROS \
                            camera_info YAML or Basalt JSON file";

/// Reads any supported calibration file, detecting its format from its content.
pub fn load(path: &Path) -> Result<Rig, CalibrationError> {
    let text = read_text(path)?;
    let format = detect(path, &text)?;
    parse(path, &text, format)
}

/// Reads a calibration file of a known format.
pub fn load_with_format(path: &Path, format: CalibrationFormat) -> Result<Rig, CalibrationError> {
    let text = read_text(path)?;
    parse(path, &text, format)
}

/// Parses calibration text of a known format; `path` names it in errors.
pub fn parse(path: &Path, text: &str, format: CalibrationFormat) -> Result<Rig, CalibrationError> {
    let fields = Fields::new(path);
    let cameras = match format {
        CalibrationFormat::BasaltJson => basalt::read(&parse_json(path, text)?, fields)?,
        CalibrationFormat::KalibrCamchain => kalibr::read(&parse_yaml(path, text)?, fields)?,
        CalibrationFormat::EurocSensor => euroc::read(&parse_yaml(path, text)?, fields)?,
        CalibrationFormat::OpencvYaml => opencv::read(&parse_yaml(path, text)?, fields)?,
        CalibrationFormat::RosCameraInfo => ros::read(&parse_yaml(path, text)?, fields)?,
    };
    if cameras.is_empty() {
        return Err(CalibrationError::NoCamera {
            path: path.to_owned(),
        });
    }
    Ok(Rig {
        path: path.to_owned(),
        format,
        cameras,
    })
}

/// A calibration file longer than this is refused; real ones are a few KiB. A config names its
/// calibration files, so without a cap a path such as `/dev/zero` would be read without end.
pub const MAX_FILE_BYTES: u64 = 16 << 20;

fn read_text(path: &Path) -> Result<String, CalibrationError> {
    let io = |error| CalibrationError::Io {
        path: path.to_owned(),
        error,
    };
    let file = crate::files::open_regular(path).map_err(io)?;
    let mut text = String::new();
    // One byte past the cap tells a file at the cap from a longer one.
    file.take(MAX_FILE_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(io)?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(CalibrationError::TooLarge {
            path: path.to_owned(),
            max_bytes: MAX_FILE_BYTES,
        });
    }
    let has_content = text.lines().any(|line| {
        let line = line.trim();
        !line.is_empty() && !line.starts_with('#')
    });
    if has_content {
        Ok(text)
    } else {
        Err(CalibrationError::Empty {
            path: path.to_owned(),
            expected: FORMATS_READ,
        })
    }
}

/// The format of a file, from its content alone (a name such as `rig.TOML` or a `.yaml` holding
/// JSON changes nothing): JSON is Basalt's; a YAML document is told apart by its keys.
pub fn detect(path: &Path, text: &str) -> Result<CalibrationFormat, CalibrationError> {
    let body = text.trim_start_matches('\u{feff}').trim_start();
    if body.starts_with('{') {
        return Ok(CalibrationFormat::BasaltJson);
    }
    if looks_like_toml_config(text) {
        return Err(CalibrationError::IsConfig {
            path: path.to_owned(),
            expected: FORMATS_READ,
        });
    }
    let document = parse_yaml(path, text)?;
    let unknown = |reason: String| CalibrationError::UnknownFormat {
        path: path.to_owned(),
        reason,
    };
    let Some(map) = document.as_mapping() else {
        return Err(unknown(format!(
            "expected {FORMATS_READ}; found {} at the top level",
            fields::describe(&document)
        )));
    };
    let has = |key: &str| map.contains_key(key);
    // By keys first: a EuRoC sensor.yaml often starts with OpenCV's `%YAML:1.0` line too.
    if has("sensor_type") || has("T_BS") {
        return Ok(CalibrationFormat::EurocSensor);
    }
    // yaml_serde drops `!!` tags on maps, so OpenCV's `!!opencv-matrix` is only seen in the text.
    if text.contains("!!opencv-matrix") {
        return Ok(CalibrationFormat::OpencvYaml);
    }
    // A Basalt calibration saved under a YAML name (JSON is YAML).
    if has("value0") {
        return Ok(CalibrationFormat::BasaltJson);
    }
    if has("camera_matrix") && has("distortion_model") {
        return Ok(CalibrationFormat::RosCameraInfo);
    }
    if map
        .iter()
        .any(|(key, value)| key.as_str().is_some_and(kalibr::is_camera_key) && value.is_mapping())
    {
        return Ok(CalibrationFormat::KalibrCamchain);
    }
    if (has("K") || has("camera_matrix")) && (has("D") || has("distortion_coefficients")) {
        return Ok(CalibrationFormat::OpencvYaml);
    }
    let keys: Vec<String> = map
        .keys()
        .take(8)
        .map(|k| {
            k.as_str()
                .map_or_else(|| fields::describe(k), str::to_owned)
        })
        .collect();
    Err(unknown(format!(
        "expected {FORMATS_READ}; found top-level keys {}",
        keys.join(", ")
    )))
}

/// Whether the text is the project's config: a TOML document with `[[camera]]` tables or one of
/// its sections. Only the TOML syntax is checked; configs are read by `config`.
fn looks_like_toml_config(text: &str) -> bool {
    text.lines().map(str::trim).any(|line| {
        line.starts_with("[[camera]]")
            || ["[model]", "[streams]", "[capture]", "[camera.source]"].contains(&line)
    }) && toml::from_str::<toml::Table>(text).is_ok()
}

/// Parses YAML, first turning a `%YAML` directive into a comment: OpenCV writes `%YAML:1.0`,
/// which is not valid YAML, and blanking the line keeps the parser's line numbers right.
fn parse_yaml(path: &Path, text: &str) -> Result<Value, CalibrationError> {
    let cleaned: String = text
        .lines()
        .map(|line| if line.starts_with("%YAML") { "#" } else { line })
        .collect::<Vec<_>>()
        .join("\n");
    yaml_serde::from_str(&cleaned).map_err(|error| CalibrationError::Syntax {
        path: path.to_owned(),
        format: "YAML",
        message: error.to_string(),
    })
}

/// Parses JSON into the same value tree as YAML, so one set of field readers serves both.
fn parse_json(path: &Path, text: &str) -> Result<Value, CalibrationError> {
    let syntax = |message: String| CalibrationError::Syntax {
        path: path.to_owned(),
        format: "JSON",
        message,
    };
    let json: serde_json::Value =
        serde_json::from_str(text).map_err(|error| syntax(error.to_string()))?;
    yaml_serde::to_value(json).map_err(|error| syntax(error.to_string()))
}
