//! `bench --json` on a short synthetic run: every field is there with a plausible value. No
//! assertion on speed: timing is what the command reports, not what tests check.

use std::process::Command;

use crate::common::repo_path;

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
    positive("allocs_per_frame");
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
    // The end-to-end latency covers inference.
    assert!(
        report["stages"]["end_to_end"]["p50_ms"].as_f64()
            >= report["stages"]["inference"]["p50_ms"].as_f64()
    );
}
