//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use fisheye_depth::calibration::RigCamera;
use fisheye_depth::config::Config;

/// The example configs whose cameras the camera-model tests cover.
pub const EXAMPLE_CONFIGS: [&str; 3] = [
    "configs/synthetic.toml",
    "configs/glasses.toml",
    "configs/tum-vi-512.toml",
];

/// A path relative to the repository root.
pub fn repo_path(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(relative)
}

/// Every camera of every example config, with the config it came from.
pub fn example_cameras() -> Vec<(&'static str, RigCamera)> {
    let mut cameras = Vec::new();
    for config_path in EXAMPLE_CONFIGS {
        let config = Config::load(&repo_path(config_path))
            .unwrap_or_else(|error| panic!("{config_path}: {error}"));
        cameras.extend(
            config
                .cameras
                .into_iter()
                .map(|camera| (config_path, camera)),
        );
    }
    cameras
}

/// A small seeded generator (SplitMix64), so that sampled test inputs are the same on every run.
pub struct SeededRng(u64);

impl SeededRng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let unit = (self.next_u64() >> 11) as f64 / (1_u64 << 53) as f64;
        lo + (hi - lo) * unit
    }
}

/// Only a bound on how long a broken test hangs, never an assertion on speed.
pub const DEADLINE: Duration = Duration::from_secs(60);

/// The project's binary, logging warnings only.
pub fn binary() -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_fisheye-depth"));
    command.env("RUST_LOG", "warn");
    command
}

/// Runs `command`, which must succeed (else its stdout and stderr are shown), and its output.
pub fn succeed(command: &mut Command) -> std::process::Output {
    let output = command.output().expect("starts");
    assert!(
        output.status.success(),
        "{command:?}: {}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

/// `synth --config CONFIG --out OUT` with `args` (frames, seed, `--stereo`, ...).
pub fn synth(config: &std::path::Path, out: &std::path::Path, args: &[&str]) {
    succeed(
        binary()
            .arg("synth")
            .args(args)
            .arg("--config")
            .arg(config)
            .arg("--out")
            .arg(out),
    );
}

/// The small student that fits the model contract and runs fast.
pub fn tiny_model() -> PathBuf {
    repo_path("tests/fixtures/models/tiny-student.onnx")
}

/// `run` with the tiny student under `prefix`, for ever (100,000 frames), plus
/// `extra` arguments; stdout discarded.
pub fn spawn_tiny_daemon(prefix: &str, extra: &[&std::ffi::OsStr]) -> Child {
    binary()
        .args(["run", "--prefix", prefix, "--frames", "100000"])
        .args(extra)
        .arg("--model")
        .arg(tiny_model())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .expect("daemon starts")
}

/// Sends `signal` (`-TERM`, `-KILL`) to a child.
pub fn signal(child: &Child, signal: &str) {
    let sent = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(sent.success(), "kill {signal}");
}

/// Receives depth until `count` messages came (or the deadline), returning their sequences.
pub fn receive_depth(depth: &mut fisheye_depth_client::DepthSubscriber, count: usize) -> Vec<u64> {
    let started = Instant::now();
    let mut sequences = Vec::new();
    while sequences.len() < count && started.elapsed() < DEADLINE {
        if let Some(message) = depth.recv(Duration::from_millis(100)).expect("receive") {
            sequences.push(message.header().sequence);
        }
    }
    sequences
}

/// Waits for the first depth map of a running daemon.
pub fn wait_for_depth(depth: &mut fisheye_depth_client::DepthSubscriber) {
    assert_eq!(
        receive_depth(depth, 1).len(),
        1,
        "the daemon never published"
    );
}

/// A service-name prefix no other test (or run) uses, so tests run in parallel.
pub fn unique_prefix(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("fisheye-depth-test-{test}-{}-{nanos}", std::process::id())
}

/// The Python of the project's environment (scripts/setup.sh creates it).
pub fn venv_python() -> std::path::PathBuf {
    let cache = std::env::var_os("FISHEYE_DEPTH_CACHE").map_or_else(
        || {
            std::path::PathBuf::from(std::env::var_os("HOME").expect("HOME"))
                .join(".cache/fisheye-depth")
        },
        std::path::PathBuf::from,
    );
    let python = cache.join("venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run ./scripts/setup.sh",
        python.display()
    );
    python
}
