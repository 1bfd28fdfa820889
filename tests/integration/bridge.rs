//! `bridge` as a Foxglove user meets it: the daemon and the bridge in their own processes, and
//! a WebSocket client (scripts/foxglove_check.py, Python `websockets` + `protobuf`) that speaks
//! the Foxglove protocol, subscribes to every advertised channel and decodes each message with
//! the schema the server advertised.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;

use serde_json::{json, Value};

use crate::common::{binary, repo_path, signal, tiny_model, unique_prefix, venv_python, DEADLINE};

fn number(value: &Value, field: &str) -> f64 {
    value[field]
        .as_f64()
        .unwrap_or_else(|| panic!("{field} missing in {value}"))
}

fn count(value: &Value, field: &str) -> u64 {
    value[field]
        .as_u64()
        .unwrap_or_else(|| panic!("{field} missing in {value}"))
}

/// A synthetic daemon and a bridge (with `extra` arguments) on a free port; the bridge's
/// address.
fn start(test: &str, extra: &[&str]) -> (Child, Child, String) {
    let prefix = unique_prefix(test);
    let daemon = binary()
        .args(["run", "--prefix", &prefix, "--frames", "100000", "--model"])
        .arg(tiny_model())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("daemon starts");
    // The normal CPU priority: under the whole suite's load, the default SCHED_IDLE bridge
    // could wait for an idle core longer than the tests' deadlines (its own test is below).
    let mut bridge = binary()
        .args([
            "bridge",
            "--port",
            "0",
            "--prefix",
            &prefix,
            "--camera",
            "cam0",
            "--cpu-priority",
            "normal",
        ])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("bridge starts");
    // The bridge prints its address first (with --port 0 the system picks the port).
    let stdout = bridge.stdout.take().expect("bridge stdout");
    let (sender, receiver) = mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = sender.send(line);
    });
    let line = receiver
        .recv_timeout(DEADLINE)
        .expect("bridge prints its address");
    let url = line
        .trim()
        .rsplit(' ')
        .next()
        .expect("an address")
        .to_owned();
    assert!(url.starts_with("ws://127.0.0.1:"), "{line}");
    (daemon, bridge, url)
}

fn client(url: &str, extra: &[&str]) -> Command {
    let mut command = Command::new(venv_python());
    command
        .arg(repo_path("scripts/foxglove_check.py"))
        .arg(url)
        .args(extra)
        .stdout(Stdio::piped());
    command
}

#[test]
fn a_stalled_viewer_is_dropped_for_and_holds_up_no_one() {
    // Raw images, every message: the largest messages the bridge sends.
    let (mut daemon, mut bridge, url) = start(
        "bridge-stall",
        &["--raw", "--rate", "frame=0", "--rate", "depth=0"],
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let resume = dir.path().join("resume");
    let resume_arg = resume.to_str().expect("a UTF-8 path");
    // One viewer subscribes to everything and then reads nothing until told: its socket and
    // the server's queue for it fill up (the other viewer's 5 messages a channel are tens of MB).
    let stalled = client(&url, &["--stall-until", resume_arg, "--messages", "2"])
        .args(["--timeout-s", "120"])
        .spawn()
        .expect("stalled viewer starts");
    // Meanwhile another viewer gets every channel, several messages each.
    let other = client(&url, &["--messages", "5", "--timeout-s", "120"])
        .output()
        .expect("viewer runs");
    std::fs::write(&resume, b"").expect("resume the stalled viewer");
    let stalled = stalled.wait_with_output().expect("stalled viewer ends");
    signal(&bridge, "-TERM");
    let bridge_status = bridge.wait().expect("bridge exits");
    signal(&daemon, "-TERM");
    assert!(daemon.wait().expect("daemon exits").success());
    assert!(
        other.status.success(),
        "the other viewer is served while the first one stalls: {}",
        String::from_utf8_lossy(&other.stdout)
    );
    let other: Value = serde_json::from_slice(&other.stdout).expect("JSON");
    assert_eq!(other["topics"].as_array().map(Vec::len), Some(7), "{other}");
    check_raw_images(&other["messages"]);
    // The stalled viewer was dropped for, not disconnected: after its stall it gets fresh
    // messages on every channel again.
    let text = String::from_utf8_lossy(&stalled.stdout);
    assert!(stalled.status.success(), "stalled viewer: {text}");
    let report: Value = serde_json::from_str(&text).expect("JSON");
    assert_eq!(report["stalled"], true, "{report}");
    assert_eq!(report["complete"], true, "{report}");
    assert!(
        bridge_status.success(),
        "bridge after SIGTERM: {bridge_status}"
    );
}

#[test]
fn a_foxglove_client_decodes_every_channel_of_a_camera() {
    let (mut daemon, mut bridge, url) = start("bridge", &[]);
    let output = Command::new(venv_python())
        .arg(repo_path("scripts/foxglove_check.py"))
        .arg(&url)
        .args(["--messages", "2", "--timeout-s", "60"])
        .output()
        .expect("client runs");
    signal(&bridge, "-TERM");
    let bridge_status = bridge.wait().expect("bridge exits");
    signal(&daemon, "-TERM");
    assert!(daemon.wait().expect("daemon exits").success());
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "client: {text}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        bridge_status.success(),
        "bridge after SIGTERM: {bridge_status}"
    );
    let report: Value = serde_json::from_str(&text).expect("client prints JSON");
    assert_eq!(report["subprotocol"], "foxglove.sdk.v1");
    assert_eq!(
        report["topics"],
        json!([
            "/cam0/calibration",
            "/cam0/depth",
            "/cam0/depth_color",
            "/cam0/depth_scale",
            "/cam0/image",
            "/cam0/points",
            "/cam0/tf"
        ])
    );
    let messages = &report["messages"];
    check_images(messages);
    check_cloud(&messages["/cam0/points"]);
    // Every 4th point in both directions by default: 160 x 100 of a 640x400 camera at most.
    assert!(
        count(&messages["/cam0/points"], "points") <= 160 * 100,
        "decimated: {}",
        messages["/cam0/points"]
    );
    check_calibration(messages);
}

/// The frame as a JPEG, the depth as a 16-bit PNG of millimetres and its colour map as a JPEG,
/// as OpenCV decodes them.
fn check_images(messages: &Value) {
    let image = &messages["/cam0/image"];
    assert_eq!(image["schema"], "foxglove.CompressedImage");
    assert_eq!(image["format"], "jpeg");
    assert_eq!(image["frame_id"], "cam0");
    assert_eq!(image["decoded"], true, "{image}");
    assert_eq!((count(image, "width"), count(image, "height")), (640, 400));
    assert_eq!(count(image, "channels"), 1);
    assert!(count(image, "bytes") < 640 * 400 / 4, "compressed: {image}");
    assert!(count(image, "distinct") > 32, "a rendered room: {image}");
    assert!(
        count(image, "stamp_ns") > 1_600_000_000_000_000_000,
        "{image}"
    );
    assert_eq!(image["stamp_ns"], image["log_time_ns"]);

    let depth = &messages["/cam0/depth"];
    assert_eq!(depth["format"], "png");
    assert_eq!(depth["dtype"], "uint16", "millimetres: {depth}");
    let pixels = count(depth, "width") * count(depth, "height");
    assert!(count(depth, "valid") > pixels / 2, "{depth}");
    assert!(number(depth, "median_mm") > 0.0, "{depth}");

    let scale = &messages["/cam0/depth_scale"];
    assert_eq!(scale["schema"], "fisheye_depth.DepthScale");
    assert_eq!(scale["source"], "none", "one camera, no partner: {scale}");

    let color = &messages["/cam0/depth_color"];
    assert_eq!(color["format"], "jpeg");
    assert_eq!(count(color, "channels"), 3);
    assert_eq!(count(color, "width") * count(color, "height"), pixels);
    assert!(count(color, "distinct") > 8, "a colour map: {color}");
}

/// With `--raw`: the frame, the depth and its colour map as `foxglove.RawImage`s.
fn check_raw_images(messages: &Value) {
    let image = &messages["/cam0/image"];
    assert_eq!(image["schema"], "foxglove.RawImage");
    assert_eq!(image["encoding"], "mono8");
    assert_eq!(image["frame_id"], "cam0");
    assert_eq!((count(image, "width"), count(image, "height")), (640, 400));
    assert_eq!(count(image, "bytes"), 640 * 400);
    assert!(count(image, "distinct") > 32, "a rendered room: {image}");
    // Stamped with the capture's realtime clock (Unix time, after 2020), as the log time too.
    assert!(
        count(image, "stamp_ns") > 1_600_000_000_000_000_000,
        "{image}"
    );
    assert_eq!(image["stamp_ns"], image["log_time_ns"]);

    let depth = &messages["/cam0/depth"];
    assert_eq!(depth["encoding"], "32FC1");
    let pixels = count(depth, "width") * count(depth, "height");
    assert_eq!(count(depth, "bytes"), pixels * 4);
    assert_eq!(count(depth, "step"), count(depth, "width") * 4);
    assert!(count(depth, "valid") > pixels / 2, "{depth}");
    assert!(number(depth, "median") > 0.0, "{depth}");

    let scale = &messages["/cam0/depth_scale"];
    assert_eq!(scale["schema"], "fisheye_depth.DepthScale");
    assert_eq!(scale["source"], "none", "one camera, no partner: {scale}");
    assert_eq!(scale["stamp_ns"], scale["log_time_ns"]);

    let color = &messages["/cam0/depth_color"];
    assert_eq!(color["encoding"], "rgb8");
    assert_eq!(count(color, "bytes"), pixels * 3);
    assert!(count(color, "distinct") > 8, "a colour map: {color}");
}

/// xyz + intensity, no NaN point, the intensity a gray value.
fn check_cloud(points: &Value) {
    assert_eq!(points["schema"], "foxglove.PointCloud");
    assert_eq!(points["fields"], json!(["intensity", "x", "y", "z"]));
    assert_eq!(count(points, "point_stride"), 16);
    assert!(count(points, "points") > 100, "{points}");
    assert_eq!(
        points["points"], points["finite_points"],
        "NaN points left out"
    );
    let (low, high) = (
        number(points, "intensity_min"),
        number(points, "intensity_max"),
    );
    assert!(
        (0.0..=255.0).contains(&low) && high <= 255.0 && high > low,
        "{points}"
    );
}

/// OpenCV's fisheye model with the synthetic camera's intrinsics; body -> cam0.
fn check_calibration(messages: &Value) {
    let calibration = &messages["/cam0/calibration"];
    assert_eq!(calibration["schema"], "foxglove.CameraCalibration");
    assert_eq!(calibration["distortion_model"], "kannala_brandt");
    assert_eq!(calibration["d"].as_array().map(Vec::len), Some(4));
    let k = calibration["k"].as_array().expect("K");
    assert_eq!(k.len(), 9);
    assert_eq!(k[0], json!(294.0), "fx of the synthetic camera");
    assert_eq!(k[8], json!(1.0));

    let transform = &messages["/cam0/tf"];
    assert_eq!(transform["schema"], "foxglove.FrameTransform");
    assert_eq!(transform["parent"], "body");
    assert_eq!(transform["child"], "cam0");
    assert_eq!(transform["rotation"], json!([0.0, 0.0, 0.0, 1.0]));
}

/// The scheduling policy of process `pid` (field 41 of /proc/PID/stat; 5 is SCHED_IDLE).
fn scheduling_policy(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("stat");
    // Fields after the command name, which is in parentheses and may hold spaces: field 3 on.
    let after = &stat[stat.rfind(')').expect("comm") + 2..];
    after
        .split(' ')
        .nth(41 - 3)
        .expect("policy field")
        .parse()
        .expect("a number")
}

#[test]
fn the_bridge_runs_at_idle_priority_by_default_and_normal_when_told() {
    const SCHED_IDLE: u64 = 5;
    for (extra, expected) in [
        (&[][..], SCHED_IDLE),
        (&["--cpu-priority", "normal"][..], 0),
    ] {
        let mut bridge = binary()
            .args(["bridge", "--port", "0", "--prefix", &unique_prefix("idle")])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("bridge starts");
        // The address line comes after the priority is set.
        let mut line = String::new();
        BufReader::new(bridge.stdout.take().expect("stdout"))
            .read_line(&mut line)
            .expect("bridge prints its address");
        let policy = scheduling_policy(bridge.id());
        signal(&bridge, "-TERM");
        let _ = bridge.wait();
        assert_eq!(policy, expected, "{extra:?}: {line}");
    }
}
