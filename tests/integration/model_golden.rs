//! tract (and, with the `ort` feature, the ONNX Runtime backend) against Python onnxruntime: the
//! golden outputs in tests/golden/models were computed by tests/golden/make_model_golden.py on
//! the same inputs.

use std::path::{Path, PathBuf};

use fisheye_depth::infer::{DepthRunner, ModelError, TractRunner};

/// Largest |tract - onnxruntime| over a tensor, relative to the largest |onnxruntime| value.
const RELATIVE_TOLERANCE: f32 = 1e-4;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn golden() -> serde_json::Value {
    let path = root().join("tests/golden/models/golden.json");
    let text = std::fs::read_to_string(&path).expect("golden.json is committed");
    serde_json::from_str(&text).expect("golden.json parses")
}

fn read_npy(path: &Path) -> Vec<f32> {
    let (_, data) = fisheye_depth::npy::read_f32(path)
        .unwrap_or_else(|error| panic!("{}: {error}", path.display()));
    data
}

type Loader = fn(&Path) -> Result<Box<dyn DepthRunner>, ModelError>;

fn tract(model: &Path) -> Result<Box<dyn DepthRunner>, ModelError> {
    Ok(Box::new(TractRunner::load(model, 640, 384, None, 2)?))
}

#[cfg(feature = "ort")]
fn ort(model: &Path) -> Result<Box<dyn DepthRunner>, ModelError> {
    let settings = fisheye_depth::infer::OrtSettings::default();
    Ok(Box::new(fisheye_depth::infer::OrtRunner::load(
        model, 640, 384, None, 2, &settings,
    )?))
}

/// Runs one golden case through tract and returns the relative L-infinity error.
fn relative_error(case_name: &str) -> f32 {
    relative_error_of(case_name, tract)
}

/// Runs one golden case through a runner and returns the relative L-infinity error.
fn relative_error_of(case_name: &str, load: Loader) -> f32 {
    let golden = golden();
    let case = golden["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .find(|c| c["case"] == case_name)
        .unwrap_or_else(|| panic!("no golden case {case_name}"));
    let model = root().join(case["model"].as_str().expect("model path"));
    assert!(
        model.exists(),
        "{} is missing: run ./scripts/setup.sh",
        model.display()
    );
    let input_name = case["input"].as_str().expect("input");
    let input_file = golden["inputs"][input_name]["file"].as_str().expect("file");
    let gray = read_npy(&root().join("tests/golden/models").join(input_file));
    let expected = read_npy(
        &root()
            .join("tests/golden/models")
            .join(case["output_file"].as_str().expect("output file")),
    );
    let mut runner = load(&model).unwrap_or_else(|error| panic!("{error}"));
    let input = runner.input_mut();
    // The goldens store one channel; a three-channel model gets it replicated (exactly).
    for plane in input.chunks_exact_mut(gray.len()) {
        plane.copy_from_slice(&gray);
    }
    let output = runner.run().expect("runs");
    assert_eq!(output.len(), expected.len());
    let scale = expected.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let worst = output
        .iter()
        .zip(&expected)
        .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    worst / scale
}

#[test]
fn tiny_student_matches_onnxruntime() {
    let error = relative_error("tiny-student-random");
    assert!(error <= RELATIVE_TOLERANCE, "relative error {error}");
}

#[test]
fn tiny_one_channel_student_matches_onnxruntime() {
    let error = relative_error("tiny-student-1ch-gradient");
    assert!(error <= RELATIVE_TOLERANCE, "relative error {error}");
}

#[test]
fn full_student_matches_onnxruntime() {
    let error = relative_error("student-r18-untrained-random");
    assert!(error <= RELATIVE_TOLERANCE, "relative error {error}");
}

#[cfg(feature = "ort")]
#[test]
fn ort_backend_matches_python_onnxruntime_on_every_golden() {
    for case in [
        "tiny-student-random",
        "tiny-student-1ch-gradient",
        "student-r18-untrained-random",
    ] {
        let error = relative_error_of(case, ort);
        assert!(
            error <= RELATIVE_TOLERANCE,
            "{case}: relative error {error}"
        );
    }
}
