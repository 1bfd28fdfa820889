//! The shared-memory streams across real processes: the test binary runs itself as publisher or
//! subscriber child (`child_process_entry`, selected by environment variables). Each test uses
//! its own service prefix, so tests run in parallel.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fisheye_depth::publish::{
    CameraPublishers, CameraStreamSpec, PublishError, StreamNode, StreamSettings,
};
use fisheye_depth_client::wire::{Calibration, DepthKind, WireError};
use fisheye_depth_client::{Client, ClientError};

use crate::common::unique_prefix;

const CAMERA: &str = "cam0";
const WIDTH: u32 = 32;
const HEIGHT: u32 = 20;
/// Generous: only a bound on how long a broken test hangs, never an assertion.
const DEADLINE: Duration = Duration::from_secs(20);

const ROLE: &str = "FISHEYE_DEPTH_STREAM_TEST_ROLE";
const PREFIX: &str = "FISHEYE_DEPTH_STREAM_TEST_PREFIX";
const COUNT: &str = "FISHEYE_DEPTH_STREAM_TEST_COUNT";
const SUBSCRIBERS: &str = "FISHEYE_DEPTH_STREAM_TEST_SUBSCRIBERS";

fn settings(prefix: &str) -> StreamSettings {
    StreamSettings {
        // Deep queues: at a modest rate no subscriber loses anything even on a loaded machine.
        subscriber_buffer_size: 64,
        ..StreamSettings::with_prefix(prefix)
    }
}

fn spec() -> CameraStreamSpec {
    CameraStreamSpec {
        camera: CAMERA.into(),
        width: WIDTH,
        height: HEIGHT,
        depth_kind: DepthKind::Z,
        cloud_stride: 2,
    }
}

fn calibration() -> Calibration {
    let mut calibration = Calibration {
        width: WIDTH,
        height: HEIGHT,
        fx_px: 10.0,
        fy_px: 10.0,
        cx_px: 16.0,
        cy_px: 10.0,
        theta_max_rad: 1.5,
        ..Calibration::default()
    };
    calibration.set_camera_name(CAMERA);
    calibration
}

fn send_depth(publishers: &CameraPublishers, value: f32) -> u64 {
    let mut loan = publishers.depth.loan().expect("loan");
    loan.header_mut().inference_ns = 1;
    loan.payload_mut().fill(value);
    loan.send().expect("send")
}

fn spawn_child(role: &str, prefix: &str, envs: &[(&str, String)]) -> Child {
    let exe = std::env::current_exe().expect("test binary path");
    let mut command = Command::new(exe);
    command
        .args([
            "stream::child_process_entry",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(ROLE, role)
        .env(PREFIX, prefix)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    for (key, value) in envs {
        command.env(key, value);
    }
    command.spawn().expect("spawn child")
}

/// The `RESULT ...` line a subscriber child printed.
fn child_result(child: Child) -> (bool, String) {
    let output = child.wait_with_output().expect("child output");
    let stdout = String::from_utf8_lossy(&output.stdout);
    // The test harness prints its own text around it on the same line.
    let line = stdout
        .find("RESULT")
        .and_then(|at| stdout[at..].lines().next())
        .unwrap_or(&stdout)
        .to_owned();
    (output.status.success(), line)
}

/// Not a test: the body of the child processes (ignored, and a no-op without the role variable).
#[test]
#[ignore = "runs only as a child process of the stream tests"]
fn child_process_entry() {
    let Ok(role) = std::env::var(ROLE) else {
        return;
    };
    let prefix = std::env::var(PREFIX).expect("prefix");
    let count: u64 = std::env::var(COUNT).map_or(0, |v| v.parse().expect("count"));
    match role.as_str() {
        "publisher" => run_publisher(&prefix, count),
        "subscriber" => run_subscriber(&prefix, count),
        other => panic!("unknown role {other}"),
    }
}

/// Publishes `count` depth maps after `SUBSCRIBERS` subscribers are connected; `count` 0 means
/// publish until killed.
fn run_publisher(prefix: &str, count: u64) {
    let subscribers: usize = std::env::var(SUBSCRIBERS).map_or(0, |v| v.parse().expect("n"));
    let node = StreamNode::new(settings(prefix)).expect("node");
    let publishers = node.camera(&spec()).expect("camera");
    publishers
        .calibration
        .publish(&calibration())
        .expect("calibration");
    let start = Instant::now();
    while publishers.depth.subscriber_count() < subscribers && start.elapsed() < DEADLINE {
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut sent = 0;
    while count == 0 || sent < count {
        publishers.calibration.deliver_history().expect("history");
        send_depth(&publishers, sent as f32);
        sent += 1;
        std::thread::sleep(Duration::from_millis(3));
    }
    // Let the subscribers drain before the publisher's samples go away with it.
    std::thread::sleep(Duration::from_millis(200));
}

/// Receives `count` depth maps and reports whether every sequence number came, in order.
fn run_subscriber(prefix: &str, count: u64) {
    let client = Client::new(prefix).expect("client");
    let mut depth = client.depth(CAMERA).expect("subscriber");
    let mut expected = 0;
    let mut in_order = true;
    let start = Instant::now();
    while expected < count && start.elapsed() < DEADLINE {
        if let Some(message) = depth.recv(Duration::from_millis(200)).expect("recv") {
            let header = message.header();
            in_order &= header.sequence == expected;
            in_order &= message
                .data()
                .iter()
                .all(|&v| v.to_bits() == (header.sequence as f32).to_bits());
            expected = header.sequence + 1;
        }
    }
    let stats = depth.stats();
    println!(
        "RESULT received={} lost={} in_order={in_order}",
        stats.received, stats.lost
    );
    assert!(in_order && stats.received == count && stats.lost == 0);
}

#[test]
fn three_subscriber_processes_receive_every_sequence_number_in_order() {
    let prefix = unique_prefix("fanout");
    let count = 150;
    let subscribers: Vec<Child> = (0..3)
        .map(|_| spawn_child("subscriber", &prefix, &[(COUNT, count.to_string())]))
        .collect();
    let publisher = spawn_child(
        "publisher",
        &prefix,
        &[(COUNT, count.to_string()), (SUBSCRIBERS, "3".into())],
    );
    for subscriber in subscribers {
        let (ok, line) = child_result(subscriber);
        assert!(ok, "subscriber failed: {line}");
        assert_eq!(
            line,
            format!("RESULT received={count} lost=0 in_order=true")
        );
    }
    assert!(child_result(publisher).0);
}

#[test]
fn killing_one_subscriber_leaves_the_others_whole() {
    let prefix = unique_prefix("sigkill");
    let count = 200;
    let mut subscribers: Vec<Child> = (0..3)
        .map(|_| spawn_child("subscriber", &prefix, &[(COUNT, count.to_string())]))
        .collect();
    let publisher = spawn_child(
        "publisher",
        &prefix,
        &[(COUNT, count.to_string()), (SUBSCRIBERS, "3".into())],
    );
    // Mid-stream (the publisher sends for about a second), SIGKILL the first subscriber.
    std::thread::sleep(Duration::from_millis(300));
    let mut victim = subscribers.remove(0);
    victim.kill().expect("SIGKILL");
    victim.wait().expect("reap");
    for subscriber in subscribers {
        let (ok, line) = child_result(subscriber);
        assert!(ok, "subscriber failed: {line}");
        assert_eq!(
            line,
            format!("RESULT received={count} lost=0 in_order=true")
        );
    }
    assert!(child_result(publisher).0);
}

#[test]
fn a_late_subscriber_gets_the_calibration_at_once() {
    let prefix = unique_prefix("calibration");
    let node = StreamNode::new(settings(&prefix)).expect("node");
    let publishers = node.camera(&spec()).expect("camera");
    publishers
        .calibration
        .publish(&calibration())
        .expect("publish");

    let client = Client::new(&prefix).expect("client");
    let mut subscriber = client.calibration(CAMERA).expect("subscriber");
    // What the capture loop does each frame.
    publishers.calibration.deliver_history().expect("history");
    let message = subscriber
        .recv(DEADLINE)
        .expect("recv")
        .expect("the calibration from history");
    assert_eq!(message.data(), &calibration());
    assert_eq!(message.data().camera_name(), CAMERA);
}

#[test]
fn a_header_whose_sizes_disagree_with_the_payload_is_refused() {
    let prefix = unique_prefix("invalid");
    let node = StreamNode::new(settings(&prefix)).expect("node");
    let publishers = node.camera(&spec()).expect("camera");
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth(CAMERA).expect("subscriber");

    let mut loan = publishers.depth.loan().expect("loan");
    loan.header_mut().width = WIDTH + 1;
    loan.send().expect("send");
    send_depth(&publishers, 1.0);

    let error = depth.recv(DEADLINE).expect_err("refused");
    assert!(
        matches!(
            error,
            ClientError::InvalidMessage {
                source: WireError::PayloadLength { .. },
                ..
            }
        ),
        "{error:?}"
    );
    let valid = depth.recv(DEADLINE).expect("recv").expect("the valid one");
    assert_eq!(valid.header().sequence, 1);
    assert_eq!(depth.stats().invalid, 1);
}

#[test]
fn echo_logs_an_invalid_message_and_goes_on() {
    let prefix = unique_prefix("invalid-echo");
    let node = StreamNode::new(settings(&prefix)).expect("node");
    let publishers = node.camera(&spec()).expect("camera");
    let mut echo = crate::common::binary()
        .args(["echo", CAMERA, "depth", "--prefix", &prefix, "--json"])
        .args(["--count", "2", "--idle-timeout-s", "30"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("echo starts");
    // Invalid then valid messages until the echo has had two valid ones (it may connect late).
    let started = Instant::now();
    let output = loop {
        let mut loan = publishers.depth.loan().expect("loan");
        loan.header_mut().width = WIDTH + 1;
        loan.send().expect("send");
        send_depth(&publishers, 1.0);
        std::thread::sleep(Duration::from_millis(50));
        if started.elapsed() > DEADLINE || echo.try_wait().expect("echo status").is_some() {
            break echo.wait_with_output().expect("echo output");
        }
    };
    assert!(
        output.status.success(),
        "one invalid message does not end the echo"
    );
    let objects = String::from_utf8_lossy(&output.stdout)
        .lines()
        .filter(|line| line.contains("\"stream\":\"depth\""))
        .count();
    assert_eq!(objects, 2);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("invalid message skipped"), "{stderr}");
}

#[test]
fn send_copy_refuses_a_payload_of_the_wrong_length_and_sends_nothing() {
    let prefix = unique_prefix("copy-length");
    let node = StreamNode::new(settings(&prefix)).expect("node");
    let publishers = node.camera(&spec()).expect("camera");
    let client = Client::new(&prefix).expect("client");
    let mut frame = client.frames(CAMERA).expect("subscriber");
    let len = publishers.frame.payload_len();
    let header = *publishers.frame.loan().expect("loan").header();
    for wrong in [len - 1, len + 1, 0] {
        let error = publishers
            .frame
            .send_copy(&header, &vec![7u8; wrong])
            .expect_err("wrong length");
        assert!(
            matches!(error, PublishError::PayloadLength { expected, found, .. }
                if expected == len && found == wrong),
            "{error:?}"
        );
    }
    publishers
        .frame
        .send_copy(&header, &vec![9u8; len])
        .expect("right length");
    let message = frame.recv(DEADLINE).expect("recv").expect("the one sent");
    assert!(message.data().iter().all(|&v| v == 9));
    assert!(
        frame.try_recv().expect("recv").is_none(),
        "only one was sent"
    );
}

#[test]
fn a_second_publisher_on_the_same_camera_is_refused() {
    let prefix = unique_prefix("second");
    let node = StreamNode::new(settings(&prefix)).expect("node");
    let _first = node.camera(&spec()).expect("camera");
    let second = StreamNode::new(settings(&prefix)).expect("node");
    let error = second.camera(&spec()).expect_err("refused");
    assert!(
        matches!(
            error,
            fisheye_depth::publish::PublishError::AlreadyPublished { .. }
        ),
        "{error:?}"
    );
}

#[test]
fn a_running_subscriber_picks_up_a_restarted_publisher() {
    let prefix = unique_prefix("restart");
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth(CAMERA).expect("subscriber");

    let mut first = spawn_child("publisher", &prefix, &[(COUNT, "0".into())]);
    let start = Instant::now();
    let mut got_first = false;
    while !got_first && start.elapsed() < DEADLINE {
        got_first = depth
            .recv(Duration::from_millis(200))
            .expect("recv")
            .is_some();
    }
    assert!(got_first, "no message from the first publisher");
    first.kill().expect("SIGKILL");
    first.wait().expect("reap");

    let mut second = spawn_child("publisher", &prefix, &[(COUNT, "0".into())]);
    let start = Instant::now();
    let mut got_second = false;
    while !got_second && start.elapsed() < DEADLINE {
        // Messages of the first publisher may still be queued; wait for the new one's.
        if depth
            .recv(Duration::from_millis(200))
            .expect("recv")
            .is_some()
        {
            got_second = depth.stats().publisher_changes >= 1;
        }
    }
    second.kill().expect("SIGKILL");
    second.wait().expect("reap");
    assert!(
        got_second,
        "no message after the restart: {:?}",
        depth.stats()
    );
}

/// The async subscriber (the SDK's `tokio` feature) through the same crash: the publisher is
/// killed, so only the subscriber's own checks (a stalled stream, dead nodes) or the new
/// publisher's cleanup can show that it went away.
#[test]
fn a_running_async_subscriber_picks_up_a_killed_and_restarted_publisher() {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    runtime.block_on(async {
        let prefix = unique_prefix("restart-async");
        let client = Client::new(&prefix).expect("client");
        let mut depth = client.depth(CAMERA).expect("subscriber").into_async();

        let mut first = spawn_child("publisher", &prefix, &[(COUNT, "0".into())]);
        let message = tokio::time::timeout(DEADLINE, depth.recv_async())
            .await
            .expect("a message from the first publisher")
            .expect("recv");
        drop(message);
        first.kill().expect("SIGKILL");
        first.wait().expect("reap");

        let mut second = spawn_child("publisher", &prefix, &[(COUNT, "0".into())]);
        let start = Instant::now();
        let mut got_second = false;
        while !got_second && start.elapsed() < DEADLINE {
            // Messages of the first publisher may still be queued; wait for the new one's.
            let slice = tokio::time::timeout(Duration::from_millis(200), depth.recv_async());
            if let Ok(message) = slice.await {
                message.expect("recv");
                got_second = depth.stats().publisher_changes >= 1;
            }
        }
        second.kill().expect("SIGKILL");
        second.wait().expect("reap");
        assert!(
            got_second,
            "no message after the restart: {:?}",
            depth.stats()
        );
    });
}

#[test]
fn the_worker_takes_the_newest_frame_and_counts_the_skipped() {
    let prefix = unique_prefix("latest");
    let node = StreamNode::new(settings(&prefix)).expect("node");
    let publishers = node.camera(&spec()).expect("camera");
    let mut frames = node.frame_subscriber(CAMERA).expect("subscriber");
    for value in 0..5u8 {
        let mut loan = publishers.frame.loan().expect("loan");
        loan.payload_mut().fill(value);
        loan.send().expect("send");
    }
    let newest = frames
        .recv_latest(DEADLINE)
        .expect("recv")
        .expect("a frame");
    assert_eq!(newest.header().sequence, 4);
    assert!(newest.data().iter().all(|&pixel| pixel == 4));
    assert_eq!(newest.data().len(), (WIDTH * HEIGHT) as usize);
    drop(newest);
    assert_eq!(frames.stats().skipped, 4);
    assert!(frames.try_recv().expect("try_recv").is_none());
}

mod newer {
    // The derive names the trait unqualified: it must be in scope.
    use iceoryx2::prelude::ZeroCopySend;

    /// A later wire version's depth header, as a newer service would publish it.
    #[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
    #[repr(C)]
    #[type_name("fisheye_depth_DepthHeader_v5")]
    pub struct DepthHeaderV5 {
        pub wire_version: u32,
        pub more: u32,
    }
}

#[test]
fn an_old_client_reports_the_wire_version_it_found() {
    use iceoryx2::prelude::{ipc_threadsafe, AttributeSpecifier, NodeBuilder, ServiceName};
    let prefix = unique_prefix("version");
    let node = NodeBuilder::new()
        .config(&iceoryx2::config::Config::default())
        .create::<ipc_threadsafe::Service>()
        .expect("node");
    let name = format!("{prefix}/{CAMERA}/depth");
    let attributes = AttributeSpecifier::new()
        .define(
            &"fisheye-depth.wire-version".try_into().expect("key"),
            &"5".try_into().expect("value"),
        )
        .expect("attribute");
    let _service = node
        .service_builder(&ServiceName::new(&name).expect("name"))
        .publish_subscribe::<[f32]>()
        .user_header::<newer::DepthHeaderV5>()
        .create_with_attributes(&attributes)
        .expect("a newer service");

    let client = Client::new(&prefix).expect("client");
    let error = client.depth(CAMERA).expect_err("refused");
    assert!(
        matches!(
            error,
            ClientError::WireVersionMismatch {
                expected: 4,
                found: Some(5),
                ..
            }
        ),
        "{error:?}"
    );
}

/// Three frames stamped 10 ms apart, then the end; it can start over.
struct ThreeFrames {
    next: u64,
}

impl fisheye_depth::capture::FrameSource for ThreeFrames {
    fn width(&self) -> u32 {
        WIDTH
    }

    fn height(&self) -> u32 {
        HEIGHT
    }

    fn next_frame(
        &mut self,
        pixels: &mut [u8],
    ) -> Result<fisheye_depth::capture::Next, fisheye_depth::capture::SourceError> {
        if self.next == 3 {
            return Ok(fisheye_depth::capture::Next::EndOfStream);
        }
        pixels.fill(self.next as u8);
        let meta = fisheye_depth::capture::FrameMeta {
            sequence: self.next,
            timestamp_ns: 1_000 + self.next * 10_000_000,
            ..fisheye_depth::capture::FrameMeta::default()
        };
        self.next += 1;
        Ok(fisheye_depth::capture::Next::Frame(meta))
    }

    fn rewind(&mut self) -> Result<(), fisheye_depth::capture::SourceError> {
        self.next = 0;
        Ok(())
    }
}

/// The capture loop reads its source through `Paced`: a looped recording is one continuous
/// stream, its source timestamps increasing across the restarts (they started over at each
/// rewind before), and a source without looping ends after its frames.
#[test]
fn a_looped_source_is_one_continuous_stream_and_an_unlooped_one_ends() {
    use fisheye_depth::capture::pacing::{Paced, Pacing, PacingSpeed};
    use fisheye_depth::capture::retry::RetrySettings;
    use fisheye_depth::pipeline::{CaptureLoop, CaptureStep, Progress};

    for looping in [true, false] {
        let prefix = unique_prefix(if looping { "looped" } else { "unlooped" });
        let node = StreamNode::new(settings(&prefix)).expect("node");
        let publishers = node.capture_publishers(&spec()).expect("capture services");
        let mut capture = CaptureLoop {
            camera: CAMERA.into(),
            source: Paced::new(
                Box::new(ThreeFrames { next: 0 }),
                Pacing::new(PacingSpeed::Max, looping),
            ),
            frames: publishers.frame,
            calibration: publishers.calibration,
            calibration_message: calibration(),
            max_frames: None,
            source_retry: RetrySettings::default(),
            gate: None,
            progress: Progress::default(),
        };
        let client = Client::new(&prefix).expect("client");
        let mut frames = client.frames(CAMERA).expect("frame subscriber");
        let mut state = capture.start();
        let mut stamps = Vec::new();
        for step in 0..7 {
            let result = capture.step(&mut state);
            if !looping && step >= 3 {
                assert_eq!(result, CaptureStep::Ended);
                continue;
            }
            assert_eq!(result, CaptureStep::Sent, "step {step}");
            let message = frames.recv(DEADLINE).expect("receive").expect("a frame");
            stamps.push(message.header().source_timestamp_ns);
        }
        assert_eq!(stamps.len(), if looping { 7 } else { 3 });
        assert!(
            stamps.windows(2).all(|pair| pair[1] > pair[0]),
            "looping {looping}: {stamps:?}"
        );
    }
}
