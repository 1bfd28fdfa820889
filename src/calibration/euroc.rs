//! EuRoC / ASL `sensor.yaml` of one camera (`sensor_type: camera`, `T_BS`, `intrinsics`,
//! `distortion_coefficients`, `resolution`), as the EuRoC and TUM VI datasets ship them.

use std::path::Path;

use yaml_serde::Value;

use super::fields::Fields;
use super::{CalibrationError, RigCamera};
use crate::camera::KannalaBrandtParams;

pub(crate) fn read(document: &Value, fields: Fields) -> Result<Vec<RigCamera>, CalibrationError> {
    let doc = fields.map(document, "")?;
    let sensor_type = fields.string(
        fields.require(doc, "", "sensor_type", "`camera`")?,
        "sensor_type",
    )?;
    if sensor_type != "camera" {
        return Err(fields.bad("sensor_type", "`camera`", format!("{sensor_type:?}")));
    }
    let model = fields.string(
        fields.require(
            doc,
            "",
            "camera_model",
            "`pinhole` (with equidistant distortion)",
        )?,
        "camera_model",
    )?;
    if !model.eq_ignore_ascii_case("pinhole") {
        fields.require_kannala_brandt(model, "camera_model")?;
    }
    let distortion = fields.string(
        fields.require(doc, "", "distortion_model", "`equidistant`")?,
        "distortion_model",
    )?;
    fields.require_kannala_brandt(distortion, "distortion_model")?;
    let [fx, fy, cx, cy] = fields.numbers(
        fields.require(doc, "", "intrinsics", "[fx, fy, cx, cy] in pixels")?,
        "intrinsics",
        "[fx, fy, cx, cy] in pixels",
    )?;
    let k = fields.numbers(
        fields.require(doc, "", "distortion_coefficients", "[k1, k2, k3, k4]")?,
        "distortion_coefficients",
        "[k1, k2, k3, k4]",
    )?;
    let (width, height) = fields.resolution(
        fields.require(doc, "", "resolution", "[width, height] in pixels")?,
        "resolution",
    )?;
    let body_from_camera = fields.transform(
        fields.require(
            doc,
            "",
            "T_BS",
            "the 4x4 body-from-sensor transform {cols, rows, data}",
        )?,
        "T_BS",
    )?;
    let params = KannalaBrandtParams {
        fx,
        fy,
        cx,
        cy,
        k,
        width,
        height,
    };
    let name = camera_name(fields.path);
    Ok(vec![fields.camera(
        &name,
        params,
        Some(body_from_camera),
    )?])
}

/// The dataset layout names the camera by its folder (`mav0/cam1/sensor.yaml`).
fn camera_name(path: &Path) -> String {
    path.parent()
        .and_then(Path::file_name)
        .and_then(|n| n.to_str())
        .filter(|n| super::kalibr::is_camera_key(n))
        .unwrap_or("cam0")
        .to_owned()
}
