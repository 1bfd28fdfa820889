//! The daemon as users run it: `fisheye-depth run` on the synthetic camera in its own process,
//! with subscribers in other processes (`echo`) and in this one (the client SDK).

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fisheye_depth_client::Client;

use crate::common::{
    binary, receive_depth, repo_path, signal, tiny_model, unique_prefix, venv_python,
    wait_for_depth, DEADLINE,
};

fn spawn_daemon(prefix: &str, frames: u32) -> Child {
    spawn_daemon_with(prefix, frames, &[])
}

fn spawn_daemon_with(prefix: &str, frames: u32, extra: &[&std::ffi::OsStr]) -> Child {
    binary()
        .args(["run", "--prefix", prefix, "--frames", &frames.to_string()])
        .args(extra)
        .arg("--model")
        .arg(tiny_model())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("daemon starts")
}

fn spawn_python_subscriber(prefix: &str) -> Child {
    Command::new(venv_python())
        .arg(repo_path(
            "crates/fisheye-depth-client/examples/python/subscribe_depth.py",
        ))
        .args(["--prefix", prefix, "--camera", "cam0", "--count", "0"])
        // No idle timeout: the test stops it once it printed the last sequence.
        .args(["--every", "1", "--timeout-s", "60"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("python subscriber starts")
}

fn spawn_echo(prefix: &str, stream: &str, extra: &[&str]) -> Child {
    binary()
        .args(["echo", "cam0", stream, "--prefix", prefix])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("echo starts")
}

/// The sequence of an `echo` line (`<camera> seq N ...`).
fn echo_sequence(line: &str) -> Option<u64> {
    let mut words = line.split_whitespace();
    (words.nth(1) == Some("seq")).then(|| words.next()?.parse().ok())?
}

/// The sequence of a `seq N ...` line of the Python example.
fn python_sequence(line: &str) -> Option<u64> {
    line.strip_prefix("seq ")?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Reads `child`'s output lines as they come until its sequence line for `last`, then kills it
/// and returns the sequences and every line read. Event-driven: the subscriber is stopped when it
/// has shown the last message, not after a quiet window; one that never gets there ends by its
/// own bound (and the test fails on the sequences).
fn sequences_until(
    mut child: Child,
    last: u64,
    parse: fn(&str) -> Option<u64>,
) -> (Vec<u64>, Vec<String>) {
    let stdout = child.stdout.take().expect("stdout is piped");
    let mut sequences = Vec::new();
    let mut lines = Vec::new();
    for line in BufReader::new(stdout).lines().map_while(Result::ok) {
        let sequence = parse(&line);
        lines.push(line);
        if let Some(sequence) = sequence {
            sequences.push(sequence);
            if sequence == last {
                break;
            }
        }
    }
    // It has shown everything wanted of it; its exit status says nothing more.
    let _ = child.kill();
    child.wait().expect("subscriber exits");
    (sequences, lines)
}

fn assert_consecutive(who: &str, sequences: &[u64]) {
    assert!(!sequences.is_empty(), "{who} received nothing");
    for pair in sequences.windows(2) {
        assert_eq!(
            pair[1],
            pair[0] + 1,
            "{who}: gap or disorder in {sequences:?}"
        );
    }
}

#[test]
fn every_subscriber_receives_every_depth_in_order() {
    let prefix = unique_prefix("daemon-order");
    // Every subscriber may queue all 45 depth maps (tests/fixtures/buffered-streams.toml), so
    // none loses one however the machine schedules it.
    let config = repo_path("tests/fixtures/buffered-streams.toml");
    // Subscribers first: they connect as soon as the daemon creates the services.
    // The idle timeout only bounds a broken test: they are stopped once they show the last.
    let echoes = [
        spawn_echo(&prefix, "depth", &["--idle-timeout-s", "60"]),
        spawn_echo(&prefix, "cloud", &["--idle-timeout-s", "60"]),
    ];
    let python = spawn_python_subscriber(&prefix);
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    let mut daemon = spawn_daemon_with(&prefix, 45, &["--config".as_ref(), config.as_os_str()]);
    let started = Instant::now();
    let mut sdk_sequences = Vec::new();
    // Until the daemon has exited and the queue is empty (no quiet window).
    while started.elapsed() < DEADLINE {
        let exited = daemon.try_wait().expect("daemon status").is_some();
        let Some(message) = depth.recv(Duration::from_millis(100)).expect("receive") else {
            if exited {
                break;
            }
            continue;
        };
        {
            let header = message.header();
            assert_eq!(message.data().len(), 640 * 400);
            assert_eq!((header.width, header.height), (640, 400));
            assert_eq!(header.model_id(), "tiny-student.onnx");
            let valid = message.data().iter().filter(|d| d.is_finite()).count();
            assert!(valid > 640 * 400 / 2, "most pixels have depth");
            sdk_sequences.push(header.sequence);
        }
    }
    let status = daemon.wait().expect("daemon exits");
    assert!(status.success(), "daemon failed: {status}");
    assert_consecutive("SDK depth subscriber", &sdk_sequences);
    let last = *sdk_sequences.last().expect("depth maps");
    let [depth_echo, cloud_echo] = echoes;
    let (depth_lines, _) = sequences_until(depth_echo, last, echo_sequence);
    let (cloud_lines, _) = sequences_until(cloud_echo, last, echo_sequence);
    assert_consecutive("echo depth", &depth_lines);
    assert_consecutive("echo cloud", &cloud_lines);
    // It prints every message it takes, and every one it refuses as `invalid ...`.
    let (python_lines, printed) = sequences_until(python, last, python_sequence);
    assert!(
        !printed.iter().any(|line| line.starts_with("invalid")),
        "the Python subscriber refused messages: {printed:?}"
    );
    assert_consecutive("python depth", &python_lines);
    // Everyone kept up, so everyone saw the same last message.
    assert_eq!(depth_lines.last(), sdk_sequences.last());
    assert_eq!(cloud_lines.last(), sdk_sequences.last());
    assert_eq!(python_lines.last(), sdk_sequences.last());
}

#[test]
fn capture_and_inference_run_as_separate_processes() {
    let prefix = unique_prefix("daemon-split");
    let client = Client::new(&prefix).expect("client");
    let mut frames = client.frames("cam0").expect("frame subscriber");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    let mut worker = binary()
        .args(["infer-worker", "--prefix", &prefix])
        .arg("--model")
        .arg(tiny_model())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("infer-worker starts");
    let mut capture = binary()
        .args(["capture", "--prefix", &prefix])
        .stderr(Stdio::inherit())
        .spawn()
        .expect("capture starts");
    let depth_sequences = receive_depth(&mut depth, 5);
    assert_eq!(depth_sequences.len(), 5, "depth from the separate worker");
    assert_consecutive("depth subscriber", &depth_sequences);
    // Another reader of the raw frames (a SLAM, say) beside the worker.
    let started = Instant::now();
    let mut frame_sequences = Vec::new();
    while frame_sequences.len() < 10 && started.elapsed() < DEADLINE {
        if let Some(frame) = frames.recv(Duration::from_millis(100)).expect("frame") {
            assert_eq!(frame.data().len(), 640 * 400);
            frame_sequences.push(frame.header().sequence);
        }
    }
    assert_eq!(frame_sequences.len(), 10, "frames beside the worker");
    for child in [&capture, &worker] {
        signal(child, "-TERM");
    }
    assert!(
        worker.wait().expect("worker exits").success(),
        "infer-worker after SIGTERM"
    );
    assert!(
        capture.wait().expect("capture exits").success(),
        "capture after SIGTERM"
    );
}

#[test]
fn a_second_daemon_on_the_same_cameras_fails_clearly() {
    let prefix = unique_prefix("daemon-second");
    let mut first = spawn_daemon(&prefix, 100_000);
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    assert_eq!(
        receive_depth(&mut depth, 1).len(),
        1,
        "the first daemon runs"
    );
    let second = binary()
        .args(["run", "--prefix", &prefix, "--frames", "10"])
        .arg("--model")
        .arg(tiny_model())
        .stderr(Stdio::piped())
        .output()
        .expect("second daemon runs");
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "the second daemon must fail");
    assert!(
        stderr.contains("cam0") && stderr.contains("already published"),
        "error: {stderr}"
    );
    // The first one is unharmed.
    let more = receive_depth(&mut depth, 2);
    assert_eq!(more.len(), 2, "the first daemon goes on");
    signal(&first, "-TERM");
    assert!(first.wait().expect("exit").success());
}

#[test]
fn a_killed_subscriber_disturbs_neither_the_daemon_nor_the_others() {
    let prefix = unique_prefix("daemon-sigkill");
    let victim = spawn_echo(&prefix, "depth", &[]);
    // Stopped once it shows the last depth map; the idle timeout only bounds a broken test.
    let survivor = spawn_echo(&prefix, "depth", &["--idle-timeout-s", "60"]);
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    let mut daemon = spawn_daemon(&prefix, 60);
    let mut sequences = receive_depth(&mut depth, 3);
    let mut victim = victim;
    victim.kill().expect("SIGKILL the victim");
    victim.wait().expect("reaped");
    // Until the daemon has exited and the queue is empty (no quiet window).
    loop {
        let exited = daemon.try_wait().expect("daemon status").is_some();
        if let Some(message) = depth.recv(Duration::from_millis(100)).expect("receive") {
            sequences.push(message.header().sequence);
        } else if exited {
            break;
        }
    }
    assert!(daemon.wait().expect("daemon exits").success());
    assert_consecutive("SDK subscriber", &sequences);
    let last = *sequences.last().expect("depth maps");
    let (survivor_lines, _) = sequences_until(survivor, last, echo_sequence);
    assert_consecutive("surviving echo", &survivor_lines);
    assert_eq!(survivor_lines.last(), sequences.last());
}

#[test]
fn subscribers_survive_a_daemon_restart() {
    let prefix = unique_prefix("daemon-restart");
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    let mut calibration = client.calibration("cam0").expect("calibration subscriber");
    let mut first = spawn_daemon(&prefix, 100_000);
    assert_eq!(
        receive_depth(&mut depth, 3).len(),
        3,
        "the first daemon runs"
    );
    // A crash: no clean-up by the daemon itself.
    first.kill().expect("SIGKILL the daemon");
    first.wait().expect("reaped");
    let mut second = spawn_daemon(&prefix, 100_000);
    let after_restart = receive_depth(&mut depth, 3);
    assert_eq!(after_restart.len(), 3, "the subscriber resumed by itself");
    // The new daemon's sequence numbers start again, and the subscriber says so.
    assert!(after_restart[0] < 3, "{after_restart:?}");
    assert!(depth.stats().publisher_changes >= 1, "{:?}", depth.stats());
    let calibration_message = calibration
        .recv(Duration::from_secs(10))
        .expect("receive")
        .expect("the restarted daemon's calibration");
    assert_eq!(calibration_message.data().width, 640);
    signal(&second, "-TERM");
    assert!(second.wait().expect("exit").success());
}

#[test]
fn a_recording_replays_through_the_daemon() {
    let prefix = unique_prefix("daemon-record");
    let dir = tempfile::tempdir().expect("tempdir");
    let recording = dir.path().join("cam0.mcap");
    let recorder = binary()
        .args([
            "record",
            "--prefix",
            &prefix,
            "--frames",
            "20",
            "--idle-timeout-s",
            "30",
        ])
        .arg("--out")
        .arg(&recording)
        .stderr(Stdio::inherit())
        .spawn()
        .expect("record starts");
    // The recorder takes the first 20 frames (and depth maps) it sees of a running daemon, so
    // when it subscribed does not matter.
    let mut daemon = spawn_daemon(&prefix, 100_000);
    let output = recorder.wait_with_output().expect("record exits");
    assert!(output.status.success(), "record failed");
    signal(&daemon, "-TERM");
    assert!(daemon.wait().expect("daemon exits").success());
    let options = fisheye_depth::capture::replay::ReplayOptions::default();
    let mut replay =
        fisheye_depth::capture::replay::open_replay(&recording, &options).expect("replay opens");
    assert_eq!((replay.width(), replay.height()), (640, 400));
    let mut pixels = vec![0u8; 640 * 400];
    let mut frames = 0;
    while let Ok(fisheye_depth::capture::Next::Frame(_)) = replay.next_frame(&mut pixels) {
        frames += 1;
    }
    assert_eq!(
        frames, 20,
        "every frame recorded, the depth topic not taken for frames"
    );
}

#[test]
fn echo_json_prints_one_object_per_message() {
    let prefix = unique_prefix("daemon-echo-json");
    let mut daemon = spawn_daemon(&prefix, 100_000);
    let depth = spawn_echo(
        &prefix,
        "depth",
        &["--json", "--count", "3", "--idle-timeout-s", "30"],
    );
    let calibration = spawn_echo(
        &prefix,
        "calibration",
        &["--json", "--count", "1", "--idle-timeout-s", "30"],
    );
    let depth = depth.wait_with_output().expect("echo output");
    let calibration = calibration.wait_with_output().expect("echo output");
    signal(&daemon, "-TERM");
    assert!(daemon.wait().expect("daemon exits").success());
    let objects: Vec<serde_json::Value> = String::from_utf8_lossy(&depth.stdout)
        .lines()
        .map(|line| serde_json::from_str(line).unwrap_or_else(|e| panic!("{line}: {e}")))
        .collect();
    assert_eq!(objects.len(), 3);
    for object in &objects {
        assert_eq!(object["stream"], "depth");
        assert!(
            object["median"].as_f64().is_some_and(|m| m > 0.0),
            "{object}"
        );
        assert!(object["sequence"].is_u64() && object["frame_sequence"].is_u64());
    }
    let sequences: Vec<u64> = objects
        .iter()
        .filter_map(|o| o["sequence"].as_u64())
        .collect();
    assert!(sequences.windows(2).all(|w| w[1] > w[0]), "{sequences:?}");
    let text = String::from_utf8_lossy(&calibration.stdout);
    let object: serde_json::Value = serde_json::from_str(text.trim()).expect("one JSON object");
    assert_eq!(object["camera"], "cam0");
    assert_eq!(object["fx_px"].as_f64(), Some(294.0));
}

#[test]
fn a_late_subscriber_gets_the_calibration_at_once() {
    let prefix = unique_prefix("daemon-calibration");
    let mut daemon = spawn_daemon(&prefix, 150);
    let client = Client::new(&prefix).expect("client");
    // Wait until the daemon streams, then subscribe late.
    let mut depth = client.depth("cam0").expect("depth subscriber");
    wait_for_depth(&mut depth);
    let output = spawn_echo(
        &prefix,
        "calibration",
        &["--count", "1", "--idle-timeout-s", "10"],
    )
    .wait_with_output()
    .expect("echo output");
    // SIGTERM: the daemon stops cleanly.
    signal(&daemon, "-TERM");
    let status = daemon.wait().expect("daemon exits");
    assert!(status.success(), "daemon after SIGTERM: {status}");
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        text.contains("calibration cam0 640x400 fx 294.000"),
        "calibration line: {text}"
    );
}

#[test]
fn both_cameras_of_a_stereo_config_get_depth() {
    let prefix = unique_prefix("daemon-stereo");
    let client = Client::new(&prefix).expect("client");
    let mut left = client.depth("cam0").expect("cam0 depth subscriber");
    let mut right = client.depth("cam1").expect("cam1 depth subscriber");
    let mut daemon = binary()
        .args(["run", "--prefix", &prefix])
        .arg("--config")
        .arg(repo_path("configs/glasses.toml"))
        .arg("--model")
        .arg(tiny_model())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("daemon starts");
    // Both workers share the cores; each camera keeps getting depth, not one starving the other.
    for round in 0..2 {
        for (name, depth) in [("cam0", &mut left), ("cam1", &mut right)] {
            let sequences = receive_depth(depth, 2);
            assert_eq!(sequences.len(), 2, "{name}: depth in round {round}");
            assert_consecutive(name, &sequences);
        }
    }
    signal(&daemon, "-TERM");
    assert!(daemon.wait().expect("daemon exits").success());
}

#[test]
fn every_frame_of_a_recording_becomes_depth_with_every_frame() {
    const FRAMES: u64 = 12;
    let prefix = unique_prefix("daemon-every-frame");
    let dir = tempfile::tempdir().expect("tempdir");
    let recording = dir.path().join("cam0.y8");
    let pixels: Vec<u8> = (0..FRAMES)
        .flat_map(|frame| std::iter::repeat_n(40 + frame as u8 * 10, 640 * 400))
        .collect();
    std::fs::write(&recording, pixels).expect("raw recording");
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    // As fast as the source gives frames, which would make a latest-wins worker skip most.
    let daemon = binary()
        .args(["run", "--prefix", &prefix, "--max-rate", "--every-frame"])
        .arg("--source")
        .arg(&recording)
        .arg("--model")
        .arg(tiny_model())
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("daemon starts");
    let mut frame_sequences = Vec::new();
    let started = Instant::now();
    while started.elapsed() < DEADLINE && frame_sequences.last() != Some(&(FRAMES - 1)) {
        if let Some(message) = depth.recv(Duration::from_millis(100)).expect("receive") {
            frame_sequences.push(message.header().frame_sequence);
        }
    }
    let output = daemon.wait_with_output().expect("daemon exits");
    let log = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "daemon failed: {log}");
    assert_consecutive("depth of the recording's frames", &frame_sequences);
    assert_eq!(frame_sequences.last(), Some(&(FRAMES - 1)), "{log}");
    let stopped = log
        .lines()
        .find(|line| line.contains("inference stopped"))
        .unwrap_or_else(|| panic!("no `inference stopped` line: {log}"));
    assert!(
        stopped.contains(&format!("frames_out={FRAMES}")) && stopped.contains("skipped=0"),
        "{stopped}"
    );
}

/// What a service manager received on its notification socket, one datagram per state.
fn notifications(socket: &std::os::unix::net::UnixDatagram, until: &str) -> Vec<String> {
    let mut states = Vec::new();
    let started = Instant::now();
    let mut buffer = [0u8; 256];
    while started.elapsed() < DEADLINE && !states.iter().any(|s| s == until) {
        if let Ok(n) = socket.recv(&mut buffer) {
            states.push(String::from_utf8_lossy(&buffer[..n]).into_owned());
        }
    }
    states
}

#[test]
fn under_systemd_the_daemon_says_ready_and_feeds_the_watchdog_while_depth_flows() {
    let prefix = unique_prefix("notify");
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("notify.sock");
    let socket = std::os::unix::net::UnixDatagram::bind(&path).expect("bind");
    socket
        .set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    // A 0.4 s watchdog: a ping is due every 0.2 s while depth maps keep coming; 45 frames at the
    // camera's 30 Hz run for 1.5 s.
    let mut daemon = binary()
        .args(["run", "--prefix", &prefix, "--frames", "45"])
        .arg("--model")
        .arg(tiny_model())
        .env("NOTIFY_SOCKET", &path)
        .env("WATCHDOG_USEC", "400000")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("daemon starts");
    let states = notifications(&socket, "STOPPING=1");
    assert!(daemon.wait().expect("exit").success());
    let ready = states.iter().position(|s| s == "READY=1");
    let ping = states.iter().position(|s| s == "WATCHDOG=1");
    let stopping = states.iter().position(|s| s == "STOPPING=1");
    assert!(
        ready.is_some() && ping.is_some() && stopping.is_some(),
        "{states:?}"
    );
    assert!(ready < ping && ping < stopping, "{states:?}");
}

#[test]
fn the_shipped_systemd_unit_is_valid() {
    let unit = std::fs::read_to_string(repo_path("deploy/fisheye-depth.service")).expect("unit");
    for line in ["Type=notify", "Restart=on-failure", "WatchdogSec="] {
        assert!(unit.lines().any(|l| l.starts_with(line)), "{line} missing");
    }
    let Ok(output) = Command::new("systemd-analyze").arg("--version").output() else {
        eprintln!("systemd-analyze is not installed: only the unit's keys were checked");
        return;
    };
    assert!(output.status.success());
    // The unit as installed, with the binary and config of this checkout.
    let dir = tempfile::tempdir().expect("temp dir");
    let copy = dir.path().join("fisheye-depth.service");
    let exe = env!("CARGO_BIN_EXE_fisheye-depth");
    let config = repo_path("configs/glasses.toml");
    let text = unit.replace("/usr/local/bin/fisheye-depth", exe).replace(
        "/etc/fisheye-depth/configs/glasses.toml",
        &config.display().to_string(),
    );
    std::fs::write(&copy, text).expect("write");
    let output = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&copy)
        .output()
        .expect("systemd-analyze runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success() && !stderr.contains("fisheye-depth.service"),
        "systemd-analyze verify: {stderr}"
    );
}
