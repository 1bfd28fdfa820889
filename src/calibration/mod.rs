//! Calibration files: the project's own TOML config and the formats headset teams already have
//! (Kalibr camchain / EuRoC sensor.yaml, OpenCV FileStorage YAML, ROS camera_info YAML, Basalt
//! JSON), all read into one [`Rig`] of Kannala-Brandt cameras.

pub mod report;

use std::path::{Path, PathBuf};

use glam::DAffine3;

use crate::camera::{CameraError, KannalaBrandt};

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
    /// The project's own TOML config (its `[[camera]]` sections).
    ProjectToml,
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
            Self::ProjectToml => "fisheye-depth TOML",
            Self::KalibrCamchain => "Kalibr camchain YAML",
            Self::EurocSensor => "EuRoC sensor.yaml",
            Self::OpencvYaml => "OpenCV FileStorage YAML",
            Self::RosCameraInfo => "ROS camera_info YAML",
            Self::BasaltJson => "Basalt calibration JSON",
        }
    }
}

/// Why a calibration file could not be read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrationError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {format} syntax error: {message}")]
    Syntax {
        path: PathBuf,
        format: &'static str,
        message: String,
    },
    #[error("{path}: not a calibration format this tool reads ({reason})")]
    UnknownFormat { path: PathBuf, reason: String },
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
    #[error("{path}: holds no camera")]
    NoCamera { path: PathBuf },
    #[error("{path}: camera `{camera}`: {source}")]
    InvalidCamera {
        path: PathBuf,
        camera: String,
        source: CameraError,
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

/// Reads any supported calibration file, detecting its format from the extension and content.
pub fn load(path: &Path) -> Result<Rig, CalibrationError> {
    let _ = path;
    todo!("calibration formats")
}
