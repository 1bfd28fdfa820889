//! Kalibr camchain YAML: `cam0: {camera_model, intrinsics, distortion_model, distortion_coeffs,
//! resolution, T_cn_cnm1, T_cam_imu, ...}`, one map per camera.

use glam::DAffine3;
use yaml_serde::Value;

use super::fields::{join, Fields};
use super::{CalibrationError, RigCamera};
use crate::camera::KannalaBrandtParams;

/// Kalibr's projection models other than the pinhole one that carries equidistant distortion.
const PINHOLE: &str = "pinhole";

/// Whether a top-level key names a camera (`cam0`, `cam1`, ...).
pub(crate) fn is_camera_key(key: &str) -> bool {
    camera_index(key).is_some()
}

fn camera_index(key: &str) -> Option<usize> {
    let digits = key.strip_prefix("cam")?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

pub(crate) fn read(document: &Value, fields: Fields) -> Result<Vec<RigCamera>, CalibrationError> {
    let map = fields.map(document, "")?;
    let mut named: Vec<(usize, &str, &Value)> = map
        .as_mapping()
        .into_iter()
        .flatten()
        .filter_map(|(key, value)| {
            let key = key.as_str()?;
            Some((camera_index(key)?, key, value))
        })
        .collect();
    named.sort_by_key(|(index, _, _)| *index);
    let mut cameras: Vec<RigCamera> = Vec::with_capacity(named.len());
    let mut imu_is_body = false;
    for (position, (index, name, value)) in named.into_iter().enumerate() {
        // T_cn_cnm1 relates each camera to the one before it, so the numbering must not skip.
        if index != position {
            return Err(fields.bad(
                name,
                "cameras numbered cam0, cam1, ... without gaps",
                format!("`{name}` after {position} camera(s)"),
            ));
        }
        let camera = fields.map(value, name)?;
        let params = intrinsics(camera, name, fields)?;
        let imu = fields.optional(camera, "T_cam_imu");
        // Without T_cam_imu on cam0 the body frame is cam0; a later camera's IMU pose would be
        // in another frame.
        if imu.is_some() && position > 0 && !imu_is_body {
            return Err(fields.bad(
                &join(name, "T_cam_imu"),
                "T_cam_imu on cam0 too (or on no camera)",
                "T_cam_imu on this camera but not on cam0".to_owned(),
            ));
        }
        if position == 0 {
            imu_is_body = imu.is_some();
        }
        let body_from_camera = if let Some(t) = imu {
            fields.transform(t, &join(name, "T_cam_imu"))?.inverse()
        } else if let Some(previous) = cameras.last() {
            let t = fields.require(
                camera,
                name,
                "T_cn_cnm1",
                "the 4x4 transform from the previous camera to this one (or T_cam_imu)",
            )?;
            let camera_from_previous = fields.transform(t, &join(name, "T_cn_cnm1"))?;
            previous.body_from_camera.unwrap_or(DAffine3::IDENTITY) * camera_from_previous.inverse()
        } else {
            DAffine3::IDENTITY
        };
        cameras.push(fields.camera(name, params, Some(body_from_camera))?);
    }
    Ok(cameras)
}

fn intrinsics(
    camera: &Value,
    name: &str,
    fields: Fields,
) -> Result<KannalaBrandtParams, CalibrationError> {
    let field = |key: &str| join(name, key);
    let model_field = field("camera_model");
    let model = fields.string(
        fields.require(
            camera,
            name,
            "camera_model",
            "a camera model such as `pinhole`",
        )?,
        &model_field,
    )?;
    let distortion_field = field("distortion_model");
    let distortion = fields
        .optional(camera, "distortion_model")
        .map(|v| fields.string(v, &distortion_field))
        .transpose()?;
    if model.eq_ignore_ascii_case(PINHOLE) {
        let distortion = distortion.ok_or_else(|| {
            fields.missing(
                &distortion_field,
                "`equidistant` with camera_model `pinhole`",
            )
        })?;
        fields.require_kannala_brandt(distortion, &distortion_field)?;
    } else {
        fields.require_kannala_brandt(model, &model_field)?;
        if let Some(distortion) = distortion {
            fields.require_kannala_brandt(distortion, &distortion_field)?;
        }
    }
    let [fx, fy, cx, cy] = fields.numbers(
        fields.require(camera, name, "intrinsics", "[fx, fy, cx, cy] in pixels")?,
        &field("intrinsics"),
        "[fx, fy, cx, cy] in pixels",
    )?;
    let k = fields.numbers(
        fields.require(camera, name, "distortion_coeffs", "[k1, k2, k3, k4]")?,
        &field("distortion_coeffs"),
        "[k1, k2, k3, k4]",
    )?;
    let (width, height) = fields.resolution(
        fields.require(camera, name, "resolution", "[width, height] in pixels")?,
        &field("resolution"),
    )?;
    Ok(KannalaBrandtParams {
        fx,
        fy,
        cx,
        cy,
        k,
        width,
        height,
    })
}

#[cfg(test)]
mod tests {
    use std::fmt::Write as _;

    use super::*;

    #[test]
    fn camera_keys_are_cam_and_digits() {
        assert_eq!(camera_index("cam0"), Some(0));
        assert_eq!(camera_index("cam12"), Some(12));
        for key in ["cam", "cam-1", "camera0", "cam0a", "imu0"] {
            assert_eq!(camera_index(key), None, "{key}");
        }
    }

    #[test]
    fn cameras_are_ordered_by_number_not_by_text() {
        let mut text = String::new();
        for index in [10, 2, 0, 1, 3, 4, 5, 6, 7, 8, 9] {
            write!(
                text,
                "cam{index}:\n  camera_model: pinhole\n  distortion_model: equidistant\n  \
                 intrinsics: [300, 300, 320, 200]\n  distortion_coeffs: [0, 0, 0, 0]\n  \
                 resolution: [640, 400]\n  T_cam_imu: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
            )
            .expect("writing to a String cannot fail");
        }
        let document: Value = yaml_serde::from_str(&text).expect("test YAML parses");
        let cameras = read(&document, Fields::new(std::path::Path::new("c.yaml"))).expect("reads");
        let names: Vec<_> = cameras.iter().map(|c| c.name.clone()).collect();
        let expected: Vec<_> = (0..=10).map(|i| format!("cam{i}")).collect();
        assert_eq!(names, expected);
    }
}
