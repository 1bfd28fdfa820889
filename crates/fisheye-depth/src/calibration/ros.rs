//! ROS `camera_info` YAML (as `camera_calibration` writes it) with the `equidistant` model.

use yaml_serde::Value;

use super::fields::Fields;
use super::opencv::pinhole_from_k;
use super::{CalibrationError, RigCamera};
use crate::camera::KannalaBrandtParams;

const K_EXPECTED: &str = "a 3x3 camera matrix {rows: 3, cols: 3, data: [9 numbers]}";
const D_EXPECTED: &str = "the 4 equidistant coefficients {rows: 1, cols: 4, data: [k1..k4]}";

pub(crate) fn read(document: &Value, fields: Fields) -> Result<Vec<RigCamera>, CalibrationError> {
    let doc = fields.map(document, "")?;
    let model = fields.string(
        fields.require(doc, "", "distortion_model", "`equidistant`")?,
        "distortion_model",
    )?;
    fields.require_kannala_brandt(model, "distortion_model")?;
    let k = fields.matrix(
        fields.require(doc, "", "camera_matrix", K_EXPECTED)?,
        "camera_matrix",
        (3, 3),
        false,
        K_EXPECTED,
    )?;
    let (fx, fy, cx, cy) = pinhole_from_k(&k, "camera_matrix", fields)?;
    let d = fields.matrix(
        fields.require(doc, "", "distortion_coefficients", D_EXPECTED)?,
        "distortion_coefficients",
        (1, 4),
        true,
        D_EXPECTED,
    )?;
    let k = <[f64; 4]>::try_from(d.as_slice()).map_err(|_| {
        fields.bad(
            "distortion_coefficients",
            D_EXPECTED,
            format!("{} value(s)", d.len()),
        )
    })?;
    let width = fields.size(
        fields.require(doc, "", "image_width", "the image width in pixels")?,
        "image_width",
    )?;
    let height = fields.size(
        fields.require(doc, "", "image_height", "the image height in pixels")?,
        "image_height",
    )?;
    let name = match fields.optional(doc, "camera_name") {
        Some(name) => fields.string(name, "camera_name")?.to_owned(),
        None => "cam0".to_owned(),
    };
    let params = KannalaBrandtParams {
        fx,
        fy,
        cx,
        cy,
        k,
        width,
        height,
    };
    Ok(vec![fields.camera(&name, params, None)?])
}
