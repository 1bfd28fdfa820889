//! The daemon under faults, with real processes: a slow subscriber, a source that fails mid-run,
//! a shared-memory budget that does not fit, a corrupt model, SIGTERM under load; and what it
//! exposes (shared-memory permissions, no network sockets).

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fisheye_depth_client::Client;

use crate::common::{binary, signal, tiny_model, unique_prefix, wait_for_depth, DEADLINE};

const FRAME_BYTES: usize = 640 * 400;

fn daemon(prefix: &str) -> Command {
    let mut command = binary();
    command
        .args(["run", "--prefix", prefix])
        .arg("--model")
        .arg(tiny_model());
    command
}

fn stderr_of(mut child: Child) -> (std::process::ExitStatus, String) {
    let mut text = String::new();
    if let Some(mut stderr) = child.stderr.take() {
        let _ = stderr.read_to_string(&mut text);
    }
    (child.wait().expect("exit"), text)
}

/// Streams whose subscribers may each queue up to `buffer` messages.
fn buffered_streams_config(dir: &std::path::Path, buffer: usize) -> std::path::PathBuf {
    let path = dir.join("buffered.toml");
    std::fs::write(
        &path,
        format!(
            "[streams]\nmax-subscribers = 4\nsubscriber-buffer-size = {buffer}\ncloud-stride = 2\n"
        ),
    )
    .expect("config");
    path
}

#[test]
fn a_slow_subscriber_sees_counted_drops_and_the_fast_one_everything() {
    // The fast subscriber's buffer holds every depth map of the run, so it loses nothing however
    // the machine schedules it; the slow one queues a single message and sleeps.
    const FRAMES: usize = 30;
    let dir = tempfile::tempdir().expect("tempdir");
    let config = buffered_streams_config(dir.path(), FRAMES + 2);
    let prefix = unique_prefix("fault-slow");
    let client = Client::new(&prefix).expect("client");
    let mut fast = client.depth("cam0").expect("fast subscriber");
    let slow_prefix = prefix.clone();
    // Set once the daemon has exited: from then on an empty queue means the end.
    let daemon_done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let slow_done = std::sync::Arc::clone(&daemon_done);
    let slow = std::thread::spawn(move || {
        let client = Client::new(&slow_prefix).expect("client");
        let mut slow = client
            .subscribe_with_buffer::<fisheye_depth_client::DepthStream>("cam0", 1)
            .expect("slow subscriber");
        let mut sequences = Vec::new();
        loop {
            // Read before receiving: every message was sent before an exit seen here.
            let ended = slow_done.load(std::sync::atomic::Ordering::Acquire);
            if let Some(message) = slow.recv(Duration::from_millis(100)).expect("receive") {
                sequences.push(message.header().sequence);
                drop(message);
                // Much slower than the daemon.
                std::thread::sleep(Duration::from_millis(400));
            } else if ended {
                break;
            }
        }
        (sequences, slow.stats())
    });
    let mut child = daemon(&prefix)
        .arg("--config")
        .arg(&config)
        .args(["--frames", &FRAMES.to_string(), "--max-rate"])
        .stderr(Stdio::inherit())
        .spawn()
        .expect("daemon");
    let mut fast_sequences = Vec::new();
    // Until the daemon has exited and the queue is empty: events, not a quiet window.
    loop {
        let exited = child.try_wait().expect("daemon status").is_some();
        if let Some(message) = fast.recv(Duration::from_millis(100)).expect("receive") {
            fast_sequences.push(message.header().sequence);
        } else if exited {
            break;
        }
    }
    assert!(child.wait().expect("daemon exits").success());
    daemon_done.store(true, std::sync::atomic::Ordering::Release);
    let (slow_sequences, slow_stats) = slow.join().expect("slow thread");
    for pair in fast_sequences.windows(2) {
        assert_eq!(pair[1], pair[0] + 1, "the fast subscriber lost nothing");
    }
    assert!(fast_sequences.len() >= 10, "{fast_sequences:?}");
    // Never stale data presented as fresh: strictly increasing, and every gap counted.
    for pair in slow_sequences.windows(2) {
        assert!(pair[1] > pair[0], "out of order: {slow_sequences:?}");
    }
    let gaps: u64 = slow_sequences.windows(2).map(|p| p[1] - p[0] - 1).sum();
    assert!(
        gaps > 0,
        "the slow subscriber should have lost some: {slow_sequences:?}"
    );
    assert_eq!(slow_stats.lost, gaps, "{slow_stats:?}");
}

#[test]
fn a_recording_truncated_mid_run_is_reported_retried_per_config_and_the_daemon_goes_on() {
    let prefix = unique_prefix("fault-truncated");
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("retry.toml");
    std::fs::write(
        &config,
        "[capture]\nretry-initial-ms = 37\nretry-max-ms = 300\n",
    )
    .expect("config");
    let recording = dir.path().join("cam0.raw");
    let frames: Vec<u8> = (0..30 * FRAME_BYTES)
        .map(|i| (i / 640 % 256) as u8)
        .collect();
    std::fs::write(&recording, &frames).expect("raw recording");
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    let child = daemon(&prefix)
        .arg("--config")
        .arg(&config)
        .arg("--source")
        .arg(&recording)
        .args(["--loop"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("daemon");
    wait_for_depth(&mut depth);
    // The recording is cut to two and a half frames while the daemon reads it.
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(&recording)
        .expect("open");
    file.set_len((FRAME_BYTES * 5 / 2) as u64)
        .expect("truncate");
    drop(file);
    // It keeps publishing from what is left, looping.
    let mut received = 0;
    let started = Instant::now();
    while received < 10 && started.elapsed() < DEADLINE {
        if depth
            .recv(Duration::from_millis(100))
            .expect("receive")
            .is_some()
        {
            received += 1;
        }
    }
    assert_eq!(received, 10, "the daemon stayed up and went on");
    signal(&child, "-TERM");
    let (status, stderr) = stderr_of(child);
    assert!(status.success(), "{status}: {stderr}");
    assert!(
        stderr.contains("source failed") && stderr.contains("cam0.raw"),
        "the failure is reported, naming the file: {stderr}"
    );
    // Frames flow between the failures, so every retry waits the configured first delay.
    assert!(
        stderr.contains("retry_in_ms=37"),
        "the retry follows [capture]: {stderr}"
    );
}

#[test]
fn a_budget_larger_than_shared_memory_is_refused_at_start_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("huge.toml");
    // A 4000x3000 camera whose clouds alone would take 64 x (16 + 16) + 18 samples of 144 MB.
    std::fs::write(
        &config,
        "[[camera]]\nname = \"cam0\"\nwidth = 4000\nheight = 3000\nfx-px = 1000.0\nfy-px = 1000.0\n\
         cx-px = 2000.0\ncy-px = 1500.0\ndistortion = [0.0, 0.0, 0.0, 0.0]\n\n\
         [streams]\nmax-subscribers = 64\nsubscriber-buffer-size = 16\n\
         subscriber-max-borrowed-samples = 16\nhistory-size = 16\n",
    )
    .expect("config");
    let prefix = unique_prefix("fault-budget");
    let output = daemon(&prefix)
        .arg("--config")
        .arg(&config)
        .args(["--frames", "1"])
        .output()
        .expect("daemon runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("shared memory") && stderr.contains("/dev/shm") && stderr.contains("bytes"),
        "{stderr}"
    );
}

#[test]
fn a_corrupt_model_is_a_clear_error_at_start() {
    let dir = tempfile::tempdir().expect("tempdir");
    let model = dir.path().join("corrupt.onnx");
    let mut bytes = std::fs::read(tiny_model()).expect("tiny model");
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&model, &bytes).expect("corrupt model");
    let prefix = unique_prefix("fault-model");
    let output = binary()
        .args(["run", "--prefix", &prefix, "--frames", "1"])
        .arg("--model")
        .arg(&model)
        .output()
        .expect("daemon runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("corrupt.onnx") && stderr.contains("cannot load the depth model"),
        "{stderr}"
    );
}

/// The services whose names start with `prefix`, as iceoryx2 lists them.
fn services_with_prefix(prefix: &str) -> Vec<String> {
    let mut names = Vec::new();
    let config = iceoryx2::config::Config::default();
    let _ =
        <iceoryx2::service::ipc::Service as iceoryx2::service::Service>::list(&config, |service| {
            let name = service.static_details.name().to_string();
            if name.starts_with(prefix) {
                names.push(name);
            }
            iceoryx2::prelude::CallbackProgression::Continue
        });
    names
}

#[test]
fn sigterm_under_load_exits_cleanly_and_leaves_no_service_behind() {
    let prefix = unique_prefix("fault-sigterm");
    let child = daemon(&prefix)
        .args(["--max-rate"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("daemon");
    {
        let client = Client::new(&prefix).expect("client");
        let mut subscribers: Vec<_> = (0..4)
            .map(|_| client.depth("cam0").expect("subscriber"))
            .collect();
        for subscriber in &mut subscribers {
            wait_for_depth(subscriber);
        }
        assert!(
            !services_with_prefix(&prefix).is_empty(),
            "services while running"
        );
        // Subscribers leave before the daemon, so nothing keeps the services alive.
    }
    signal(&child, "-TERM");
    // The exit is the event waited for; no clock is read (a daemon that never exits hangs
    // the test, which the harness reports).
    let (status, stderr) = stderr_of(child);
    assert!(status.success(), "{status}: {stderr}");
    let left = services_with_prefix(&prefix);
    assert!(left.is_empty(), "services left behind: {left:?}");
}

#[test]
fn shared_memory_is_owner_only_and_no_network_socket_is_open() {
    use std::os::unix::fs::PermissionsExt;
    let prefix = unique_prefix("fault-security");
    let before: std::collections::HashSet<_> = std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    let mut child = daemon(&prefix)
        .stderr(Stdio::inherit())
        .spawn()
        .expect("daemon");
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("subscriber");
    wait_for_depth(&mut depth);
    let created: Vec<_> = std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|path| !before.contains(path))
        .collect();
    assert!(!created.is_empty(), "the daemon's segments are in /dev/shm");
    for path in &created {
        let Ok(metadata) = std::fs::metadata(path) else {
            continue; // another test's segment, already gone
        };
        let mode = metadata.permissions().mode() & 0o777;
        assert_eq!(mode & 0o077, 0, "{} is mode {mode:o}", path.display());
    }
    // Every socket the daemon holds is a local one: none appears in the TCP/UDP tables.
    let pid = child.id();
    let socket_inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .expect("fd list")
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter_map(|target| {
            let target = target.to_string_lossy().into_owned();
            Some(
                target
                    .strip_prefix("socket:[")?
                    .strip_suffix(']')?
                    .to_owned(),
            )
        })
        .collect();
    for table in ["tcp", "tcp6", "udp", "udp6"] {
        let text = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")).unwrap_or_default();
        for line in text.lines().skip(1) {
            let inode = line.split_whitespace().nth(9).unwrap_or_default();
            assert!(
                !socket_inodes.iter().any(|s| s == inode),
                "the daemon holds a {table} socket: {line}"
            );
        }
    }
    child.kill().expect("kill");
    child.wait().expect("reaped");
}
