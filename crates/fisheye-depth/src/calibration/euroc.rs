//! EuRoC / ASL `sensor.yaml` of one camera (`sensor_type: camera`, `T_BS`, `intrinsics`,
//! `distortion_coefficients`, `resolution`), as the EuRoC and TUM VI datasets ship them.

use std::path::Path;

use yaml_serde::Value;

use glam::DAffine3;

use super::fields::Fields;
use super::{CalibrationError, RigCamera};
use crate::camera::{KannalaBrandt, KannalaBrandtParams};

/// The `sensor.yaml` of one camera as EuRoC and TUM VI ship it (what [`read`] reads back):
/// `T_BS` is the camera's pose in the body frame, row-major; numbers are written in full
/// (`{:?}`), so they read back bit for bit.
pub fn sensor_yaml(
    model: &KannalaBrandt,
    body_from_camera: &DAffine3,
    rate_hz: u64,
    comment: &str,
) -> String {
    let p = model.params();
    let m = body_from_camera.matrix3;
    let t = body_from_camera.translation;
    let rows = [
        [m.x_axis.x, m.y_axis.x, m.z_axis.x, t.x],
        [m.x_axis.y, m.y_axis.y, m.z_axis.y, t.y],
        [m.x_axis.z, m.y_axis.z, m.z_axis.z, t.z],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let data: Vec<String> = rows
        .iter()
        .map(|row| {
            row.iter()
                .map(|v| format!("{v:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect();
    let comment = comment.replace(['\n', '\r'], " ");
    format!(
        "# General sensor definitions.\n\
         sensor_type: camera\n\
         comment: {comment}\n\n\
         # Sensor extrinsics wrt. the body-frame.\n\
         T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\n\n\
         # Camera specific definitions.\n\
         rate_hz: {rate_hz}\n\
         resolution: [{}, {}]\n\
         camera_model: pinhole\n\
         intrinsics: [{:?}, {:?}, {:?}, {:?}]\n\
         distortion_model: equidistant\n\
         distortion_coefficients: [{:?}, {:?}, {:?}, {:?}]\n",
        data.join(",\n         "),
        p.width,
        p.height,
        p.fx,
        p.fy,
        p.cx,
        p.cy,
        p.k[0],
        p.k[1],
        p.k[2],
        p.k[3],
    )
}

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

#[cfg(test)]
mod tests {
    use glam::{DQuat, DVec3};

    use super::*;

    #[test]
    fn a_written_sensor_yaml_reads_back_bit_for_bit() {
        let model = KannalaBrandt::new(KannalaBrandtParams {
            fx: 281.36,
            fy: 281.1,
            cx: 319.3,
            cy: 200.45,
            k: [-0.0137, 0.0021, -0.000_47, 0.000_031],
            width: 640,
            height: 400,
        })
        .expect("valid lens");
        let pose = DAffine3::from_rotation_translation(
            DQuat::from_rotation_y(0.3).normalize(),
            DVec3::new(0.032, -0.001, 0.004),
        );
        let text = sensor_yaml(&model, &pose, 30, "a test\ncamera");
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("mav0/cam1/sensor.yaml");
        std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
        std::fs::write(&path, &text).expect("write");
        let rig = crate::calibration::load(&path).expect("reads back");
        assert_eq!(
            rig.format,
            crate::calibration::CalibrationFormat::EurocSensor
        );
        assert_eq!(rig.cameras[0].name, "cam1");
        assert_eq!(rig.cameras[0].model, model);
        let read = rig.cameras[0].body_from_camera.expect("T_BS");
        assert!(read.abs_diff_eq(pose, 1e-15), "{read:?}");
    }
}
