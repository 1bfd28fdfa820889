//! Calibration import: every format's sample file read with the expected numbers and poses, the
//! same camera equal across formats, and every kind of bad input refused with a useful error.

use std::path::{Path, PathBuf};

use approx::assert_abs_diff_eq;
use fisheye_depth::calibration::{self, CalibrationError, CalibrationFormat, Rig, RigCamera};
use fisheye_depth::camera::{CameraError, KannalaBrandtParams};
use fisheye_depth::config::Config;
use glam::{DAffine3, DQuat, DVec3};

/// Poses built from a quaternion and from a matrix of the same rotation agree to this.
const POSE_TOLERANCE: f64 = 1e-12;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/calibration")
        .join(name)
}

fn fixture_text(name: &str) -> String {
    std::fs::read_to_string(fixture(name)).expect("fixture is readable")
}

fn load(name: &str) -> Rig {
    let path = fixture(name);
    calibration::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn pose(camera: &RigCamera) -> DAffine3 {
    camera.body_from_camera.expect("the format gives a pose")
}

fn assert_pose_eq(actual: DAffine3, expected: DAffine3, tolerance: f64) {
    let a = actual.to_cols_array();
    let e = expected.to_cols_array();
    for (a, e) in a.iter().zip(e) {
        assert_abs_diff_eq!(*a, e, epsilon = tolerance);
    }
}

/// Glasses rig, cam0 (configs/glasses.toml).
fn glasses_cam0() -> KannalaBrandtParams {
    KannalaBrandtParams {
        fx: 281.36,
        fy: 281.12,
        cx: 318.67,
        cy: 201.54,
        k: [-0.0112, 0.0043, -0.0021, 0.00031],
        width: 640,
        height: 400,
    }
}

/// TUM VI cam0 at 512x512, from the dataset's equidistant calibration (digits as published).
#[allow(clippy::unreadable_literal)]
fn tum_vi_cam0() -> KannalaBrandtParams {
    KannalaBrandtParams {
        fx: 190.97847715128717,
        fy: 190.9733070521226,
        cx: 254.93170605935475,
        cy: 256.8974428996504,
        k: [
            0.0034823894022493434,
            0.0007150348452162257,
            -0.0020532361418706202,
            0.00020293673591811182,
        ],
        width: 512,
        height: 512,
    }
}

/// TUM VI's IMU-from-cam0 pose (quaternion x, y, z, w and translation in metres).
#[allow(clippy::unreadable_literal)]
fn tum_vi_body_from_cam0() -> DAffine3 {
    let rotation = DQuat::from_xyzw(
        0.0132723165788,
        0.694725617491,
        -0.719111722761,
        0.00764801952284,
    )
    .normalize();
    DAffine3::from_rotation_translation(
        rotation,
        DVec3::new(
            0.045_365_660_725_9,
            -0.071_996_001_939_2,
            -0.044_781_807_123_9,
        ),
    )
}

/// The glasses' cameras sit 3.2 cm either side of the centre, turned 10 degrees outward.
fn glasses_body_from_camera(side: f64) -> DAffine3 {
    DAffine3::from_rotation_translation(
        DQuat::from_rotation_y(side * 10f64.to_radians()),
        DVec3::new(0.032 * side, 0.0, 0.0),
    )
}

// ---- each format read with the expected numbers ----

#[test]
fn kalibr_camchain_reads_both_cameras_and_their_poses() {
    let rig = load("kalibr_camchain.yaml");
    assert_eq!(rig.format, CalibrationFormat::KalibrCamchain);
    let names: Vec<_> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["cam0", "cam1"]);
    assert_eq!(*rig.cameras[0].model.params(), glasses_cam0());
    let cam1 = KannalaBrandtParams {
        fx: 280.94,
        fy: 280.81,
        cx: 321.08,
        cy: 198.87,
        k: [-0.0109, 0.0039, -0.0019, 0.00028],
        ..glasses_cam0()
    };
    assert_eq!(*rig.cameras[1].model.params(), cam1);
    assert_pose_eq(pose(&rig.cameras[0]), glasses_body_from_camera(-1.0), 1e-15);
    assert_pose_eq(pose(&rig.cameras[1]), glasses_body_from_camera(1.0), 1e-15);
    // The right camera looks 10 degrees to the right of the body's forward axis.
    let forward = pose(&rig.cameras[1]).transform_vector3(DVec3::Z);
    assert_abs_diff_eq!(forward.x, 10f64.to_radians().sin(), epsilon = 1e-15);
    assert_abs_diff_eq!(pose(&rig.cameras[1]).translation.x, 0.032, epsilon = 1e-15);
}

#[test]
fn kalibr_camchain_without_imu_chains_camera_to_camera_transforms() {
    // Drop every T_cam_imu block (its four row lines follow the key).
    let text = fixture_text("kalibr_camchain.yaml");
    let mut kept = Vec::new();
    let mut skip = 0;
    for line in text.lines() {
        if line.trim() == "T_cam_imu:" {
            skip = 4;
            continue;
        }
        if skip > 0 {
            skip -= 1;
            continue;
        }
        kept.push(line);
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("camchain.yaml");
    std::fs::write(&path, kept.join("\n")).expect("write");
    let rig = calibration::load(&path).expect("camchain without IMU loads");
    assert_eq!(pose(&rig.cameras[0]), DAffine3::IDENTITY);
    // cam0 is the body frame, so cam1's pose is cam0_from_cam1 of the glasses rig.
    let expected = glasses_body_from_camera(-1.0).inverse() * glasses_body_from_camera(1.0);
    assert_pose_eq(pose(&rig.cameras[1]), expected, 1e-15);
    assert_abs_diff_eq!(
        pose(&rig.cameras[1]).translation.length(),
        0.064,
        epsilon = 1e-15
    );
}

#[test]
fn euroc_sensor_yaml_reads_tum_vi_cam0_and_t_bs() {
    let rig = load("tum-vi/mav0/cam0/sensor.yaml");
    assert_eq!(rig.format, CalibrationFormat::EurocSensor);
    assert_eq!(rig.cameras.len(), 1);
    assert_eq!(rig.cameras[0].name, "cam0");
    assert_eq!(*rig.cameras[0].model.params(), tum_vi_cam0());
    assert_pose_eq(
        pose(&rig.cameras[0]),
        tum_vi_body_from_cam0(),
        POSE_TOLERANCE,
    );
    // TUM VI's cam0 looks along the IMU's -y axis.
    let forward = pose(&rig.cameras[0]).transform_vector3(DVec3::Z);
    assert!(forward.y < -0.99, "{forward}");
}

#[test]
fn euroc_camera_is_named_after_its_folder() {
    let dir = tempfile::tempdir().expect("temp dir");
    let folder = dir.path().join("mav0/cam1");
    std::fs::create_dir_all(&folder).expect("mkdir");
    let path = folder.join("sensor.yaml");
    std::fs::write(&path, fixture_text("tum-vi/mav0/cam0/sensor.yaml")).expect("write");
    let rig = calibration::load(&path).expect("loads");
    assert_eq!(rig.cameras[0].name, "cam1");
}

#[test]
fn opencv_filestorage_yaml_with_yaml_1_0_header_and_matrix_tags() {
    let text = fixture_text("opencv_fisheye.yaml");
    assert!(text.starts_with("%YAML:1.0") && text.contains("!!opencv-matrix"));
    let rig = load("opencv_fisheye.yaml");
    assert_eq!(rig.format, CalibrationFormat::OpencvYaml);
    assert_eq!(rig.cameras[0].name, "cam0");
    assert_eq!(*rig.cameras[0].model.params(), glasses_cam0());
    assert_eq!(rig.cameras[0].body_from_camera, None);
}

#[test]
fn opencv_yaml_1_2_header_as_opencv_5_writes_it() {
    let text = fixture_text("opencv_fisheye.yaml").replace("%YAML:1.0", "%YAML 1.2");
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("fisheye.yml");
    std::fs::write(&path, text).expect("write");
    let rig = calibration::load(&path).expect("loads");
    assert_eq!(*rig.cameras[0].model.params(), glasses_cam0());
}

#[test]
fn opencv_yaml_without_header_or_tags() {
    let text = fixture_text("opencv_plain.yaml");
    assert!(!text.lines().any(|l| l.starts_with("%YAML")) && !text.contains("!!"));
    let rig = load("opencv_plain.yaml");
    assert_eq!(rig.format, CalibrationFormat::OpencvYaml);
    assert_eq!(*rig.cameras[0].model.params(), glasses_cam0());
}

#[test]
fn ros_camera_info_reads_the_named_camera() {
    let rig = load("ros_camera_info.yaml");
    assert_eq!(rig.format, CalibrationFormat::RosCameraInfo);
    assert_eq!(rig.cameras[0].name, "glasses_left");
    assert_eq!(*rig.cameras[0].model.params(), glasses_cam0());
}

#[test]
fn basalt_json_reads_kb4_cameras_and_quaternion_poses() {
    let rig = load("basalt_tumvi.json");
    assert_eq!(rig.format, CalibrationFormat::BasaltJson);
    let names: Vec<_> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["cam0", "cam1"]);
    assert_eq!(*rig.cameras[0].model.params(), tum_vi_cam0());
    assert_pose_eq(
        pose(&rig.cameras[0]),
        tum_vi_body_from_cam0(),
        POSE_TOLERANCE,
    );
    // The TUM VI cameras sit about 10 cm apart.
    let baseline = pose(&rig.cameras[1]).translation - pose(&rig.cameras[0]).translation;
    assert_abs_diff_eq!(baseline.length(), 0.1012, epsilon = 1e-3);
}

/// The glasses rig of the config fixture, read the way configs are read.
fn config_cameras(name: &str) -> Vec<RigCamera> {
    Config::load(&fixture(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .cameras
}

#[test]
fn a_config_is_not_a_calibration_whatever_its_name() {
    assert_eq!(
        *config_cameras("glasses.toml")[0].model.params(),
        glasses_cam0()
    );
    let text = fixture_text("glasses.toml");
    for name in ["rig.toml", "rig.TOML", "rig.yaml", "rig"] {
        let (error, message, _) = reject(name, &text);
        assert!(
            matches!(error, CalibrationError::IsConfig { .. }),
            "{name}: {error:?}"
        );
        assert_mentions(&message, &["config", "Kalibr"]);
    }
}

#[test]
fn a_config_naming_itself_or_a_cycle_of_configs_is_refused_not_followed() {
    let dir = tempfile::tempdir().expect("temp dir");
    let camera = "[[camera]]\nname = \"cam0\"\ncalibration-file = \"{}\"\n";
    // Itself, under an upper-case extension (once a stack overflow), and two that name each other.
    let own = dir.path().join("rig.TOML");
    std::fs::write(&own, camera.replace("{}", "rig.TOML")).expect("write");
    let a = dir.path().join("a.toml");
    let b = dir.path().join("b.cfg");
    std::fs::write(&a, camera.replace("{}", "b.cfg")).expect("write");
    std::fs::write(&b, camera.replace("{}", "a.toml")).expect("write");
    for path in [&own, &a] {
        let error = Config::load(path).expect_err("refused");
        let message = fisheye_depth::errors::chain(&error).to_string();
        assert_mentions(&message, &["calibration-file", "not a calibration file"]);
    }
}

#[test]
fn euroc_sensor_yaml_with_the_opencv_yaml_header_is_read_by_its_keys() {
    let text = fixture_text("tum-vi/mav0/cam0/sensor.yaml");
    assert!(
        !text.starts_with("%YAML"),
        "the fixture has no header of its own"
    );
    let dir = tempfile::tempdir().expect("temp dir");
    let folder = dir.path().join("mav0/cam0");
    std::fs::create_dir_all(&folder).expect("mkdir");
    let path = folder.join("sensor.yaml");
    std::fs::write(&path, format!("%YAML:1.0\n---\n{text}")).expect("write");
    let rig = calibration::load(&path).expect("loads");
    assert_eq!(rig.format, CalibrationFormat::EurocSensor);
    assert_eq!(*rig.cameras[0].model.params(), tum_vi_cam0());
}

#[test]
fn json_is_recognised_by_its_content_under_any_name() {
    let text = fixture_text("basalt_tumvi.json");
    let dir = tempfile::tempdir().expect("temp dir");
    for name in ["calib.JSON", "calib.yaml", "calib"] {
        let path = dir.path().join(name);
        std::fs::write(&path, &text).expect("write");
        let rig = calibration::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(rig.format, CalibrationFormat::BasaltJson, "{name}");
    }
}

#[test]
fn load_with_format_skips_detection() {
    let rig = calibration::load_with_format(
        &fixture("ros_camera_info.yaml"),
        CalibrationFormat::RosCameraInfo,
    )
    .expect("loads");
    assert_eq!(rig.cameras[0].name, "glasses_left");
    let error = calibration::load_with_format(
        &fixture("ros_camera_info.yaml"),
        CalibrationFormat::KalibrCamchain,
    )
    .expect_err("not a camchain");
    assert!(
        matches!(error, CalibrationError::NoCamera { .. }),
        "{error}"
    );
}

// ---- the same camera in different formats ----

#[test]
fn same_glasses_camera_is_equal_in_every_format() {
    let reference = config_cameras("glasses.toml")[0].clone();
    for name in [
        "kalibr_camchain.yaml",
        "opencv_fisheye.yaml",
        "opencv_plain.yaml",
        "ros_camera_info.yaml",
    ] {
        let camera = &load(name).cameras[0];
        assert_eq!(camera.model, reference.model, "{name}");
    }
    let kalibr = &load("kalibr_camchain.yaml").cameras;
    let toml = &config_cameras("glasses.toml");
    for (k, t) in kalibr.iter().zip(toml) {
        assert_eq!(k.model, t.model);
        assert_pose_eq(pose(k), pose(t), 1e-15);
    }
}

#[test]
fn same_tum_vi_camera_is_equal_in_euroc_and_basalt() {
    let euroc = &load("tum-vi/mav0/cam0/sensor.yaml").cameras[0];
    let basalt = &load("basalt_tumvi.json").cameras[0];
    assert_eq!(euroc.model, basalt.model);
    assert_pose_eq(pose(euroc), pose(basalt), POSE_TOLERANCE);
}

// ---- bad input ----

/// Writes `text` to a file called `name` and returns the load error with its message.
fn reject(name: &str, text: &str) -> (CalibrationError, String, PathBuf) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join(name);
    std::fs::write(&path, text).expect("write");
    let error = match calibration::load(&path) {
        Ok(rig) => panic!("{name} loaded {} camera(s)", rig.cameras.len()),
        Err(error) => error,
    };
    // The whole chain: the file at the top, the camera's own problem in the cause.
    let message = fisheye_depth::errors::chain(&error).to_string();
    assert!(
        message.contains(&path.display().to_string()),
        "message does not name the file: {message}"
    );
    // Keep the directory alive only as long as needed: the path is reported, not reopened.
    (error, message, path)
}

fn assert_mentions(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(message.contains(part), "`{part}` missing from: {message}");
    }
}

fn kalibr_with(from: &str, to: &str) -> String {
    let text = fixture_text("kalibr_camchain.yaml");
    assert!(text.contains(from), "fixture lacks {from}");
    text.replacen(from, to, 1)
}

#[test]
fn yaml_syntax_error_names_the_line() {
    let (error, message, _) = reject(
        "c.yaml",
        &kalibr_with("resolution: [640, 400]", "resolution: [640, 400"),
    );
    assert!(
        matches!(error, CalibrationError::Syntax { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["YAML", "line"]);
}

#[test]
fn opencv_syntax_error_keeps_the_files_line_numbers() {
    let text = fixture_text("opencv_fisheye.yaml").replace("rows: 4", "rows: [4");
    let (error, message, _) = reject("o.yaml", &text);
    assert!(
        matches!(error, CalibrationError::Syntax { .. }),
        "{error:?}"
    );
    let line = text
        .lines()
        .position(|l| l.contains("rows: [4"))
        .expect("edited line")
        + 1;
    // The parser reports the error on the edited line or the one after it (where it gave up).
    assert!(
        message.contains(&format!("line {line}"))
            || message.contains(&format!("line {}", line + 1)),
        "{message}"
    );
}

#[test]
fn json_syntax_error_names_the_line() {
    let text = fixture_text("basalt_tumvi.json").replacen("\"fx\":", "\"fx\"", 1);
    let (error, message, _) = reject("calib.json", &text);
    assert!(
        matches!(error, CalibrationError::Syntax { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["JSON", "line"]);
}

#[test]
fn missing_field_is_named() {
    let (error, message, _) = reject(
        "c.yaml",
        &kalibr_with("  intrinsics: [281.36, 281.12, 318.67, 201.54]\n", ""),
    );
    assert!(
        matches!(error, CalibrationError::MissingField { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["cam0.intrinsics", "fx, fy, cx, cy"]);
}

#[test]
fn intrinsics_with_three_numbers_is_a_bad_field() {
    let (error, message, _) = reject(
        "c.yaml",
        &kalibr_with(
            "[281.36, 281.12, 318.67, 201.54]",
            "[281.36, 281.12, 318.67]",
        ),
    );
    assert!(
        matches!(error, CalibrationError::BadField { .. }),
        "{error:?}"
    );
    assert_mentions(
        &message,
        &["cam0.intrinsics", "[fx, fy, cx, cy]", "3 number(s)"],
    );
}

#[test]
fn wrong_type_is_a_bad_field() {
    let (error, message, _) = reject(
        "c.yaml",
        &kalibr_with("resolution: [640, 400]", "resolution: 640"),
    );
    assert!(
        matches!(error, CalibrationError::BadField { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["cam0.resolution", "[width, height]", "640"]);
}

#[test]
fn nan_and_infinity_are_refused_with_the_field() {
    let (error, message, _) = reject("c.yaml", &kalibr_with("[281.36, 281.12", "[.nan, 281.12"));
    assert!(
        matches!(error, CalibrationError::BadField { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["cam0.intrinsics[0]", "finite number", "NaN"]);

    let text =
        fixture_text("tum-vi/mav0/cam0/sensor.yaml").replace("[0.0034823894022493434,", "[.inf,");
    let (error, message, _) = reject("sensor.yaml", &text);
    assert!(
        matches!(error, CalibrationError::BadField { .. }),
        "{error:?}"
    );
    assert_mentions(
        &message,
        &["distortion_coefficients[0]", "finite number", "inf"],
    );

    // OpenCV writes NaN as `.Nan`, which YAML 1.2 reads as a string.
    let text = fixture_text("opencv_fisheye.yaml").replace("[ 281.36000000000001,", "[ .Nan,");
    let (error, message, _) = reject("o.yaml", &text);
    assert!(
        matches!(error, CalibrationError::BadField { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["K.data[0]", "finite number", "NaN"]);
}

#[test]
fn non_positive_focal_length_is_an_invalid_camera() {
    let (error, message, _) = reject(
        "c.yaml",
        &kalibr_with("[281.36, 281.12", "[-281.36, 281.12"),
    );
    assert!(
        matches!(
            error,
            CalibrationError::InvalidCamera {
                error: CameraError::NonPositiveFocalLength { field: "fx", .. },
                ..
            }
        ),
        "{error:?}"
    );
    assert_mentions(&message, &["camera `cam0`", "fx"]);
    // The camera's problem is the cause, said once: the top message names the file and camera.
    let cause = std::error::Error::source(&error).expect("the camera error as the source");
    assert!(cause.to_string().contains("fx"), "{cause}");
    assert!(!error.to_string().contains(&cause.to_string()), "{error}");
}

#[test]
fn principal_point_outside_the_image_is_an_invalid_camera() {
    let text = fixture_text("ros_camera_info.yaml").replace("318.67", "918.67");
    let (error, message, _) = reject("ros.yaml", &text);
    assert!(
        matches!(
            error,
            CalibrationError::InvalidCamera {
                error: CameraError::PrincipalPointOutsideImage { .. },
                ..
            }
        ),
        "{error:?}"
    );
    assert_mentions(&message, &["camera `glasses_left`", "principal point"]);
}

#[test]
fn distortion_that_folds_inside_the_image_is_an_invalid_camera() {
    let (error, message, _) = reject(
        "c.yaml",
        &kalibr_with(
            "[-0.0112, 0.0043, -0.0021, 0.00031]",
            "[-0.5, 0.0, 0.0, 0.0]",
        ),
    );
    assert!(
        matches!(
            error,
            CalibrationError::InvalidCamera {
                error: CameraError::FoldsInsideImage { .. },
                ..
            }
        ),
        "{error:?}"
    );
    assert_mentions(&message, &["camera `cam0`", "folds"]);
}

#[test]
fn other_camera_models_are_unsupported_with_the_field() {
    let cases: Vec<(&str, String, &str, &str)> = vec![
        (
            "c.yaml",
            kalibr_with("camera_model: pinhole", "camera_model: ds"),
            "cam0.camera_model",
            "ds",
        ),
        (
            "c.yaml",
            kalibr_with("distortion_model: equidistant", "distortion_model: radtan"),
            "cam0.distortion_model",
            "radtan",
        ),
        (
            "sensor.yaml",
            fixture_text("tum-vi/mav0/cam0/sensor.yaml").replace(
                "distortion_model: equidistant",
                "distortion_model: radial-tangential",
            ),
            "distortion_model",
            "radial-tangential",
        ),
        (
            "ros.yaml",
            fixture_text("ros_camera_info.yaml").replace(
                "distortion_model: equidistant",
                "distortion_model: plumb_bob",
            ),
            "distortion_model",
            "plumb_bob",
        ),
        (
            "calib.json",
            fixture_text("basalt_tumvi.json").replacen("\"kb4\"", "\"eucm\"", 1),
            "value0.intrinsics[0].camera_type",
            "eucm",
        ),
        (
            "o.yaml",
            fixture_text("opencv_plain.yaml").replace("0.00031]", "0.00031, 0.0]"),
            "distortion_coefficients",
            "radial-tangential",
        ),
    ];
    for (name, text, field, model) in cases {
        let (error, message, _) = reject(name, &text);
        assert!(
            matches!(error, CalibrationError::UnsupportedModel { .. }),
            "{error:?}"
        );
        assert_mentions(&message, &[field, model]);
    }
}

#[test]
fn model_names_are_accepted_in_any_case() {
    let dir = tempfile::tempdir().expect("temp dir");
    for (camera_model, distortion_model) in [
        ("pinhole", "EQUIDISTANT"),
        ("Pinhole", "equi"),
        ("pinhole-equi", "equidistant"),
        ("KB4", "fisheye"),
    ] {
        let text = kalibr_with(
            "camera_model: pinhole",
            &format!("camera_model: {camera_model}"),
        )
        .replacen(
            "distortion_model: equidistant",
            &format!("distortion_model: {distortion_model}"),
            1,
        );
        let path = dir.path().join("c.yaml");
        std::fs::write(&path, text).expect("write");
        let rig = calibration::load(&path)
            .unwrap_or_else(|e| panic!("{camera_model} + {distortion_model}: {e}"));
        assert_eq!(*rig.cameras[0].model.params(), glasses_cam0());
    }
}

#[test]
fn opencv_without_image_size_names_the_field() {
    let text = fixture_text("opencv_fisheye.yaml")
        .replace("image_width: 640\n", "")
        .replace("image_height: 400\n", "");
    let (error, message, _) = reject("o.yaml", &text);
    assert!(
        matches!(error, CalibrationError::MissingField { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["image_width", "image size"]);
}

#[test]
fn non_rigid_transform_and_non_unit_quaternion_are_refused() {
    let text = fixture_text("tum-vi/mav0/cam0/sensor.yaml").replace("data: [", "data: [2.0, ");
    let (error, message, _) = reject("sensor.yaml", &text);
    assert!(
        matches!(error, CalibrationError::BadField { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["T_BS", "4x4"]);

    let mut json: serde_json::Value =
        serde_json::from_str(&fixture_text("basalt_tumvi.json")).expect("fixture is JSON");
    json["value0"]["T_imu_cam"][0]["qw"] = serde_json::json!(1.5);
    let text = serde_json::to_string_pretty(&json).expect("serialises");
    let (error, message, _) = reject("calib.json", &text);
    assert!(
        matches!(error, CalibrationError::BadField { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["value0.T_imu_cam[0]", "unit quaternion"]);
}

#[test]
fn kalibr_imu_pose_on_a_later_camera_only_is_refused() {
    let text = fixture_text("kalibr_camchain.yaml");
    let (head, tail) = text.split_at(text.find("cam1:").expect("cam1"));
    let mut lines: Vec<&str> = head.lines().collect();
    let start = lines
        .iter()
        .position(|l| l.trim() == "T_cam_imu:")
        .expect("cam0 T_cam_imu");
    lines.drain(start..start + 5);
    let (error, message, _) = reject("c.yaml", &format!("{}\n{tail}", lines.join("\n")));
    assert!(
        matches!(error, CalibrationError::BadField { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["cam1.T_cam_imu", "cam0"]);
}

#[test]
fn basalt_json_under_a_yaml_name_is_detected() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("calib.yaml");
    std::fs::write(&path, fixture_text("basalt_tumvi.json")).expect("write");
    let rig = calibration::load(&path).expect("loads");
    assert_eq!(rig.format, CalibrationFormat::BasaltJson);
    assert_eq!(rig.cameras.len(), 2);
}

#[test]
fn empty_and_comment_only_files_are_refused() {
    for text in ["", "\n  \n", "# nothing here\n"] {
        let (error, message, _) = reject("c.yaml", text);
        assert!(matches!(error, CalibrationError::Empty { .. }), "{error:?}");
        assert_mentions(&message, &["empty", "Kalibr"]);
    }
}

#[test]
fn a_file_of_no_known_format_is_refused() {
    let (error, message, _) = reject("c.yaml", "width: 640\nheight: 400\n");
    assert!(
        matches!(error, CalibrationError::UnknownFormat { .. }),
        "{error:?}"
    );
    assert_mentions(&message, &["width", "height"]);
    let (error, _, _) = reject("c.yaml", "- 1\n- 2\n");
    assert!(
        matches!(error, CalibrationError::UnknownFormat { .. }),
        "{error:?}"
    );
}

#[test]
fn missing_file_is_an_io_error_naming_it() {
    let path = fixture("no-such-file.yaml");
    let error = calibration::load(&path).expect_err("missing");
    assert!(matches!(error, CalibrationError::Io { .. }), "{error:?}");
    assert!(error.to_string().contains("no-such-file.yaml"));
}

// ---- the commands that read calibrations ----

fn run_binary(args: &[&std::ffi::OsStr]) -> (bool, String, String) {
    let output = crate::common::binary()
        .args(args)
        .output()
        .expect("fisheye-depth runs");
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn calib_check_reads_calibrations_and_the_cameras_of_a_config() {
    let config = crate::common::repo_path("configs/glasses.toml");
    let (ok, stdout, stderr) =
        run_binary(&["calib".as_ref(), "check".as_ref(), config.as_os_str()]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("fisheye-depth config, 2 camera(s)"),
        "{stdout}"
    );
    let kalibr = fixture("kalibr_camchain.yaml");
    let (ok, stdout, stderr) =
        run_binary(&["calib".as_ref(), "check".as_ref(), kalibr.as_os_str()]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("Kalibr camchain YAML"), "{stdout}");
}

#[test]
fn calib_check_refuses_a_four_billion_pixel_camera_at_once() {
    let text = fixture_text("ros_camera_info.yaml");
    assert!(
        text.starts_with("image_width: 640\n"),
        "the fixture's first line"
    );
    let huge = text.replacen("image_width: 640", "image_width: 4000000000", 1);
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("huge.yaml");
    std::fs::write(&path, huge).expect("write");
    let (ok, _, stderr) = run_binary(&["calib".as_ref(), "check".as_ref(), path.as_os_str()]);
    assert!(!ok);
    // The refusal names the camera's bound, which `camera` checks before any per-pixel table
    // is built: the bound is the event this waits for, no clock is read.
    assert_mentions(&stderr, &["huge.yaml", "4000000000", "16384"]);
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn cloud_takes_a_config_or_a_calibration_and_a_named_depth_kind() {
    let dir = tempfile::tempdir().expect("temp dir");
    let depth = dir.path().join("depth.npy");
    fisheye_depth::npy::write_f32(&depth, &[400, 640], &vec![2.0f32; 640 * 400]).expect("npy");
    let config = crate::common::repo_path("configs/synthetic.toml");
    for kind in ["z", "range"] {
        let out = dir.path().join(format!("{kind}.npy"));
        let args: [&std::ffi::OsStr; 9] = [
            "cloud".as_ref(),
            "--calib".as_ref(),
            config.as_os_str(),
            "--depth".as_ref(),
            depth.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--depth-kind".as_ref(),
            kind.as_ref(),
        ];
        let (ok, _, stderr) = run_binary(&args);
        assert!(ok, "{kind}: {stderr}");
        assert!(out.exists());
    }
    let (ok, _, stderr) = run_binary(&[
        "cloud".as_ref(),
        "--calib".as_ref(),
        config.as_os_str(),
        "--depth".as_ref(),
        depth.as_os_str(),
        "--out".as_ref(),
        dir.path().join("x.npy").as_os_str(),
        "--depth-kind".as_ref(),
        "depth".as_ref(),
    ]);
    assert!(!ok);
    assert_mentions(&stderr, &["depth-kind", "z", "range"]);
}
