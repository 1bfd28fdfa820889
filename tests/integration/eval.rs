//! The evaluation against its NumPy reference (tests/golden/eval), its geometry on exact planes,
//! and `synth` followed by `eval` end to end.

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::DVec3;
use serde_json::Value;

use fisheye_depth::calibration;
use fisheye_depth::camera::RayTable;
use fisheye_depth::eval::{
    self, dataset, geometry, EvalError, EvalSettings, Selection, SequencePair,
};
use fisheye_depth::infer::DepthKind;
use fisheye_depth::npy;

use crate::common::repo_path;

/// Depth metrics and flatness: f64 throughout, so only the f32 rays differ from the reference.
const METRIC_TOLERANCE: f64 = 1e-6;
/// Angles move by about 1e-7 rad per f32 rounding of a ray: 1e-4 degrees is far above that.
const ANGLE_TOLERANCE_DEG: f64 = 1e-4;

fn golden() -> Value {
    let text = std::fs::read_to_string(repo_path("tests/golden/eval/expected.json"))
        .expect("expected.json");
    serde_json::from_str(&text).expect("JSON")
}

fn golden_settings(expected: &Value) -> EvalSettings {
    EvalSettings {
        max_depth_m: expected["max_depth"].as_f64().expect("max_depth"),
        min_surface_pixels: expected["min_surface_pixels"].as_u64().expect("min") as usize,
        min_region_pixels: expected["min_region_pixels"].as_u64().expect("min") as usize,
        min_edge_pixels: expected["min_edge_pixels"].as_u64().expect("min") as usize,
        // The golden scores z-depth on every pixel with 0 < gt (make_eval_golden.py).
        selection: Selection {
            depth_kind: DepthKind::Z,
            max_angle_deg: 180.0,
            min_depth_m: 0.0,
        },
        ..EvalSettings::default()
    }
}

fn golden_pairs() -> Vec<SequencePair> {
    ["normal", "low-light"]
        .iter()
        .map(|name| SequencePair {
            prediction: repo_path(&format!("tests/golden/eval/pred-{name}")),
            ground_truth: repo_path(&format!("tests/golden/eval/gt-{name}")),
        })
        .collect()
}

/// Compares every field of `expected` (an object) with `actual`, numbers within tolerance.
fn assert_matches(context: &str, expected: &Value, actual: &Value) {
    let Value::Object(fields) = expected else {
        panic!("{context}: expected an object");
    };
    for (name, want) in fields {
        let got = &actual[name.as_str()];
        let where_ = format!("{context}.{name}");
        match want {
            Value::Number(number) => {
                let (want, got) = (
                    number.as_f64().expect("number"),
                    got.as_f64()
                        .unwrap_or_else(|| panic!("{where_}: missing in {actual}")),
                );
                let tolerance = if name.contains("angle") {
                    ANGLE_TOLERANCE_DEG
                } else {
                    METRIC_TOLERANCE
                };
                assert!(
                    (want - got).abs() <= tolerance,
                    "{where_}: expected {want}, found {got}"
                );
            }
            Value::Object(_) => assert_matches(&where_, want, got),
            Value::Null => assert!(got.is_null(), "{where_}: expected null, found {got}"),
            Value::String(text) => assert_eq!(got.as_str(), Some(text.as_str()), "{where_}"),
            other => panic!("{where_}: unexpected golden value {other}"),
        }
    }
}

#[test]
fn the_report_matches_the_numpy_reference() {
    let expected = golden();
    let report = eval::evaluate(&golden_pairs(), &golden_settings(&expected)).expect("evaluation");
    let actual = serde_json::to_value(&report).expect("serialise");
    assert_matches("report", &expected["report"], &actual);
    // And no field the reference does not know.
    let Value::Object(fields) = &actual else {
        panic!("report is an object");
    };
    for name in fields.keys() {
        assert!(
            expected["report"].get(name).is_some(),
            "report field `{name}` has no reference value"
        );
    }
}

#[test]
fn every_image_matches_the_numpy_reference() {
    let expected = golden();
    let settings = golden_settings(&expected);
    let images = expected["per_image"].as_array().expect("per_image");
    assert_eq!(images.len(), 4);
    for image in images {
        let sequence = image["sequence"].as_str().expect("sequence");
        let timestamp_ns = image["timestamp_ns"].as_u64().expect("timestamp");
        let gt_dir = repo_path(&format!("tests/golden/eval/gt-{sequence}/mav0/cam0"));
        let rays = rays_of(&gt_dir.join("sensor.yaml"));
        let gt = npy::read_f32_hw(&gt_dir.join(format!("depth/{timestamp_ns}.npy"))).expect("gt");
        let pred = npy::read_f32_hw(&repo_path(&format!(
            "tests/golden/eval/pred-{sequence}/depth/{timestamp_ns}.npy"
        )))
        .expect("pred");
        let labels_path = gt_dir.join(format!("labels/{timestamp_ns}.png"));
        let labels =
            dataset::read_labels(&labels_path, gt.width, gt.height, &labels_path).expect("labels");
        let result = eval::evaluate_image(&pred.data, &gt.data, Some(&labels), &rays, &settings)
            .expect("evaluable");
        let geometry = result.geometry.expect("labels given");
        let mut actual = serde_json::to_value(result.depth).expect("serialise");
        actual["scale_ratio"] = result.scale_ratio.into();
        actual["valid_pixels"] = (result.valid_pixels as u64).into();
        actual["coverage"] = result.coverage.into();
        actual["flatness_rel"] = geometry.flatness_rel.into();
        actual["wall_floor_angle_error_deg"] = geometry.wall_floor_angle_error_deg.into();
        let mut want = image.clone();
        want.as_object_mut().expect("object").remove("sequence");
        want.as_object_mut().expect("object").remove("timestamp_ns");
        assert_matches(&format!("{sequence}/{timestamp_ns}"), &want, &actual);
    }
}

fn rays_of(sensor: &Path) -> RayTable {
    let rig = calibration::load(sensor).expect("sensor.yaml");
    RayTable::new(&rig.cameras[0].model)
}

/// The golden's first frame: ground truth of a corner (two walls and the floor) and its labels.
fn golden_corner() -> (Vec<f32>, Vec<u16>, RayTable) {
    let dir = repo_path("tests/golden/eval/gt-normal/mav0/cam0");
    let gt = npy::read_f32_hw(&dir.join("depth/0.npy")).expect("gt");
    let labels_path = dir.join("labels/0.png");
    let labels =
        dataset::read_labels(&labels_path, gt.width, gt.height, &labels_path).expect("labels");
    (gt.data, labels, rays_of(&dir.join("sensor.yaml")))
}

#[test]
fn the_ground_truth_is_flat_and_its_walls_stand_at_right_angles() {
    let (gt, labels, rays) = golden_corner();
    let gt_m: Vec<f64> = gt.iter().map(|&d| f64::from(d)).collect();
    let scores = geometry::image_geometry(&gt_m, &gt, &labels, rays.z_plane_rays(), 6);
    assert_eq!((scores.surfaces, scores.walls), (3, 2));
    assert!(scores.flatness_rel.expect("surfaces") < 1e-6);
    assert!(scores.wall_floor_angle_error_deg.expect("walls") < ANGLE_TOLERANCE_DEG);
    // The true angles themselves: each wall meets the floor at 90 degrees.
    let points = |label: u16| -> Vec<DVec3> {
        gt.iter()
            .zip(&labels)
            .zip(rays.z_plane_rays())
            .filter(|((_, &l), _)| l == label)
            .map(|((&d, _), r)| DVec3::new(r[0].into(), r[1].into(), r[2].into()) * f64::from(d))
            .collect()
    };
    let floor = geometry::fit_plane(&points(geometry::FLOOR_LABEL)).expect("floor");
    for wall in [1, 2] {
        let wall = geometry::fit_plane(&points(wall)).expect("wall");
        let angle = geometry::plane_angle_deg(wall.normal, floor.normal);
        assert!((angle - 90.0).abs() < ANGLE_TOLERANCE_DEG, "{angle}");
    }
}

#[test]
fn a_bent_wall_scores_its_hand_computed_flatness() {
    // The golden camera facing a wall at z = 3 that fills the image (z-depth 3 at every pixel),
    // with the two outer columns on each side pushed back by `bend_m`. The camera's principal
    // point is the image centre, so the rays are symmetric in x and y and the points' covariance
    // is diagonal: the best plane is z = mean(z), its RMS distance bend * sqrt(p (1 - p)) for the
    // share p = 4/8 of pushed columns, and the flatness divides that by the mean depth
    // 3 + p bend.
    let (_, _, rays) = golden_corner();
    let (width, height) = (rays.width() as usize, rays.height() as usize);
    let bend_m = 0.05;
    let truth = vec![3.0f32; width * height];
    let labels = vec![2u16; width * height];
    let bent: Vec<f64> = (0..width * height)
        .map(|i| {
            let column = (i % width) as f64;
            if (column - 3.5).abs() > 2.0 {
                3.0 + bend_m
            } else {
                3.0
            }
        })
        .collect();
    let scores = geometry::image_geometry(&bent, &truth, &labels, rays.z_plane_rays(), 6);
    assert_eq!((scores.surfaces, scores.walls), (1, 0));
    let share = 0.5;
    let expected = bend_m * (share * (1.0f64 - share)).sqrt() / (3.0 + share * bend_m);
    let found = scores.flatness_rel.expect("the wall");
    assert!(
        (found - expected).abs() < 1e-9,
        "flatness {found}, expected {expected}"
    );
    // The truth itself is flat.
    let flat: Vec<f64> = truth.iter().map(|&d| f64::from(d)).collect();
    let truth_scores = geometry::image_geometry(&flat, &truth, &labels, rays.z_plane_rays(), 6);
    assert!(truth_scores.flatness_rel.expect("the wall") < 1e-9);
}

#[test]
fn a_tilted_floor_scores_its_tilt_against_the_wall_ahead_only() {
    // The golden corner with the predicted floor tilted by `tilt_deg` about the x axis: its
    // plane n . P = 1 with n = (0, cos t, sin t), so a floor pixel's z-depth is
    // 1 / (cos t ry + sin t). The wall ahead (normal z) now meets it at 90 - t degrees, the left
    // wall (normal x) still at 90: the image's error is the mean of t and 0.
    let (gt, labels, rays) = golden_corner();
    let tilt_deg: f64 = 4.0;
    let (sin, cos) = tilt_deg.to_radians().sin_cos();
    let predicted: Vec<f64> = gt
        .iter()
        .zip(&labels)
        .zip(rays.z_plane_rays())
        .map(|((&depth, &label), ray)| {
            if label == geometry::FLOOR_LABEL {
                1.0 / (cos * f64::from(ray[1]) + sin)
            } else {
                f64::from(depth)
            }
        })
        .collect();
    let scores = geometry::image_geometry(&predicted, &gt, &labels, rays.z_plane_rays(), 6);
    assert_eq!(scores.walls, 2);
    let error = scores.wall_floor_angle_error_deg.expect("walls and floor");
    assert!(
        (error - tilt_deg / 2.0).abs() < ANGLE_TOLERANCE_DEG,
        "angle error {error}, expected {}",
        tilt_deg / 2.0
    );
    // A tilted plane is still flat.
    assert!(scores.flatness_rel.expect("surfaces") < 1e-6);
}

#[test]
fn a_prediction_without_ground_truth_or_of_another_size_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let gt_root = repo_path("tests/golden/eval/gt-normal");
    let settings = EvalSettings {
        min_surface_pixels: 6,
        ..EvalSettings::default()
    };
    let pair = |prediction: PathBuf| SequencePair {
        prediction,
        ground_truth: gt_root.clone(),
    };
    npy::write_f32_hw(&dir.path().join("123.npy"), 6, 8, &[1.0; 48]).expect("write");
    let error = eval::evaluate(&[pair(dir.path().to_owned())], &settings).expect_err("unpaired");
    assert!(
        matches!(
            error,
            EvalError::MissingGroundTruth {
                timestamp_ns: 123,
                ..
            }
        ),
        "{error}"
    );
    std::fs::remove_file(dir.path().join("123.npy")).expect("remove");
    npy::write_f32_hw(&dir.path().join("0.npy"), 4, 8, &[1.0; 32]).expect("write");
    let error = eval::evaluate(&[pair(dir.path().to_owned())], &settings).expect_err("size");
    assert!(
        matches!(
            error,
            EvalError::SizeMismatch {
                expected: (6, 8),
                found: (4, 8),
                ..
            }
        ),
        "{error}"
    );
    assert!(error.to_string().contains("0.npy"), "{error}");
}

#[test]
fn synth_then_eval_of_the_truth_against_itself_is_perfect() {
    let out = tempfile::tempdir().expect("temp dir");
    let binary = env!("CARGO_BIN_EXE_fisheye-depth");
    let status = Command::new(binary)
        .args([
            "synth",
            "--frames",
            "2",
            "--seed",
            "5",
            "--condition",
            "textureless",
        ])
        .arg("--out")
        .arg(out.path())
        .status()
        .expect("run synth");
    assert!(status.success());
    let json = out.path().join("eval.json");
    let output = Command::new(binary)
        .arg("eval")
        .arg("--pred")
        .arg(out.path().join("mav0/cam0"))
        .arg("--gt")
        .arg(out.path())
        .arg("--json")
        .arg(&json)
        .output()
        .expect("run eval");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let table = String::from_utf8_lossy(&output.stdout);
    assert!(
        table.contains("abs_rel") && table.contains("textureless"),
        "{table}"
    );
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("JSON");
    assert_eq!(report["images"], 2);
    assert_eq!(report["max_depth"], 20.0);
    assert!(report["abs_rel"].as_f64().expect("abs_rel").abs() < 1e-12);
    assert!(report["rmse"].as_f64().expect("rmse").abs() < 1e-12);
    assert_eq!(report["a1"], 1.0);
    assert!((report["scale_ratio_median"].as_f64().expect("ratio") - 1.0).abs() < 1e-12);
    assert!(report["flatness_rel"].as_f64().expect("flatness") < 1e-5);
    assert!(
        report["wall_floor_angle_images"]
            .as_u64()
            .expect("angle images")
            > 0
    );
    assert!(
        report["wall_floor_angle_error_deg"]
            .as_f64()
            .expect("angle")
            < 1e-3
    );
    assert_eq!(report["conditions"]["textureless"]["images"], 2);
}

#[test]
fn eval_writes_a_picture_per_evaluated_image() {
    let out = tempfile::tempdir().expect("temp dir");
    let expected = golden();
    let pictures = out.path().join("pictures");
    let mut command = Command::new(env!("CARGO_BIN_EXE_fisheye-depth"));
    command.arg("eval");
    for pair in golden_pairs() {
        command
            .arg("--pred")
            .arg(&pair.prediction)
            .arg("--gt")
            .arg(&pair.ground_truth);
    }
    let output = command
        .args(["--min-region-pixels", "4", "--min-edge-pixels", "4"])
        .args(["--pictures-every", "1", "--pictures"])
        .arg(&pictures)
        .output()
        .expect("run eval");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let table = String::from_utf8_lossy(&output.stdout);
    assert!(
        table.contains("furniture") && table.contains("worst sequence: gt-normal"),
        "{table}"
    );
    // The evaluated images (normal 66666666 has no valid pixel: skipped, no picture).
    let mut written: Vec<String> = Vec::new();
    for sequence in ["gt-low-light", "gt-normal"] {
        for entry in std::fs::read_dir(pictures.join(sequence)).expect("sequence folder") {
            let path = entry.expect("entry").path();
            let picture = image::open(&path).expect("PNG");
            assert_eq!((picture.width(), picture.height()), (4 * 8, 6), "{path:?}");
            written.push(format!(
                "{sequence}/{}",
                path.file_name().expect("name").to_string_lossy()
            ));
        }
    }
    written.sort();
    assert_eq!(
        written,
        [
            "gt-low-light/0.png",
            "gt-low-light/66666666.png",
            "gt-normal/0.png",
            "gt-normal/33333333.png"
        ]
    );
    assert_eq!(expected["report"]["images"], 4);
    // Every second evaluated image: the first of each sequence.
    let sparse = out.path().join("sparse");
    let mut command = Command::new(env!("CARGO_BIN_EXE_fisheye-depth"));
    let pair = &golden_pairs()[0];
    let status = command
        .arg("eval")
        .arg("--pred")
        .arg(&pair.prediction)
        .arg("--gt")
        .arg(&pair.ground_truth)
        .args(["--pictures-every", "2", "--pictures"])
        .arg(&sparse)
        .output()
        .expect("run eval");
    assert!(status.status.success());
    let count = std::fs::read_dir(sparse.join("gt-normal"))
        .expect("folder")
        .count();
    assert_eq!(count, 1);
}
