//! `bench --json` on short synthetic runs: every field is there with a plausible value, every
//! frame becomes a depth map (lock-step), the bare runtime is timed beside the service, and a
//! stereo config reports each camera. No assertion on speed: timing is what the command
//! reports, not what tests check.

use std::path::Path;
use std::process::Command;

use crate::common::{repo_path, tiny_model};

/// Runs `bench` with the tiny student and `args`, returning the table and the JSON report.
fn bench(args: &[&str], json: &Path) -> (String, serde_json::Value) {
    let output = Command::new(env!("CARGO_BIN_EXE_fisheye-depth"))
        .arg("bench")
        .args(args)
        .arg("--model")
        .arg(tiny_model())
        .arg("--json")
        .arg(json)
        .env("RUST_LOG", "warn")
        .output()
        .expect("bench runs");
    assert!(
        output.status.success(),
        "bench failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report =
        serde_json::from_str(&std::fs::read_to_string(json).expect("json written")).expect("json");
    (String::from_utf8_lossy(&output.stdout).into_owned(), report)
}

#[test]
fn bench_json_holds_every_field_with_plausible_values() {
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("bench.json");
    let output = Command::new(env!("CARGO_BIN_EXE_fisheye-depth"))
        .args([
            "bench",
            "--frames",
            "4",
            "--warmup",
            "1",
            "--subscribers",
            "2",
        ])
        .arg("--model")
        .arg(repo_path("tests/fixtures/models/tiny-student.onnx"))
        .arg("--json")
        .arg(&json)
        .env("RUST_LOG", "warn")
        .output()
        .expect("bench runs");
    assert!(
        output.status.success(),
        "bench failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let table = String::from_utf8_lossy(&output.stdout);
    assert!(
        table.contains("inference") && table.contains("end_to_end"),
        "{table}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written")).expect("json");
    assert_eq!(report["frames"], 4);
    // Rendered before timing, then replayed in lock-step: no frame rendered only to be skipped.
    assert_eq!(report["preloaded_frames"], 5);
    assert_eq!(report["lock_step"], true);
    assert_eq!(report["frames_skipped"], 0);
    assert_eq!(report["per_camera"][0]["frames"], 4);
    assert!(
        report["reference"].is_null(),
        "no --reference, no bare timing"
    );
    let share = report["outside_model"]["share_of_end_to_end"]
        .as_f64()
        .expect("outside_model.share_of_end_to_end");
    assert!((0.0..=1.0).contains(&share), "share {share}");
    assert_eq!(report["deliveries_expected"], 8);
    assert_eq!(
        report["deliveries_received"], 8,
        "both subscribers got every depth map"
    );
    let positive = |key: &str| {
        let value = report[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key}: {report}"));
        assert!(value > 0.0 && value.is_finite(), "{key} = {value}");
        value
    };
    positive("fps");
    positive("cpu_ms_per_frame");
    // A count, reported whatever it is; zero is the goal, not an error.
    let allocs = report["allocs_per_frame"]
        .as_f64()
        .unwrap_or_else(|| panic!("allocs_per_frame: {report}"));
    assert!(
        allocs >= 0.0 && allocs.is_finite(),
        "allocs_per_frame = {allocs}"
    );
    assert!(
        positive("peak_rss_bytes") > 10e6,
        "peak RSS below 10 MB is not this process"
    );
    // One 640x400 camera with the default stream sizes.
    assert!(positive("shared_memory_bytes") > 100e6);
    assert_eq!(report["large_allocs_per_frame_outside_runtime"], 0.0);
    for stage in [
        "source",
        "handoff",
        "preprocess",
        "inference",
        "postprocess",
        "cloud",
        "publish",
        "end_to_end",
        "cloud_end_to_end",
    ] {
        let numbers: Vec<f64> = ["p50_ms", "p95_ms", "p99_ms"]
            .iter()
            .map(|key| {
                report["stages"][stage][key]
                    .as_f64()
                    .unwrap_or_else(|| panic!("stages.{stage}.{key} missing"))
            })
            .collect();
        assert!(
            numbers[0] >= 0.0 && numbers[0] <= numbers[1] && numbers[1] <= numbers[2],
            "{stage}: {numbers:?}"
        );
    }
    // The end-to-end latency covers inference; the cloud is made after the depth map is sent.
    let p50 = |stage: &str| report["stages"][stage]["p50_ms"].as_f64().expect("p50");
    assert!(p50("end_to_end") >= p50("inference"));
    assert!(p50("cloud_end_to_end") >= p50("end_to_end"));
    assert!(report["outside_model"]["cloud_share_of_end_to_end"].as_f64() >= Some(0.0));
}

#[test]
fn bench_reference_times_the_bare_runtime_in_the_same_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (table, report) = bench(
        &["--frames", "3", "--warmup", "1", "--reference"],
        &dir.path().join("bench.json"),
    );
    assert!(table.contains("service/bare"), "{table}");
    let reference = &report["reference"];
    assert_eq!(reference["samples"], 3, "{reference}");
    let bare_ms = reference["p50_ms"].as_f64().expect("reference.p50_ms");
    assert!(bare_ms > 0.0 && bare_ms.is_finite(), "{bare_ms}");
    for ratio in ["end_to_end", "inference", "frame_time"] {
        let value = reference["service_over_bare"][ratio]
            .as_f64()
            .unwrap_or_else(|| panic!("service_over_bare.{ratio}: {reference}"));
        assert!(value > 0.0 && value.is_finite(), "{ratio} = {value}");
    }
}

#[test]
fn bench_on_a_stereo_config_reports_every_camera() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = repo_path("configs/glasses.toml");
    let (table, report) = bench(
        &[
            "--config",
            config.to_str().expect("utf-8 path"),
            "--frames",
            "3",
            "--warmup",
            "1",
        ],
        &dir.path().join("bench.json"),
    );
    assert_eq!(report["cameras"], 2);
    assert_eq!(report["frames"], 6);
    assert_eq!(report["frames_skipped"], 0);
    // Two workers share the budget of two threads (pipeline::threads_per_worker).
    assert_eq!(report["threads"], 2);
    assert_eq!(report["threads_per_worker"], 1, "{report}");
    let cameras = report["per_camera"].as_array().expect("per_camera");
    let names: Vec<&str> = cameras
        .iter()
        .map(|camera| camera["camera"].as_str().expect("name"))
        .collect();
    assert_eq!(names, ["cam0", "cam1"]);
    for camera in cameras {
        assert_eq!(camera["frames"], 3, "{camera}");
        assert_eq!(camera["deliveries_received"], 3, "{camera}");
        let fps = camera["fps"].as_f64().expect("fps");
        assert!(fps > 0.0 && fps.is_finite(), "{camera}");
    }
    assert!(
        table.contains("camera cam0") && table.contains("camera cam1"),
        "{table}"
    );
}

#[test]
fn bench_reads_each_camera_from_its_configured_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    let status = Command::new(env!("CARGO_BIN_EXE_fisheye-depth"))
        .args(["synth", "--stereo", "--frames", "3", "--out"])
        .arg(dir.path().join("rec"))
        .env("RUST_LOG", "warn")
        .status()
        .expect("synth runs");
    assert!(status.success());
    let camera = |name: &str, folder: &str| {
        format!(
            "[[camera]]\nname = \"{name}\"\ncalibration-file = \"rec/mav0/{folder}/sensor.yaml\"\n\
             [camera.source]\nrecording = \"rec/mav0\"\nasl-camera = \"{folder}\"\n"
        )
    };
    let config = dir.path().join("stereo.toml");
    std::fs::write(&config, camera("left", "cam0") + &camera("right", "cam1")).expect("config");
    let (_, report) = bench(
        &[
            "--config",
            config.to_str().expect("utf-8 path"),
            "--frames",
            "2",
            "--warmup",
            "1",
        ],
        &dir.path().join("bench.json"),
    );
    assert_eq!(report["cameras"], 2);
    let recording = dir.path().join("rec/mav0").display().to_string();
    assert_eq!(report["source"], serde_json::json!([recording, recording]));
    // Three recorded frames each, preloaded and looped.
    assert_eq!(report["preloaded_frames"], 3, "{report}");
}

/// The container image's layout (Dockerfile): only the runtimes' libraries, under
/// `$FISHEYE_DEPTH_CACHE/venv/lib/python3.11/site-packages/{openvino/libs,onnxruntime/capi}`,
/// no Python and no `$HOME` cache. Laid out here from this machine's venv (links to its wheels'
/// libraries); `backend = auto` must find OpenVINO there, and `--backend ort` ONNX Runtime.
#[test]
fn bench_finds_the_runtimes_in_the_container_images_layout() {
    let venv_lib = crate::common::venv_python()
        .parent()
        .and_then(Path::parent)
        .expect("venv")
        .join("lib");
    let site = std::fs::read_dir(&venv_lib)
        .expect("venv/lib")
        .filter_map(Result::ok)
        .map(|e| e.path().join("site-packages"))
        .find(|p| p.join("openvino/libs").is_dir())
        .expect("the venv's openvino wheel");
    let dir = tempfile::tempdir().expect("tempdir");
    let image_site = dir.path().join("cache/venv/lib/python3.11/site-packages");
    std::fs::create_dir_all(image_site.join("openvino")).expect("mkdir");
    std::fs::create_dir_all(image_site.join("onnxruntime/capi")).expect("mkdir");
    std::os::unix::fs::symlink(site.join("openvino/libs"), image_site.join("openvino/libs"))
        .expect("link openvino/libs");
    for entry in std::fs::read_dir(site.join("onnxruntime/capi")).expect("capi") {
        let path = entry.expect("entry").path();
        let name = path
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        if name.starts_with("libonnxruntime.so") {
            std::os::unix::fs::symlink(&path, image_site.join("onnxruntime/capi").join(&name))
                .expect("link libonnxruntime");
        }
    }
    for (backend, expected) in [("auto", "openvino"), ("ort", "ort")] {
        let json = dir.path().join(format!("{backend}.json"));
        let output = Command::new(env!("CARGO_BIN_EXE_fisheye-depth"))
            .args([
                "bench",
                "--frames",
                "10",
                "--warmup",
                "1",
                "--backend",
                backend,
            ])
            .arg("--model")
            .arg(tiny_model())
            .arg("--json")
            .arg(&json)
            .env("FISHEYE_DEPTH_CACHE", dir.path().join("cache"))
            .env("HOME", dir.path().join("no-home"))
            .env_remove("OPENVINO_LIB_PATH")
            .env_remove("ORT_DYLIB_PATH")
            .env("RUST_LOG", "warn")
            .output()
            .expect("bench runs");
        assert!(
            output.status.success(),
            "{backend}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("json");
        assert_eq!(report["backend"], expected, "{report:#}");
    }
}
