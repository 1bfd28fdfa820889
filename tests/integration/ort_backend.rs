//! The ONNX Runtime backend (the `ort` feature) against tract on the same inputs, its library
//! lookup and its contract checks.
#![cfg(feature = "ort")]

use std::path::{Path, PathBuf};

use fisheye_depth::camera::{KannalaBrandt, RayTable};
use fisheye_depth::config::Config;
use fisheye_depth::infer::{
    Backend, DepthEstimator, DepthRunner, InputChannels, ModelError, OrtRunner, OrtSettings,
    TractRunner,
};

use crate::common::{repo_path, SeededRng};

/// Largest |tract - ort| over a tensor, relative to the largest |tract| value.
const RELATIVE_TOLERANCE: f32 = 1e-4;

fn fixture(name: &str) -> PathBuf {
    repo_path("tests/fixtures/models").join(name)
}

fn load_ort(path: &Path) -> Result<OrtRunner, ModelError> {
    OrtRunner::load(path, 640, 384, None, 2, &OrtSettings::default())
}

fn relative_error(reference: &[f32], other: &[f32]) -> f32 {
    assert_eq!(reference.len(), other.len());
    let scale = reference.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let worst = reference
        .iter()
        .zip(other)
        .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    worst / scale
}

/// Two different frames in a row through both runners: the second also proves that the bound
/// input is read afresh on every run.
fn assert_parity(model: &Path) {
    assert!(
        model.exists(),
        "{} is missing: run ./scripts/setup.sh",
        model.display()
    );
    let mut tract = TractRunner::load(model, 640, 384, None, 2).expect("tract loads");
    let mut ort = load_ort(model).unwrap_or_else(|error| panic!("{error}"));
    assert_eq!(ort.channels(), tract.channels());
    assert!(ort.last_output().iter().all(|&v| v == 0.0));
    let mut rng = SeededRng::new(7);
    let random: Vec<f32> = (0..tract.input_mut().len())
        .map(|_| rng.uniform(0.0, 1.0) as f32)
        .collect();
    let len = random.len();
    let gradient: Vec<f32> = (0..len).map(|i| i as f32 / len as f32).collect();
    let mut previous = Vec::new();
    for input in [&random, &gradient] {
        tract.input_mut().copy_from_slice(input);
        ort.input_mut().copy_from_slice(input);
        let expected = tract.run().expect("tract runs").to_vec();
        let found = ort.run().expect("ort runs");
        let error = relative_error(&expected, found);
        assert!(
            error <= RELATIVE_TOLERANCE,
            "{}: relative error {error}",
            model.display()
        );
        assert_ne!(found, previous.as_slice(), "the second frame must differ");
        previous = found.to_vec();
        assert_eq!(ort.last_output(), previous.as_slice());
    }
}

#[test]
fn ort_matches_tract_on_the_student() {
    assert_parity(&repo_path("models/student-r18-untrained.onnx"));
}

#[test]
fn ort_matches_tract_on_the_tiny_models() {
    assert_parity(&fixture("tiny-student.onnx"));
    assert_parity(&fixture("tiny-student-1ch.onnx"));
}

#[test]
fn the_config_selects_ort_for_the_whole_depth_path() {
    let mut config = Config::synthetic_default();
    config.model.set_model(&fixture("tiny-student.onnx"));
    let camera: &KannalaBrandt = &config.cameras[0].model;
    let rays = RayTable::new(camera);
    let frame: Vec<u8> = (0..camera.width() as usize * camera.height() as usize)
        .map(|i| (i % 251) as u8)
        .collect();
    let mut depths = Vec::new();
    for backend in [Backend::Tract, Backend::Ort] {
        config.model.backend = backend;
        let mut estimator = DepthEstimator::new(camera, &rays, &config.model).expect("loads");
        assert_eq!(estimator.runner().backend(), backend.name());
        let mut depth = vec![0.0; frame.len()];
        estimator.estimate(&frame, &mut depth).expect("runs");
        depths.push(depth);
    }
    let valid = |d: &Vec<f32>| {
        d.iter()
            .copied()
            .filter(|v| v.is_finite())
            .collect::<Vec<_>>()
    };
    let error = relative_error(&valid(&depths[0]), &valid(&depths[1]));
    assert!(error <= RELATIVE_TOLERANCE, "relative error {error}");
}

#[test]
fn a_missing_library_is_named_with_the_command_that_installs_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let library = dir.path().join("libonnxruntime.so.1.31.1");
    let settings = OrtSettings {
        library: Some(library.clone()),
        ..OrtSettings::default()
    };
    let error = OrtRunner::load(&fixture("tiny-student.onnx"), 640, 384, None, 1, &settings)
        .err()
        .expect("no library there");
    assert!(
        matches!(&error, ModelError::OrtLibraryMissing { tried } if tried.as_slice() == std::slice::from_ref(&library)),
        "{error}"
    );
    let message = error.to_string();
    assert!(
        message.contains(&library.display().to_string()) && message.contains("./scripts/setup.sh"),
        "{message}"
    );
}

#[test]
fn models_off_the_contract_are_refused_as_by_tract() {
    for name in [
        "wrong-output-shape.onnx",
        "wrong-input-rank.onnx",
        "two-inputs.onnx",
        "int-input.onnx",
    ] {
        let error = load_ort(&fixture(name)).err().expect("refused");
        assert!(
            matches!(error, ModelError::Contract { .. }),
            "{name}: {error}"
        );
    }
    let message = load_ort(&fixture("wrong-output-shape.onnx"))
        .err()
        .expect("refused")
        .to_string();
    assert!(
        message.contains("192,320") && message.contains("[1,1,384,640]"),
        "{message}"
    );
    let error = OrtRunner::load(
        &fixture("tiny-student.onnx"),
        512,
        512,
        None,
        1,
        &OrtSettings::default(),
    )
    .err()
    .expect("resolution differs");
    assert!(error.to_string().contains("[1,C,512,512]"), "{error}");
    let error = OrtRunner::load(
        &fixture("tiny-student-1ch.onnx"),
        640,
        384,
        Some(InputChannels::Gray3),
        1,
        &OrtSettings::default(),
    )
    .err()
    .expect("layout differs");
    assert!(error.to_string().contains("1 channel"), "{error}");
}
