//! `[[camera]]` sections: inline Kannala-Brandt intrinsics or a calibration file, and the camera's pose.

use std::path::{Path, PathBuf};

use glam::{DAffine3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

use super::ConfigError;
use super::RawSource;
use crate::calibration::{self, CalibrationError, RigCamera};
use crate::camera::{KannalaBrandt, KannalaBrandtParams};

/// A quaternion whose norm is this far from 1 is refused rather than silently normalised.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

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
    /// Another camera of the config whose frames give this one's depth its metric scale
    /// (`[stereo]`, docs/stereo.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stereo_partner: Option<String>,
    /// The V4L2 device this camera is read from by `run` (and `infer` without `--source`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source: Option<RawSource>,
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

pub(super) fn default_cameras() -> Vec<RawCamera> {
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

pub(super) fn validate_camera(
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

pub(super) fn validate_pose(
    pose: &RawPose,
    field: &str,
    path: &Path,
) -> Result<DAffine3, ConfigError> {
    let bad = super::field_error(path, field);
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
