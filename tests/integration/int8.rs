//! `model.precision = "int8"`: models/quantize.py quantizes a student stored the way the final
//! students are (float16 initialisers behind Cast nodes), calibrated on synthetic frames of all
//! four conditions rendered by `fisheye-depth synth`, reproducibly; the service finds the file
//! beside the model and runs it on OpenVINO and ONNX Runtime; a missing file names the command,
//! and a file quantized from another model (its `source_sha256`) is refused as stale.
#![cfg(all(feature = "openvino", feature = "ort"))]

use std::path::{Path, PathBuf};
use std::process::Command;

use fisheye_depth::config::Config;
use fisheye_depth::infer::{load_runner, Backend, ModelError, Precision};

use crate::common::{binary, tiny_model, venv_python};

/// OpenVINO against ONNX Runtime on the same graph (fp32 arithmetic on both).
const SAME_GRAPH_TOLERANCE: f32 = 1e-4;
/// int8 against fp32, and OpenVINO's int8 kernels against ONNX Runtime's, on the tiny random
/// student (largest difference relative to the largest output; measured about 0.02).
const INT8_TOLERANCE: f32 = 0.05;

const CONDITIONS: [&str; 4] = ["normal", "low-light", "over-exposed", "textureless"];

/// Turns every float32 initialiser of 16 values or more into float16 plus a Cast to float32 at
/// the start of the graph, as an exporter that stores half-precision weights does.
const TO_FLOAT16_CASTS: &str = r#"
import sys, numpy as np, onnx
from onnx import helper, numpy_helper, TensorProto
model = onnx.load(sys.argv[1])
graph = model.graph
casts = []
for tensor in list(graph.initializer):
    value = numpy_helper.to_array(tensor)
    if value.dtype != np.float32 or value.size < 16:
        continue
    graph.initializer.remove(tensor)
    graph.initializer.append(numpy_helper.from_array(value.astype(np.float16), tensor.name + "_fp16"))
    casts.append(helper.make_node("Cast", [tensor.name + "_fp16"], [tensor.name], to=TensorProto.FLOAT))
for node in reversed(casts):
    graph.node.insert(0, node)
assert casts
onnx.checker.check_model(model)
onnx.save(model, sys.argv[2])
"#;

fn succeed(command: &mut Command) -> String {
    String::from_utf8_lossy(&crate::common::succeed(command).stdout).into_owned()
}

fn quantize(model: &Path, out: &Path, frames: &[PathBuf]) -> String {
    quantize_with(model, out, frames, &[])
}

fn quantize_with(model: &Path, out: &Path, frames: &[PathBuf], extra: &[&str]) -> String {
    succeed(
        Command::new(venv_python())
            .arg(crate::common::repo_path("models/quantize.py"))
            .arg("--model")
            .arg(model)
            .arg("--out")
            .arg(out)
            .arg("--frames")
            .args(frames)
            .args(extra)
            .env("OMP_NUM_THREADS", "1"),
    )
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

/// Pixels of the input plane of the tiny student (640x384).
const PLANE: usize = 640 * 384;

/// Runs the model of `config` on a gradient gray input (one plane, replicated to every channel
/// the model takes: the int8 file takes one) and returns the disparity.
fn disparity(config: &Config) -> (String, String, Vec<f32>) {
    let mut runner = load_runner(&config.model).unwrap_or_else(|error| panic!("{error}"));
    let input = runner.input_mut();
    assert_eq!(
        input.len() % PLANE,
        0,
        "the input is whole {PLANE}-pixel planes"
    );
    for (i, v) in input.iter_mut().enumerate() {
        let i = i % PLANE;
        *v = (i % 1000) as f32 / 1000.0 * (i as f32 / PLANE as f32);
    }
    let output = runner.run().expect("runs").to_vec();
    (
        runner.backend().to_owned(),
        runner.model_id().to_owned(),
        output,
    )
}

#[test]
fn a_float16_student_is_quantized_reproducibly_and_runs_as_int8_beside_the_fp32_model() {
    let dir = tempfile::tempdir().expect("tempdir");
    let model = dir.path().join("tiny16.onnx");
    succeed(
        Command::new(venv_python())
            .arg("-c")
            .arg(TO_FLOAT16_CASTS)
            .arg(tiny_model())
            .arg(&model),
    );
    let frames: Vec<PathBuf> = CONDITIONS
        .iter()
        .enumerate()
        .map(|(seed, condition)| {
            let out = dir.path().join("frames").join(condition);
            succeed(
                binary()
                    .args(["synth", "--frames", "1", "--condition", condition])
                    .arg("--seed")
                    .arg(seed.to_string())
                    .arg("--out")
                    .arg(&out),
            );
            out
        })
        .collect();

    let mut config = Config::synthetic_default();
    config.model.set_model(&model);
    config.model.precision = Precision::Int8;
    let error = load_runner(&config.model).err().expect("not quantized yet");
    assert!(matches!(error, ModelError::Int8Missing { .. }), "{error}");
    let message = error.to_string();
    assert!(
        message.contains("tiny16.int8.onnx") && message.contains("models/quantize.py"),
        "{message}"
    );

    let int8 = dir.path().join("tiny16.int8.onnx");
    let report = quantize(&model, &int8, &frames);
    assert!(
        report.contains("casts folded") && report.contains("4 calibration frames"),
        "{report}"
    );
    for condition in CONDITIONS {
        assert!(report.contains(condition), "{report}");
    }
    let again = dir.path().join("again.int8.onnx");
    quantize(&model, &again, &frames);
    assert_eq!(
        std::fs::read(&int8).expect("read"),
        std::fs::read(&again).expect("read"),
        "the same model and frames must give the same bytes"
    );

    // The float16 model itself: both runtimes compute the same graph.
    config.model.precision = Precision::Fp32;
    config.model.backend = Backend::Ort;
    let (_, _, fp16_ort) = disparity(&config);
    config.model.backend = Backend::Openvino;
    let (_, _, fp16_openvino) = disparity(&config);
    let error = relative_error(&fp16_ort, &fp16_openvino);
    assert!(error <= SAME_GRAPH_TOLERANCE, "float16 weights: {error}");

    config.model.precision = Precision::Int8;
    let mut int8_outputs = Vec::new();
    for (backend, name) in [
        (Backend::Openvino, "openvino"),
        (Backend::Ort, "ort"),
        (Backend::Auto, "openvino"),
    ] {
        config.model.backend = backend;
        let (found, model_id, output) = disparity(&config);
        assert_eq!(
            (found.as_str(), model_id.as_str()),
            (name, "tiny16.int8.onnx")
        );
        let error = relative_error(&fp16_ort, &output);
        assert!(error <= INT8_TOLERANCE, "{name} int8 against fp32: {error}");
        assert_ne!(
            output, fp16_ort,
            "{name}: the int8 model must be the one that ran"
        );
        int8_outputs.push(output);
    }
    let error = relative_error(&int8_outputs[1], &int8_outputs[0]);
    assert!(
        error <= INT8_TOLERANCE,
        "openvino int8 against ort int8: {error}"
    );
    rerun_and_model_update(&mut config, &model, &int8, &frames);
}

/// The set-up's rerun keeps a current file; a model update makes it stale, refused until
/// `--if-stale` derives it again.
fn rerun_and_model_update(config: &mut Config, model: &Path, int8: &Path, frames: &[PathBuf]) {
    // The set-up's rerun: the file records this model, so nothing is redone.
    let made = std::fs::read(int8).expect("read");
    let report = quantize_with(model, int8, frames, &["--if-stale"]);
    assert!(report.contains("up to date"), "{report}");
    assert_eq!(std::fs::read(int8).expect("read"), made);

    // A model update without a new quantization: the int8 file is refused by name and hash.
    std::fs::copy(tiny_model(), model).expect("replace the model");
    config.model.backend = Backend::Ort;
    let error = load_runner(&config.model)
        .err()
        .expect("stale int8 file refused");
    assert!(matches!(error, ModelError::Int8Stale { .. }), "{error}");
    let message = error.to_string();
    assert!(
        message.contains("tiny16.int8.onnx")
            && message.contains("stale")
            && message.contains("setup.sh"),
        "{message}"
    );
    let report = quantize_with(model, int8, frames, &["--if-stale"]);
    assert!(!report.contains("up to date"), "{report}");
    let (found, _, _) = disparity(config);
    assert_eq!(found, "ort", "the re-derived file loads");
}

#[test]
fn quantize_refuses_a_calibration_set_without_all_four_conditions() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("normal");
    succeed(binary().args(["synth", "--frames", "1", "--out"]).arg(&out));
    let output = Command::new(venv_python())
        .arg(crate::common::repo_path("models/quantize.py"))
        .arg("--model")
        .arg(tiny_model())
        .arg("--out")
        .arg(dir.path().join("x.int8.onnx"))
        .arg("--frames")
        .arg(&out)
        .output()
        .expect("starts");
    assert!(!output.status.success());
    let message = String::from_utf8_lossy(&output.stderr);
    assert!(
        message.contains("low-light") && message.contains("textureless"),
        "{message}"
    );
}
