//! `fisheye-depth teach`: a stand-in with the MiDaS signature (made by
//! models/make_teacher_fixture.py at test time) over a `synth` recording; the written dataset is
//! checked against a reference built from OpenCV's resizing and onnxruntime on the same frames,
//! and `fisheye_distill.train` trains on it.

use std::path::{Path, PathBuf};
use std::process::Command;

use fisheye_depth::calibration;

use crate::common::{binary, repo_path, venv_python};

/// The written input against OpenCV's (`INTER_AREA` in float32, then the normalisation): only
/// float rounding apart.
const INPUT_TOLERANCE: f64 = 1e-5;
/// The runner's output and the written map (after OpenCV's `INTER_LINEAR` back to the frame)
/// against onnxruntime's, relative to the largest value.
const OUTPUT_TOLERANCE: f64 = 1e-4;

/// The reference: for each written frame, the teacher input from the PNG by OpenCV (stretch:
/// `INTER_AREA` to HxW; pad: to the fitted size, then black borders), onnxruntime on it, the
/// output back to the frame by `INTER_LINEAR`, NaN where the synth ground truth is NaN (the
/// lens). Prints the frame count and the worst input, output and map differences.
const REFERENCE: &str = r##"
import sys, pathlib, numpy as np, cv2, onnxruntime as ort
model, src, ds, aspect = sys.argv[1], pathlib.Path(sys.argv[2]), pathlib.Path(sys.argv[3]), sys.argv[4]
mean = np.array([float(v) for v in sys.argv[5].split(",")], np.float32)[:, None, None]
std = np.array([float(v) for v in sys.argv[6].split(",")], np.float32)[:, None, None]
session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
name = session.get_inputs()[0].name
rows = (ds / "mav0/cam0/data.csv").read_text().splitlines()
assert rows[0].startswith("#timestamp"), rows[0]
stems = [r.split(",")[0] for r in rows[1:]]
worst = [0.0, 0.0, 0.0]
for stem in stems:
    image = cv2.imread(str(ds / f"mav0/cam0/data/{stem}.png"), cv2.IMREAD_GRAYSCALE)
    original = cv2.imread(str(src / f"mav0/cam0/data/{stem}.png"), cv2.IMREAD_GRAYSCALE)
    assert image is not None and (image == original).all(), f"{stem}: frame differs"
    dumped = np.load(ds / f"tensors/{stem}.input.npy")
    _, _, h, w = dumped.shape
    fh, fw = image.shape
    if aspect == "stretch":
        gray = cv2.resize(image.astype(np.float32) / 255, (w, h), interpolation=cv2.INTER_AREA)
        top, left, ch, cw = 0, 0, h, w
    else:
        s = min(w / fw, h / fh)
        cw, ch = round(fw * s), round(fh * s)
        top, left = (h - ch) // 2, (w - cw) // 2
        gray = np.zeros((h, w), np.float32)
        gray[top:top + ch, left:left + cw] = cv2.resize(
            image.astype(np.float32) / 255, (cw, ch), interpolation=cv2.INTER_AREA)
    x = ((np.repeat(gray[None], 3, 0) - mean) / std)[None].astype(np.float32)
    worst[0] = max(worst[0], float(np.abs(dumped - x).max()))
    out = session.run(None, {name: x})[0]
    raw = np.load(ds / f"tensors/{stem}.output.npy")
    assert raw.shape == out.shape, (raw.shape, out.shape)
    scale = float(np.abs(out).max())
    worst[1] = max(worst[1], float(np.abs(raw - out).max()) / scale)
    content = out.reshape(h, w)[top:top + ch, left:left + cw]
    full = cv2.resize(content, (fw, fh), interpolation=cv2.INTER_LINEAR)
    lens = np.isfinite(np.load(src / f"mav0/cam0/depth/{stem}.npy"))
    teacher = np.load(ds / f"mav0/cam0/teacher/{stem}.npy")
    assert teacher.dtype == np.float32 and teacher.shape == image.shape, teacher.shape
    assert (np.isfinite(teacher) == lens).all(), f"{stem}: the valid pixels are not the lens"
    assert lens.mean() > 0.5, lens.mean()
    worst[2] = max(worst[2], float(np.abs(teacher[lens] - full[lens]).max()) / scale)
print(len(stems), *worst)
"##;

fn succeed(command: &mut Command) -> String {
    let output = command.output().expect("starts");
    assert!(
        output.status.success(),
        "{command:?}: {}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn fixture(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let path = dir.join(name);
    succeed(
        Command::new(venv_python())
            .arg(repo_path("models/make_teacher_fixture.py"))
            .arg("--out")
            .arg(&path)
            .args(extra),
    );
    path
}

fn synth(out: &Path, frames: u32) {
    succeed(
        binary()
            .args(["synth", "--seed", "4", "--frames"])
            .arg(frames.to_string())
            .arg("--out")
            .arg(out),
    );
}

/// Runs the reference over a written dataset; returns the frame count.
fn check_against_onnxruntime(
    model: &Path,
    source: &Path,
    dataset: &Path,
    aspect: &str,
    normalisation: (&str, &str),
) -> usize {
    let printed = succeed(
        Command::new(venv_python())
            .args(["-c", REFERENCE])
            .arg(model)
            .arg(source)
            .arg(dataset)
            .args([aspect, normalisation.0, normalisation.1]),
    );
    let fields: Vec<&str> = printed.split_whitespace().collect();
    let [frames, input, output, map] = fields.as_slice() else {
        panic!("unexpected reference output: {printed}");
    };
    let value = |text: &str| text.parse::<f64>().expect("a number");
    assert!(value(input) < INPUT_TOLERANCE, "input off by {input}");
    assert!(value(output) < OUTPUT_TOLERANCE, "output off by {output}");
    assert!(value(map) < OUTPUT_TOLERANCE, "map off by {map}");
    frames.parse().expect("a count")
}

const IMAGENET: (&str, &str) = ("0.485,0.456,0.406", "0.229,0.224,0.225");

#[test]
fn teach_writes_the_maps_onnxruntime_computes_and_the_synth_layout() {
    let dir = tempfile::tempdir().expect("tempdir");
    let model = fixture(dir.path(), "midas-like.onnx", &[]);
    let source = dir.path().join("recording");
    synth(&source, 6);
    let dataset = dir.path().join("dataset");
    succeed(
        binary()
            .arg("teach")
            .arg("--teacher")
            .arg(&model)
            .arg("--source")
            .arg(&source)
            .arg("--out")
            .arg(&dataset)
            .args(["--backend", "tract", "--dump-tensors"]),
    );
    let frames = check_against_onnxruntime(&model, &source, &dataset, "stretch", IMAGENET);
    assert_eq!(frames, 6);
    // sensor.yaml is the recording's calibration, read back by the EuRoC reader.
    let written = calibration::load(&dataset.join("mav0/cam0/sensor.yaml")).expect("readable");
    let recorded = calibration::load(&source.join("mav0/cam0/sensor.yaml")).expect("readable");
    assert_eq!(written.cameras[0].model, recorded.cameras[0].model);
    assert_eq!(
        written.cameras[0].body_from_camera,
        recorded.cameras[0].body_from_camera
    );
    // The poses at the frames' timestamps: the recording's own samples.
    let poses = std::fs::read_to_string(dataset.join("mav0/state_groundtruth_estimate0/data.csv"))
        .expect("poses written");
    let original =
        std::fs::read_to_string(source.join("mav0/state_groundtruth_estimate0/data.csv"))
            .expect("recorded poses");
    let first_fields = |text: &str| -> Vec<Vec<f64>> {
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                l.split(',')
                    .take(8)
                    .map(|f| f.parse().expect("number"))
                    .collect()
            })
            .collect()
    };
    let (poses, original) = (first_fields(&poses), first_fields(&original));
    assert_eq!(poses.len(), 6);
    for (written, recorded) in poses.iter().zip(&original) {
        for (a, b) in written.iter().zip(recorded) {
            assert!((a - b).abs() < 1e-8, "{written:?} vs {recorded:?}");
        }
    }
}

#[cfg(feature = "ort")]
#[test]
fn a_dpt_like_signature_runs_padded_on_onnx_runtime_from_the_config() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Symbolic size and a [N,1,H,W] output: the size comes from the config.
    let model = fixture(
        dir.path(),
        "dpt-like.onnx",
        &["--dynamic", "--output-rank", "4"],
    );
    let config = dir.path().join("teach.toml");
    std::fs::write(
        &config,
        format!(
            "[teacher]\npath = {:?}\nbackend = \"ort\"\ninput-width = 96\ninput-height = 96\n\
             aspect = \"pad\"\nmean = [0.5, 0.5, 0.5]\nstd = [0.5, 0.5, 0.5]\n",
            model.display().to_string()
        ),
    )
    .expect("config written");
    let source = dir.path().join("recording");
    synth(&source, 5);
    let dataset = dir.path().join("dataset");
    succeed(
        binary()
            .arg("teach")
            .arg("--config")
            .arg(&config)
            .arg("--source")
            .arg(&source)
            .arg("--out")
            .arg(&dataset)
            .args(["--every", "2", "--dump-tensors"]),
    );
    let frames = check_against_onnxruntime(
        &model,
        &source,
        &dataset,
        "pad",
        ("0.5,0.5,0.5", "0.5,0.5,0.5"),
    );
    assert_eq!(frames, 3, "frames 0, 2 and 4 of 5");
    // Without the size, the symbolic model is refused naming the fields to set.
    let output = binary()
        .arg("teach")
        .arg("--teacher")
        .arg(&model)
        .args(["--source", "synthetic", "--frames", "1", "--out"])
        .arg(dir.path().join("refused"))
        .output()
        .expect("starts");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !output.status.success() && stderr.contains("teacher.input-width"),
        "{stderr}"
    );
}

#[test]
fn a_model_off_the_teacher_contract_is_refused_naming_what_it_found() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (fixture, problem) in [
        ("tiny-student-1ch.onnx", "is not [1,3,H,W]"),
        (
            "wrong-output-shape.onnx",
            "is neither [1,384,640] nor [1,1,384,640]",
        ),
    ] {
        let model = repo_path(&format!("tests/fixtures/models/{fixture}"));
        let output = binary()
            .arg("teach")
            .arg("--teacher")
            .arg(&model)
            .args(["--source", "synthetic", "--frames", "1", "--out"])
            .arg(dir.path().join("out"))
            .output()
            .expect("starts");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{stderr}");
        assert!(
            stderr.contains(fixture)
                && stderr.contains("teacher's contract")
                && stderr.contains(problem)
                && stderr.contains("Found inputs `image` float32"),
            "{stderr}"
        );
    }
}

#[test]
fn fisheye_distill_trains_on_a_taught_dataset() {
    let dir = tempfile::tempdir().expect("tempdir");
    let model = fixture(dir.path(), "midas-like.onnx", &[]);
    let source = dir.path().join("recording");
    synth(&source, 8);
    let dataset = dir.path().join("dataset");
    succeed(
        binary()
            .arg("teach")
            .arg("--teacher")
            .arg(&model)
            .arg("--source")
            .arg(&source)
            .arg("--out")
            .arg(&dataset)
            .arg("--dump-tensors"),
    );
    // `auto` (OpenVINO where its library is there) gives the same maps.
    assert_eq!(
        check_against_onnxruntime(&model, &source, &dataset, "stretch", IMAGENET),
        8
    );
    let runs = dir.path().join("run");
    let python = venv_python();
    let has_torch = Command::new(&python)
        .args(["-c", "import torch"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        has_torch,
        "{} has no PyTorch: run ./scripts/setup.sh --training",
        python.display()
    );
    succeed(
        Command::new(&python)
            .current_dir(repo_path("training"))
            .args(["-m", "fisheye_distill.train", "--data"])
            .arg(&dataset)
            .arg("--out")
            .arg(&runs)
            .args([
                "--steps",
                "2",
                "--width",
                "96",
                "--height",
                "64",
                "--frame-offset",
                "1",
                "--batch",
                "2",
                "--log-every",
                "1",
                "--save-every",
                "2",
            ]),
    );
    let log = std::fs::read_to_string(runs.join("log.jsonl")).expect("a training log");
    let last = log.lines().last().expect("a logged step");
    assert!(last.contains("\"step\": 2"), "{last}");
    for key in ["\"od\": ", "\"sd\": ", "\"total\": "] {
        let value: f64 = last
            .split(key)
            .nth(1)
            .and_then(|rest| rest.split([',', '}']).next())
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("{key} in {last}"));
        assert!(value.is_finite() && value > 0.0, "{key}{value}");
    }
    assert!(runs.join("student.pt").is_file());
}
