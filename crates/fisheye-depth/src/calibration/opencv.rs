//! OpenCV FileStorage YAML as written after `cv::fisheye::calibrate`: `K` (or `camera_matrix`),
//! `D` (or `distortion_coefficients`) as `!!opencv-matrix` maps, and the image size.

use yaml_serde::Value;

use super::fields::Fields;
use super::{CalibrationError, RigCamera};
use crate::camera::KannalaBrandtParams;

const K_EXPECTED: &str = "a 3x3 camera matrix [fx, 0, cx; 0, fy, cy; 0, 0, 1]";
const D_EXPECTED: &str = "the 4 fisheye coefficients k1..k4 (1x4 or 4x1)";
/// Distortion vector lengths of OpenCV's pinhole model (`cv::calibrateCamera`).
const PINHOLE_DISTORTION_LENGTHS: [usize; 4] = [5, 8, 12, 14];

pub(crate) fn read(document: &Value, fields: Fields) -> Result<Vec<RigCamera>, CalibrationError> {
    let doc = fields.map(document, "")?;
    if let Some(model) = fields.optional(doc, "distortion_model") {
        fields.require_kannala_brandt(
            fields.string(model, "distortion_model")?,
            "distortion_model",
        )?;
    }
    let (k_value, k_field) = fields.any_of(doc, "", &["K", "camera_matrix"], K_EXPECTED)?;
    let k = fields.matrix(k_value, &k_field, (3, 3), false, K_EXPECTED)?;
    let (fx, fy, cx, cy) = pinhole_from_k(&k, &k_field, fields)?;
    let (d_value, d_field) =
        fields.any_of(doc, "", &["D", "distortion_coefficients"], D_EXPECTED)?;
    let d = distortion(d_value, &d_field, fields)?;
    let (width, height) = image_size(doc, fields)?;
    let name = match fields.optional(doc, "camera_name") {
        Some(name) => fields.string(name, "camera_name")?.to_owned(),
        None => "cam0".to_owned(),
    };
    let params = KannalaBrandtParams {
        fx,
        fy,
        cx,
        cy,
        k: d,
        width,
        height,
    };
    Ok(vec![fields.camera(&name, params, None)?])
}

/// fx, fy, cx, cy from a row-major 3x3 camera matrix, which must have no skew.
pub(crate) fn pinhole_from_k(
    k: &[f64],
    field: &str,
    fields: Fields,
) -> Result<(f64, f64, f64, f64), CalibrationError> {
    let &[fx, skew, cx, lower, fy, cy, r0, r1, r2] = k else {
        return Err(fields.bad(field, K_EXPECTED, format!("{} value(s)", k.len())));
    };
    // The camera model has no skew term; a skewed calibration would be silently wrong.
    let off_model = [skew, lower, r0, r1, r2 - 1.0];
    if off_model.iter().any(|v| v.abs() > 1e-9 * fx.abs().max(1.0)) {
        return Err(fields.bad(field, K_EXPECTED, format!("{k:?}")));
    }
    Ok((fx, fy, cx, cy))
}

fn distortion(value: &Value, field: &str, fields: Fields) -> Result<[f64; 4], CalibrationError> {
    let d = fields.number_list(
        value
            .as_mapping()
            .and_then(|m| m.get("data"))
            .unwrap_or(value),
        field,
        D_EXPECTED,
    )?;
    if PINHOLE_DISTORTION_LENGTHS.contains(&d.len()) {
        return Err(fields.unsupported(
            field,
            &format!("pinhole radial-tangential ({} coefficients)", d.len()),
        ));
    }
    let shaped = fields.matrix(value, field, (1, 4), true, D_EXPECTED)?;
    <[f64; 4]>::try_from(shaped.as_slice())
        .map_err(|_| fields.bad(field, D_EXPECTED, format!("{} value(s)", shaped.len())))
}

fn image_size(doc: &Value, fields: Fields) -> Result<(u32, u32), CalibrationError> {
    const EXPECTED: &str = "the image size: image_width and image_height (or image_size [w, h])";
    for key in ["image_size", "resolution"] {
        if let Some(size) = fields.optional(doc, key) {
            return fields.resolution(size, key);
        }
    }
    let width = fields.require(doc, "", "image_width", EXPECTED)?;
    let height = fields.require(doc, "", "image_height", EXPECTED)?;
    Ok((
        fields.size(width, "image_width")?,
        fields.size(height, "image_height")?,
    ))
}
