//! The daemon as users run it: `fisheye-depth run` on the synthetic camera in its own process,
//! with subscribers in other processes (`echo`) and in this one (the client SDK).

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fisheye_depth_client::Client;

use crate::common::{repo_path, unique_prefix};

/// Only a bound on how long a broken test hangs, never an assertion on speed.
const DEADLINE: Duration = Duration::from_secs(60);

fn binary() -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_fisheye-depth"));
    command.env("RUST_LOG", "warn");
    command
}

fn spawn_daemon(prefix: &str, frames: u32) -> Child {
    binary()
        .args(["run", "--prefix", prefix, "--frames", &frames.to_string()])
        .arg("--model")
        .arg(repo_path("tests/fixtures/models/tiny-student.onnx"))
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("daemon starts")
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

/// The sequence numbers of the `<stream> seq N ...` lines an echo printed.
fn echoed_sequences(child: Child) -> Vec<u64> {
    let output = child.wait_with_output().expect("echo output");
    assert!(output.status.success(), "echo failed");
    BufReader::new(&output.stdout[..])
        .lines()
        .map_while(Result::ok)
        .filter_map(|line| {
            let mut words = line.split_whitespace();
            (words.nth(1) == Some("seq")).then(|| words.next()?.parse().ok())?
        })
        .collect()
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
    // Subscribers first: they connect as soon as the daemon creates the services.
    let echoes = [
        spawn_echo(&prefix, "depth", &["--idle-timeout-s", "4"]),
        spawn_echo(&prefix, "cloud", &["--idle-timeout-s", "4"]),
    ];
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    let mut daemon = spawn_daemon(&prefix, 45);
    let started = Instant::now();
    let mut sdk_sequences = Vec::new();
    let mut last_message = Instant::now();
    while started.elapsed() < DEADLINE && last_message.elapsed() < Duration::from_secs(4) {
        if let Some(message) = depth.recv(Duration::from_millis(100)).expect("receive") {
            let header = message.header();
            assert_eq!(message.data().len(), 640 * 400);
            assert_eq!((header.width, header.height), (640, 400));
            assert_eq!(header.model_id(), "tiny-student.onnx");
            let valid = message.data().iter().filter(|d| d.is_finite()).count();
            assert!(valid > 640 * 400 / 2, "most pixels have depth");
            sdk_sequences.push(header.sequence);
            last_message = Instant::now();
        }
    }
    let status = daemon.wait().expect("daemon exits");
    assert!(status.success(), "daemon failed: {status}");
    assert_consecutive("SDK depth subscriber", &sdk_sequences);
    let [depth_echo, cloud_echo] = echoes;
    let depth_lines = echoed_sequences(depth_echo);
    let cloud_lines = echoed_sequences(cloud_echo);
    assert_consecutive("echo depth", &depth_lines);
    assert_consecutive("echo cloud", &cloud_lines);
    // Everyone kept up, so everyone saw the same last message.
    assert_eq!(depth_lines.last(), sdk_sequences.last());
    assert_eq!(cloud_lines.last(), sdk_sequences.last());
}

#[test]
fn a_late_subscriber_gets_the_calibration_at_once() {
    let prefix = unique_prefix("daemon-calibration");
    let mut daemon = spawn_daemon(&prefix, 150);
    let client = Client::new(&prefix).expect("client");
    // Wait until the daemon streams, then subscribe late.
    let mut depth = client.depth("cam0").expect("depth subscriber");
    let started = Instant::now();
    while depth
        .recv(Duration::from_millis(100))
        .expect("receive")
        .is_none()
    {
        assert!(started.elapsed() < DEADLINE, "the daemon never published");
    }
    let output = spawn_echo(
        &prefix,
        "calibration",
        &["--count", "1", "--idle-timeout-s", "10"],
    )
    .wait_with_output()
    .expect("echo output");
    // SIGTERM: the daemon stops cleanly.
    let terminated = Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(terminated.success());
    let status = daemon.wait().expect("daemon exits");
    assert!(status.success(), "daemon after SIGTERM: {status}");
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        text.contains("calibration cam0 640x400 fx 294.000"),
        "calibration line: {text}"
    );
}
