//! Publish -> receive latency of the shared-memory streams, next to a plain memcpy of the same
//! payload: `cargo bench --bench handoff [-- messages]`.
//!
//! Two set-ups: cross-process (the subscriber is this bench binary started again as a child
//! process, using the client SDK) and cross-thread (a subscriber thread with its own iceoryx2
//! node). Lock-step: the next message is sent after the previous one was received, so the figure
//! is the hand-off itself, not queueing. Latency runs from just before `send` (the payload already
//! written in place) to `recv` returning a validated message in the subscriber, on
//! CLOCK_MONOTONIC, which all processes share. Percentiles, not means: the tail is what a 30 fps
//! pipeline feels.

use std::hint::black_box;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use fisheye_depth::pipeline::monotonic_ns;
use fisheye_depth::publish::{CameraStreamSpec, StreamNode, StreamSettings};
use fisheye_depth_client::wire::DepthKind;
use fisheye_depth_client::Client;

const WIDTH: u32 = 640;
const HEIGHT: u32 = 400;
const CAMERA: &str = "bench";

fn percentile(sorted_ns: &[u64], fraction: f64) -> f64 {
    let index = ((sorted_ns.len() - 1) as f64 * fraction).round() as usize;
    sorted_ns[index] as f64 / 1000.0
}

fn report(name: &str, bytes: usize, mut samples_ns: Vec<u64>) {
    samples_ns.sort_unstable();
    println!(
        "{name:<28} {:>9.1} KiB  p50 {:>8.1} us  p99 {:>8.1} us  max {:>8.1} us  (n = {})",
        bytes as f64 / 1024.0,
        percentile(&samples_ns, 0.5),
        percentile(&samples_ns, 0.99),
        percentile(&samples_ns, 1.0),
        samples_ns.len()
    );
}

fn memcpy_ns(bytes: usize, messages: usize) -> Vec<u64> {
    let source = vec![1u8; bytes];
    let mut destination = vec![0u8; bytes];
    (0..messages)
        .map(|_| {
            let start = Instant::now();
            destination.copy_from_slice(black_box(&source));
            black_box(&destination);
            start.elapsed().as_nanos() as u64
        })
        .collect()
}

/// Which stream a run measures.
#[derive(Clone, Copy)]
enum Kind {
    Frame,
    Depth,
    Cloud,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Self::Frame => "frame",
            Self::Depth => "depth",
            Self::Cloud => "cloud",
        }
    }

    fn parse(name: &str) -> Option<Self> {
        [Self::Frame, Self::Depth, Self::Cloud]
            .into_iter()
            .find(|kind| kind.name() == name)
    }
}

fn spec() -> CameraStreamSpec {
    CameraStreamSpec {
        camera: CAMERA.into(),
        width: WIDTH,
        height: HEIGHT,
        depth_kind: DepthKind::Z,
        cloud_stride: 1,
    }
}

/// Set in the child process: `<kind> <prefix> <messages>`.
const SUBSCRIBER_ROLE: &str = "FISHEYE_DEPTH_HANDOFF_SUBSCRIBER";

/// Subscribes to `kind`'s stream, waits until connected, runs `ready`, then for each of `messages`
/// messages touches the payload and runs `report` with the latency in ns bound to `latency`.
/// A macro because the three subscriber types share no trait.
macro_rules! receive_loop {
    ($kind:expr, $client:expr, $messages:expr, ready: $ready:expr, report: |$latency:ident| $report:expr) => {{
        macro_rules! one_stream {
            ($subscriber:expr) => {{
                let mut subscriber = $subscriber.expect("subscriber");
                while !subscriber.is_connected() {
                    let _ = subscriber.try_recv();
                    std::thread::sleep(Duration::from_millis(1));
                }
                $ready;
                for _ in 0..$messages {
                    let message = subscriber
                        .recv(Duration::from_secs(5))
                        .expect("recv")
                        .expect("in time");
                    let received_ns = monotonic_ns();
                    black_box(message.data()[0]);
                    let sent_ns = message.header().capture_timestamp_monotonic_ns;
                    drop(message);
                    let $latency = received_ns - sent_ns;
                    $report;
                }
            }};
        }
        match $kind {
            Kind::Frame => one_stream!($client.frames(CAMERA)),
            Kind::Depth => one_stream!($client.depth(CAMERA)),
            Kind::Cloud => one_stream!($client.cloud(CAMERA)),
        }
    }};
}

/// Sends `messages` samples of `kind`'s stream, each stamped with the send time, and collects
/// `latency` (an expression that waits for the subscriber's answer) after each.
macro_rules! send_loop {
    ($kind:expr, $publishers:expr, $messages:expr, latency: $latency:expr) => {{
        let mut latencies = Vec::with_capacity($messages);
        macro_rules! one_stream {
            ($publisher:expr) => {{
                for _ in 0..$messages {
                    let mut loan = $publisher.loan().expect("loan");
                    loan.payload_mut()[0] = Default::default();
                    loan.header_mut().capture_timestamp_monotonic_ns = monotonic_ns();
                    loan.send().expect("send");
                    latencies.push($latency);
                }
            }};
        }
        match $kind {
            Kind::Frame => one_stream!($publishers.frame),
            Kind::Depth => one_stream!($publishers.depth),
            Kind::Cloud => one_stream!($publishers.cloud),
        }
        latencies
    }};
}

/// The child: subscribe, say `ready`, then answer every message with its latency in ns (the
/// answer is also the parent's cue to send the next).
fn subscriber_process(role: &str) {
    let mut words = role.split_whitespace();
    let (Some(kind), Some(prefix), Some(messages)) = (
        words.next().and_then(Kind::parse),
        words.next(),
        words.next().and_then(|n| n.parse::<usize>().ok()),
    ) else {
        panic!("bad {SUBSCRIBER_ROLE}: {role}");
    };
    let client = Client::new(prefix).expect("client");
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut answer = |line: &dyn std::fmt::Display| {
        writeln!(out, "{line}").expect("stdout");
        out.flush().expect("stdout");
    };
    receive_loop!(kind, client, messages,
        ready: answer(&"ready"),
        report: |latency| answer(&latency));
}

fn cross_process_ns(kind: Kind, messages: usize) -> Vec<u64> {
    let prefix = format!("fisheye-depth-bench-process-{}", std::process::id());
    let node = StreamNode::new(StreamSettings::with_prefix(&prefix)).expect("node");
    let publishers = node.camera(&spec()).expect("camera");
    let mut child = Command::new(std::env::current_exe().expect("bench binary"))
        .env(
            SUBSCRIBER_ROLE,
            format!("{} {prefix} {messages}", kind.name()),
        )
        .stdout(Stdio::piped())
        .spawn()
        .expect("subscriber process");
    let mut answers = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let mut next_answer = || answers.next().expect("answer").expect("answer line");
    assert_eq!(next_answer(), "ready");
    let latencies = send_loop!(kind, publishers, messages,
        latency: next_answer().parse().expect("latency"));
    assert!(child.wait().expect("subscriber exits").success());
    latencies
}

fn cross_thread_ns(kind: Kind, messages: usize) -> Vec<u64> {
    let prefix = format!("fisheye-depth-bench-thread-{}", std::process::id());
    let spec = spec();
    let (ready_tx, ready_rx) = mpsc::sync_channel::<()>(1);
    let (received_tx, received_rx) = mpsc::sync_channel::<u64>(1);

    let subscriber_prefix = prefix.clone();
    let subscriber = std::thread::spawn(move || {
        let client = Client::new(&subscriber_prefix).expect("client");
        // Connected once the publisher's services exist (the publisher waits for us).
        receive_loop!(kind, client, messages,
            ready: ready_tx.send(()).expect("ready"),
            report: |latency| received_tx.send(latency).expect("report"));
    });

    let node = StreamNode::new(StreamSettings::with_prefix(&prefix)).expect("node");
    let publishers = node.camera(&spec).expect("camera");
    ready_rx.recv().expect("subscriber ready");
    let latencies = send_loop!(kind, publishers, messages,
        latency: received_rx.recv().expect("latency"));
    subscriber.join().expect("subscriber thread");
    latencies
}

fn main() {
    if let Ok(role) = std::env::var(SUBSCRIBER_ROLE) {
        subscriber_process(&role);
        return;
    }
    // `cargo bench` passes `--bench`; a number sets the message count.
    let messages = std::env::args()
        .skip(1)
        .find_map(|arg| arg.parse::<usize>().ok())
        .unwrap_or(10_000);
    let pixels = (WIDTH * HEIGHT) as usize;
    println!("hand-off latency, {messages} messages each, {WIDTH}x{HEIGHT}");
    for (name, kind, bytes) in [
        ("frame u8", Kind::Frame, pixels),
        ("depth f32", Kind::Depth, pixels * 4),
        ("cloud xyz f32", Kind::Cloud, pixels * 12),
    ] {
        report(
            &format!("process {name}"),
            bytes,
            cross_process_ns(kind, messages),
        );
        report(
            &format!("thread {name}"),
            bytes,
            cross_thread_ns(kind, messages),
        );
        report(&format!("memcpy {name}"), bytes, memcpy_ns(bytes, messages));
    }
}
