//! Basalt calibration JSON: `{"value0": {"T_imu_cam": [...], "intrinsics": [...], "resolution":
//! [...], ...}}` with `kb4` cameras, named `cam0`, `cam1`, ... in order.

use glam::{DAffine3, DVec3};
use yaml_serde::Value;

use super::fields::{join, Fields};
use super::{CalibrationError, RigCamera};
use crate::camera::KannalaBrandtParams;

const POSE_EXPECTED: &str = "a list of poses {px, py, pz, qx, qy, qz, qw}, one per camera";
const INTRINSICS_EXPECTED: &str =
    "a list of {camera_type: \"kb4\", intrinsics: {fx, fy, cx, cy, k1, k2, k3, k4}}";
const RESOLUTION_EXPECTED: &str = "a list of [width, height], one per camera";

pub(crate) fn read(document: &Value, fields: Fields) -> Result<Vec<RigCamera>, CalibrationError> {
    let root = fields.map(
        fields.require(document, "", "value0", "the calibration object")?,
        "value0",
    )?;
    let list = |key: &str, expected: &'static str| -> Result<&Vec<Value>, CalibrationError> {
        let value = fields.require(root, "value0", key, expected)?;
        value.as_sequence().ok_or_else(|| {
            fields.bad(
                &join("value0", key),
                expected,
                super::fields::describe(value),
            )
        })
    };
    let poses = list("T_imu_cam", POSE_EXPECTED)?;
    let intrinsics = list("intrinsics", INTRINSICS_EXPECTED)?;
    let resolutions = list("resolution", RESOLUTION_EXPECTED)?;
    for (key, length, expected) in [
        ("T_imu_cam", poses.len(), POSE_EXPECTED),
        ("resolution", resolutions.len(), RESOLUTION_EXPECTED),
    ] {
        if length != intrinsics.len() {
            return Err(fields.bad(
                &join("value0", key),
                expected,
                format!("{length} entries for {} camera(s)", intrinsics.len()),
            ));
        }
    }
    let mut cameras = Vec::with_capacity(intrinsics.len());
    for (index, ((pose, camera), resolution)) in
        poses.iter().zip(intrinsics).zip(resolutions).enumerate()
    {
        let name = format!("cam{index}");
        let camera_field = format!("value0.intrinsics[{index}]");
        let camera = fields.map(camera, &camera_field)?;
        let type_field = join(&camera_field, "camera_type");
        let camera_type = fields.string(
            fields.require(camera, &camera_field, "camera_type", "`kb4`")?,
            &type_field,
        )?;
        fields.require_kannala_brandt(camera_type, &type_field)?;
        let values_field = join(&camera_field, "intrinsics");
        let values = fields.map(
            fields.require(
                camera,
                &camera_field,
                "intrinsics",
                "{fx, fy, cx, cy, k1, k2, k3, k4}",
            )?,
            &values_field,
        )?;
        let number = |key: &str| -> Result<f64, CalibrationError> {
            let value = fields.require(values, &values_field, key, "a number")?;
            fields.number(value, &join(&values_field, key))
        };
        let (width, height) =
            fields.resolution(resolution, &format!("value0.resolution[{index}]"))?;
        let params = KannalaBrandtParams {
            fx: number("fx")?,
            fy: number("fy")?,
            cx: number("cx")?,
            cy: number("cy")?,
            k: [number("k1")?, number("k2")?, number("k3")?, number("k4")?],
            width,
            height,
        };
        let body_from_camera =
            imu_from_camera(pose, &format!("value0.T_imu_cam[{index}]"), fields)?;
        cameras.push(fields.camera(&name, params, Some(body_from_camera))?);
    }
    Ok(cameras)
}

fn imu_from_camera(
    pose: &Value,
    field: &str,
    fields: Fields,
) -> Result<DAffine3, CalibrationError> {
    let pose = fields.map(pose, field)?;
    let number = |key: &str| -> Result<f64, CalibrationError> {
        let value = fields.require(pose, field, key, "a number")?;
        fields.number(value, &join(field, key))
    };
    let translation = DVec3::new(number("px")?, number("py")?, number("pz")?);
    let rotation = fields.quaternion(
        [number("qx")?, number("qy")?, number("qz")?, number("qw")?],
        field,
    )?;
    Ok(DAffine3::from_rotation_translation(rotation, translation))
}
