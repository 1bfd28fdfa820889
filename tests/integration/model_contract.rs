//! The student's contract is checked at load: models that do not fit are refused with an error
//! that lists what was found and what was expected.

use std::path::PathBuf;

use fisheye_depth::infer::{InputChannels, ModelError, TractRunner};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/models")
        .join(name)
}

fn refusal(name: &str) -> String {
    match TractRunner::load(&fixture(name), 640, 384, None, 1) {
        Ok(_) => panic!("{name} must be refused"),
        Err(error) => {
            assert!(
                matches!(error, ModelError::Contract { .. }),
                "{name}: {error}"
            );
            error.to_string()
        }
    }
}

#[test]
fn tiny_models_fit_and_report_their_layout() {
    let three = TractRunner::load(&fixture("tiny-student.onnx"), 640, 384, None, 1).expect("fits");
    assert_eq!(three.accepted().channels, InputChannels::Gray3);
    let one =
        TractRunner::load(&fixture("tiny-student-1ch.onnx"), 640, 384, None, 1).expect("fits");
    assert_eq!(one.accepted().channels, InputChannels::Gray1);
}

#[test]
fn wrong_output_shape_is_refused_naming_the_shapes() {
    let message = refusal("wrong-output-shape.onnx");
    assert!(
        message.contains("192,320") && message.contains("[1,1,384,640]"),
        "{message}"
    );
}

#[test]
fn wrong_input_rank_two_inputs_and_int_input_are_refused() {
    assert!(refusal("wrong-input-rank.onnx").contains("rank 3"));
    let two = refusal("two-inputs.onnx");
    assert!(
        two.contains("2 inputs") && two.contains("image_previous"),
        "{two}"
    );
    assert!(refusal("int-input.onnx").contains("uint8"));
}

#[test]
fn a_model_at_another_resolution_is_refused() {
    let error = TractRunner::load(&fixture("tiny-student.onnx"), 512, 512, None, 1)
        .err()
        .expect("resolution differs");
    assert!(error.to_string().contains("[1,C,512,512]"), "{error}");
}

#[test]
fn forcing_the_wrong_channel_count_is_refused() {
    let error = TractRunner::load(
        &fixture("tiny-student-1ch.onnx"),
        640,
        384,
        Some(InputChannels::Gray3),
        1,
    )
    .err()
    .expect("layout differs");
    assert!(error.to_string().contains("1 channel"), "{error}");
}

#[test]
fn missing_and_corrupt_files_are_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("nope.onnx");
    let error = TractRunner::load(&missing, 640, 384, None, 1)
        .err()
        .expect("missing");
    assert!(matches!(error, ModelError::Missing { .. }));
    assert!(error.to_string().contains("nope.onnx"));
    let corrupt = dir.path().join("corrupt.onnx");
    let mut bytes = std::fs::read(fixture("tiny-student.onnx")).expect("fixture");
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&corrupt, bytes).expect("write");
    let error = TractRunner::load(&corrupt, 640, 384, None, 1)
        .err()
        .expect("corrupt");
    assert!(
        matches!(
            error,
            ModelError::Corrupt { .. } | ModelError::Runtime { .. }
        ),
        "{error}"
    );
    assert!(error.to_string().contains("corrupt.onnx"));
}
