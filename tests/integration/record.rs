//! `record` as Foxglove and ROS 2 users meet it: the daemon and the recorder in their own
//! processes, then the file read back by the Python `mcap` package with its own ROS 2 and
//! protobuf decoders (scripts/mcap_check.py), and replayed by the service: through the replay
//! source, and through a second daemon whose frames carry the recording's time as their source
//! time.

use std::path::Path;
use std::process::{Command, Stdio};

use serde_json::Value;

use crate::common::{binary, repo_path, signal, spawn_tiny_daemon, unique_prefix, venv_python};

const FRAMES: u64 = 6;

/// Records `FRAMES` messages per stream of a synthetic daemon and returns what the Python
/// reader saw.
fn record_and_read(profile: &str, out: &Path) -> Value {
    let prefix = unique_prefix(&format!("record-{profile}"));
    let recorder = binary()
        .args(["record", "--prefix", &prefix, "--profile", profile])
        .args(["--frames", &FRAMES.to_string(), "--idle-timeout-s", "60"])
        .arg("--out")
        .arg(out)
        .stderr(Stdio::inherit())
        .spawn()
        .expect("record starts");
    let mut daemon = spawn_tiny_daemon(&prefix, &[]);
    let output = recorder.wait_with_output().expect("record exits");
    signal(&daemon, "-TERM");
    assert!(daemon.wait().expect("daemon exits").success());
    assert!(output.status.success(), "record failed");
    let output = Command::new(venv_python())
        .arg(repo_path("scripts/mcap_check.py"))
        .arg(out)
        .output()
        .expect("the reader runs");
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "reader: {text}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn topic<'a>(read: &'a Value, name: &str) -> &'a Value {
    let topic = &read["topics"][name];
    assert!(topic.is_object(), "{name} missing: {read:#}");
    assert_eq!(topic["stamps_are_log_time"], true, "{name}: {topic:#}");
    assert_eq!(topic["log_times_increase"], true, "{name}: {topic:#}");
    // Capture times on the realtime clock (after 2020).
    assert!(
        topic["first_log_time"].as_u64().expect("log time") > 1_600_000_000_000_000_000,
        "{name}: {topic:#}"
    );
    topic
}

fn f64_of(value: &Value) -> f64 {
    value
        .as_f64()
        .unwrap_or_else(|| panic!("not a number: {value}"))
}

/// What both profiles must hold: the frames, depth, points and calibration of cam0.
fn check_common(read: &Value, names: [&str; 4], frame_id_of_points: &str) {
    let [image, depth, points, calibration] = names;
    let image = topic(read, image);
    assert_eq!(image["count"].as_u64(), Some(FRAMES), "{image:#}");
    let last = &image["last"];
    assert_eq!(
        (&last["width"], &last["height"], &last["encoding"]),
        (&Value::from(640), &Value::from(400), &Value::from("mono8"))
    );
    assert_eq!(last["bytes"], 640 * 400);
    assert!(last["max"].as_u64() > last["min"].as_u64(), "{last}");
    assert_eq!(image["metadata"]["fisheye-depth.stream"], "frame");

    let depth = topic(read, depth);
    assert_eq!(depth["count"].as_u64(), Some(FRAMES), "{depth:#}");
    let last = &depth["last"];
    assert_eq!(last["encoding"], "32FC1");
    assert!(last["positive"].as_u64() > Some(640 * 400 / 2), "{last}");

    let points = topic(read, points);
    assert_eq!(points["count"].as_u64(), Some(FRAMES), "{points:#}");
    let last = &points["last"];
    assert_eq!(
        last["fields"],
        serde_json::json!(["x", "y", "z", "intensity"])
    );
    assert_eq!(last["point_stride"], 16);
    assert_eq!(last["nan"], 0, "no NaN points: {last}");
    assert!(last["count"].as_u64() > Some(1000), "{last}");
    assert!(
        f64_of(&last["z_min"]) > 0.0,
        "points in front of the camera: {last}"
    );
    assert!(f64_of(&last["intensity_min"]) >= 0.0 && f64_of(&last["intensity_max"]) <= 255.0);
    assert!(
        f64_of(&last["intensity_max"]) > f64_of(&last["intensity_min"]),
        "{last}"
    );
    assert_eq!(last["frame_id"], frame_id_of_points);

    let calibration = topic(read, calibration);
    // With every frame: frames before the calibration are not recorded.
    assert!(
        calibration["count"].as_u64() == Some(FRAMES),
        "{calibration:#}"
    );
    let last = &calibration["last"];
    assert_eq!(
        (&last["width"], &last["height"]),
        (&Value::from(640), &Value::from(400))
    );
    assert!(
        (f64_of(&last["k"][0]) - 294.0).abs() < 1e-9,
        "the synthetic camera's fx: {last}"
    );
    assert_eq!(last["d"].as_array().map(Vec::len), Some(4));
}

fn check_transform(topic: &Value) {
    let transform = &topic["last"]["transforms"][0];
    assert_eq!(
        (&transform["parent"], &transform["child"]),
        (&Value::from("body"), &Value::from("cam0"))
    );
    assert!(
        (f64_of(&transform["quaternion_norm"]) - 1.0).abs() < 1e-9,
        "{transform}"
    );
}

/// Replays the recording through the replay source: every frame, with the recorded stamps.
fn replay_frames(recording: &Path, read: &Value, image_topic: &str) {
    let options = fisheye_depth::capture::replay::ReplayOptions::default();
    let mut replay =
        fisheye_depth::capture::replay::open_replay(recording, &options).expect("replay opens");
    assert_eq!((replay.width(), replay.height()), (640, 400));
    let mut pixels = vec![0u8; 640 * 400];
    let mut stamps = Vec::new();
    while let Ok(fisheye_depth::capture::Next::Frame(meta)) = replay.next_frame(&mut pixels) {
        stamps.push(meta.timestamp_ns);
    }
    assert_eq!(
        stamps.len() as u64,
        FRAMES,
        "every frame, no depth map taken for one"
    );
    assert_eq!(
        stamps.first().copied(),
        read["topics"][image_topic]["first_log_time"].as_u64()
    );
}

#[test]
fn a_foxglove_recording_opens_in_the_mcap_reader_and_replays() {
    let dir = tempfile::tempdir().expect("tempdir");
    let recording = dir.path().join("foxglove.mcap");
    let read = record_and_read("foxglove", &recording);
    assert_eq!(read["profile"], "");
    check_common(
        &read,
        [
            "/cam0/image",
            "/cam0/depth",
            "/cam0/points",
            "/cam0/calibration",
        ],
        "cam0",
    );
    assert_eq!(read["topics"]["/cam0/image"]["schema"], "foxglove.RawImage");
    assert_eq!(
        read["topics"]["/cam0/image"]["message_encoding"],
        "protobuf"
    );
    assert_eq!(
        read["topics"]["/cam0/points"]["schema"],
        "foxglove.PointCloud"
    );
    assert_eq!(
        read["topics"]["/cam0/calibration"]["last"]["distortion_model"],
        "kannala_brandt"
    );
    let transform = topic(&read, "/cam0/tf");
    assert_eq!(transform["schema"], "foxglove.FrameTransform");
    check_transform(transform);
    // The depth's scale beside it: one camera, no partner, so relative.
    let scale = topic(&read, "/cam0/depth_scale");
    assert_eq!(scale["count"].as_u64(), Some(FRAMES), "{scale:#}");
    assert_eq!(
        (&scale["schema"], &scale["message_encoding"]),
        (
            &Value::from("fisheye_depth.DepthScale"),
            &Value::from("json")
        )
    );
    assert_eq!(
        (&scale["last"]["source"], &scale["last"]["metric"]),
        (&Value::from("none"), &Value::from(false)),
        "{scale:#}"
    );
    replay_frames(&recording, &read, "/cam0/image");
}

#[test]
fn a_ros2_recording_opens_in_the_mcap_reader_and_replays_through_the_daemon() {
    let dir = tempfile::tempdir().expect("tempdir");
    let recording = dir.path().join("ros2.mcap");
    let read = record_and_read("ros2", &recording);
    assert_eq!(read["profile"], "ros2");
    check_common(
        &read,
        [
            "/cam0/image_raw",
            "/cam0/depth",
            "/cam0/points",
            "/cam0/camera_info",
        ],
        "cam0",
    );
    assert_eq!(
        read["topics"]["/cam0/image_raw"]["schema"],
        "sensor_msgs/msg/Image"
    );
    assert_eq!(
        read["topics"]["/cam0/image_raw"]["schema_encoding"],
        "ros2msg"
    );
    let points = &read["topics"]["/cam0/points"]["last"];
    assert_eq!(
        (&points["height"], &points["is_dense"]),
        (&Value::from(1), &Value::from(true))
    );
    assert_eq!(
        points["datatypes"],
        serde_json::json!([7, 7, 7, 7]),
        "FLOAT32"
    );
    assert_eq!(
        points["row_step"].as_u64(),
        points["width"].as_u64().map(|w| w * 16)
    );
    assert_eq!(
        read["topics"]["/cam0/camera_info"]["last"]["distortion_model"],
        "equidistant"
    );
    // The depth's scale beside it, a std_msgs/String holding the JSON of the Foxglove profile.
    let scale = topic(&read, "/cam0/depth_scale");
    assert_eq!(scale["count"].as_u64(), Some(FRAMES), "{scale:#}");
    assert_eq!(
        (&scale["schema"], &scale["message_encoding"]),
        (&Value::from("std_msgs/msg/String"), &Value::from("cdr"))
    );
    assert_eq!(
        (&scale["last"]["source"], &scale["last"]["metric"]),
        (&Value::from("none"), &Value::from(false)),
        "{scale:#}"
    );
    let tf = topic(&read, "/tf_static");
    assert_eq!(tf["schema"], "tf2_msgs/msg/TFMessage");
    assert_eq!(tf["count"], 1, "a static transform, written once");
    check_transform(tf);
    replay_frames(&recording, &read, "/cam0/image_raw");

    // Through a second daemon: its frames carry the recording's time as their source time and
    // their own capture time on the realtime clock.
    let prefix = unique_prefix("record-replay");
    let mut daemon = spawn_tiny_daemon(
        &prefix,
        &[
            "--source".as_ref(),
            recording.as_os_str(),
            "--loop".as_ref(),
        ],
    );
    let echo = binary()
        .args(["echo", "cam0", "depth", "--prefix", &prefix, "--json"])
        .args(["--count", "2", "--idle-timeout-s", "60"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .output()
        .expect("echo runs");
    signal(&daemon, "-TERM");
    assert!(daemon.wait().expect("daemon exits").success());
    assert!(echo.status.success(), "echo failed");
    let first = read["topics"]["/cam0/image_raw"]["first_log_time"]
        .as_u64()
        .expect("first stamp");
    let last = read["topics"]["/cam0/image_raw"]["last_log_time"]
        .as_u64()
        .expect("last stamp");
    let mut lines = 0;
    for line in String::from_utf8_lossy(&echo.stdout).lines() {
        let object: Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{line}: {e}"));
        let source = object["source_timestamp_ns"].as_u64().expect("source time");
        let capture = object["capture_timestamp_realtime_ns"]
            .as_u64()
            .expect("capture time");
        // A looped replay keeps its stamps increasing past the end, by the recording's period.
        assert!(source >= first, "{object}");
        assert!(
            capture > last,
            "captured now, after the recording: {object}"
        );
        lines += 1;
    }
    assert_eq!(lines, 2);
}
