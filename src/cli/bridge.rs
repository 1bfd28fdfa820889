//! `bridge`: the daemon's streams served over the Foxglove WebSocket protocol, so Foxglove (the
//! app or Studio) shows them live without set-up.
//!
//! A client of the daemon like `echo`: it subscribes through the SDK (the daemon itself opens no
//! socket) and re-publishes, per camera, the frame, the depth (32FC1 and turbo-coloured rgb8),
//! the point cloud (xyz + the frame's gray value as intensity), the calibration
//! (`kannala_brandt`, OpenCV's fisheye model) and the body -> camera transform. One tokio task per
//! stream (the SDK's `AsyncSubscriber`, woken by the daemon's events) on one runtime, which the
//! WebSocket server runs on too, with a worker thread per core at most. Nothing is encoded for a
//! channel no viewer
//! subscribed to. A slow viewer never slows the daemon: the bridge's own subscribers lose the
//! oldest samples when it falls behind (iceoryx2 overflows, counted), and the WebSocket server
//! keeps at most `VIEWER_BACKLOG` messages per viewer, dropping the oldest.

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use fisheye_depth::interop::foxglove::{
    body_to_camera, camera_calibration, point_cloud, raw_image,
};
use fisheye_depth::interop::scale::{scale_json, SCALE_JSON_SCHEMA, SCALE_SCHEMA_NAME};
use fisheye_depth::interop::{CloudGrid, RecentFrames};
use fisheye_depth::output::colorize_depth;
use fisheye_depth_client::{
    AsyncSubscriber, CalibrationStream, Client, ClientError, CloudStream, DepthStream, FrameStream,
    Message, StreamKind, Subscriber,
};
use fisheye_depth_wire::Calibration;
use foxglove::schemas::{CameraCalibration, FrameTransform, PointCloud, RawImage};
use foxglove::{Channel, ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServer};

use super::common::{capture_time_ns, skip_invalid};

#[derive(Debug, Args)]
pub struct BridgeArgs {
    /// TCP port of the WebSocket server (0: any free port, printed at start).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// Address to listen on; loopback unless told otherwise (the protocol has no authentication).
    #[arg(long, default_value = "127.0.0.1")]
    pub address: String,
    /// Cameras to serve (repeat for several).
    #[arg(long = "camera", default_values_t = [String::from("cam0")])]
    pub cameras: Vec<String>,
    /// Service-name prefix of the daemon.
    #[arg(long, default_value = fisheye_depth_wire::SERVICE_PREFIX)]
    pub prefix: String,
    /// Stop after this many seconds (default: until SIGINT or SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
}

/// Messages the WebSocket server queues per viewer before it drops the oldest (a frame is
/// 256 KB, a depth map 1 MB at 640x400).
const VIEWER_BACKLOG: usize = 16;

/// How often the calibration and the transform are sent again, so a viewer that connects later
/// gets them within this time.
const CALIBRATION_EVERY: Duration = Duration::from_secs(1);

pub fn run(args: &BridgeArgs) -> anyhow::Result<ExitCode> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handlers")?;
    }
    // The forwarding is CPU work (copies, colouring), so more workers than cores would not help.
    let workers = std::thread::available_parallelism()
        .map_or(1, std::num::NonZero::get)
        .min(args.cameras.len() * STREAMS_PER_CAMERA)
        .max(1);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(workers)
        .thread_name("bridge")
        .enable_all()
        .build()
        .context("cannot start the bridge's tokio runtime")?;
    let server = WebSocketServer::new()
        .name("fisheye-depth")
        .bind(args.address.clone(), args.port)
        .message_backlog_size(VIEWER_BACKLOG)
        .tokio_runtime(runtime.handle())
        .start_blocking()
        .with_context(|| {
            format!(
                "cannot start the WebSocket server on {}:{}",
                args.address, args.port
            )
        })?;
    // Tests and scripts read the port from this line (with --port 0).
    println!(
        "fisheye-depth bridge: ws://{}:{}",
        args.address,
        server.port()
    );
    tracing::info!(address = %args.address, port = server.port(), cameras = ?args.cameras, workers, "Foxglove bridge listening");

    let deadline = args
        .duration_s
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let client = Client::new(&args.prefix)?;
    let mut tasks = Vec::new();
    let mut counters = Vec::new();
    for camera in &args.cameras {
        let channels = Arc::new(CameraChannels::new(camera)?);
        let mut receiving = |stream: &str| {
            let counter = Arc::new(Counter::default());
            counters.push((format!("{camera}/{stream}"), Arc::clone(&counter)));
            Receiving {
                channels: Arc::clone(&channels),
                counter,
            }
        };
        let c = &client;
        tasks.push(receiving("frame").spawn(&runtime, c.frames(camera)));
        tasks.push(receiving("depth").spawn(&runtime, c.depth(camera)));
        tasks.push(receiving("cloud").spawn(&runtime, c.cloud(camera)));
        tasks.push(receiving("calibration").spawn(&runtime, c.calibration(camera)));
    }
    let failed = runtime.block_on(async {
        let mut last_report = Instant::now();
        while !stop.load(Ordering::Relaxed) && tasks.iter().any(|t| !t.is_finished()) {
            if deadline.is_some_and(|d| Instant::now() >= d) {
                break;
            }
            if last_report.elapsed() >= REPORT_EVERY {
                last_report = Instant::now();
                report(&counters, Some(server.client_count()), "bridge");
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        // A task stops at its next wait: never in the middle of forwarding a message.
        for task in &tasks {
            task.abort();
        }
        let mut failed = false;
        for task in tasks {
            match task.await {
                Ok(Ok(())) => {}
                Err(error) if error.is_cancelled() => {}
                Ok(Err(error)) => {
                    tracing::error!(error = format!("{error:#}"), "a bridge stream failed");
                    failed = true;
                }
                Err(_) => {
                    tracing::error!("a bridge task panicked");
                    failed = true;
                }
            }
        }
        failed
    });
    report(&counters, None, "bridge stopped");
    server.stop().wait_blocking();
    Ok(if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// Frame, depth, cloud and calibration.
const STREAMS_PER_CAMERA: usize = 4;

/// How often the log says what each stream got through.
const REPORT_EVERY: Duration = Duration::from_secs(10);

fn report(counters: &[(String, Arc<Counter>)], viewers: Option<usize>, what: &str) {
    for (stream, counter) in counters {
        tracing::info!(
            stream = %stream,
            received = counter.received.load(Ordering::Relaxed),
            sent = counter.sent.load(Ordering::Relaxed),
            lost = counter.lost.load(Ordering::Relaxed),
            viewers,
            "{what}"
        );
    }
}

/// What one stream's task got through.
#[derive(Default)]
struct Counter {
    received: AtomicU64,
    sent: AtomicU64,
    /// Samples the bridge's subscriber lost because the bridge fell behind.
    lost: AtomicU64,
}

/// One camera's Foxglove channels, and what its streams share.
struct CameraChannels {
    camera: String,
    image: Channel<RawImage>,
    depth: Channel<RawImage>,
    depth_color: Channel<RawImage>,
    /// The depth's metric scale, JSON (`interop::scale`).
    depth_scale: Arc<RawChannel>,
    points: Channel<PointCloud>,
    calibration: Channel<CameraCalibration>,
    transform: Channel<FrameTransform>,
    /// The last calibration received, sent again with the frames.
    last_calibration: Mutex<Option<Calibration>>,
    last_calibration_sent: Mutex<Option<Instant>>,
    /// For the clouds' intensity.
    frames: Mutex<RecentFrames>,
}

impl CameraChannels {
    fn new(camera: &str) -> anyhow::Result<Self> {
        let depth_scale = ChannelBuilder::new(format!("/{camera}/depth_scale"))
            .message_encoding("json")
            .schema(Schema::new(
                SCALE_SCHEMA_NAME,
                "jsonschema",
                SCALE_JSON_SCHEMA.as_bytes(),
            ))
            .build_raw()
            .context("cannot make the depth scale's channel")?;
        Ok(Self {
            camera: camera.to_owned(),
            image: Channel::new(format!("/{camera}/image")),
            depth: Channel::new(format!("/{camera}/depth")),
            depth_color: Channel::new(format!("/{camera}/depth_color")),
            points: Channel::new(format!("/{camera}/points")),
            calibration: Channel::new(format!("/{camera}/calibration")),
            transform: Channel::new(format!("/{camera}/tf")),
            last_calibration: Mutex::new(None),
            last_calibration_sent: Mutex::new(None),
            frames: Mutex::new(RecentFrames::default()),
            depth_scale,
        })
    }

    /// Sends the calibration and the transform if they are due (or `now_due`).
    fn send_calibration(&self, timestamp_ns: u64, now_due: bool) {
        let Some(calibration) = *self.last_calibration.lock().expect("calibration lock") else {
            return;
        };
        let mut sent = self.last_calibration_sent.lock().expect("calibration lock");
        if !now_due && sent.is_some_and(|at| at.elapsed() < CALIBRATION_EVERY) {
            return;
        }
        *sent = Some(Instant::now());
        if self.calibration.has_sinks() {
            self.calibration.log_with_time(
                &camera_calibration(&calibration, &self.camera, timestamp_ns),
                timestamp_ns,
            );
        }
        if self.transform.has_sinks() {
            self.transform.log_with_time(
                &body_to_camera(&calibration, &self.camera, timestamp_ns),
                timestamp_ns,
            );
        }
    }
}

struct Receiving {
    channels: Arc<CameraChannels>,
    counter: Arc<Counter>,
}

impl Receiving {
    /// The task that forwards one stream until it is aborted (or fails). A subscriber that could
    /// not be made fails its task, not the bridge, as a stream that fails later does.
    fn spawn<K: Bridged>(
        self,
        runtime: &tokio::runtime::Runtime,
        subscriber: Result<Subscriber<K>, ClientError>,
    ) -> tokio::task::JoinHandle<anyhow::Result<()>> {
        runtime.spawn(async move { self.pump(subscriber?.into_async()).await })
    }

    async fn pump<K: Bridged>(self, mut subscriber: AsyncSubscriber<K>) -> anyhow::Result<()> {
        loop {
            let Some(message) = skip_invalid(subscriber.recv_async().await.map(Some))? else {
                continue;
            };
            self.counter.received.fetch_add(1, Ordering::Relaxed);
            if K::forward(&message, &self.channels) {
                self.counter.sent.fetch_add(1, Ordering::Relaxed);
            }
            self.counter
                .lost
                .store(subscriber.stats().lost, Ordering::Relaxed);
        }
    }
}

/// How one stream's messages become Foxglove messages.
trait Bridged: StreamKind + Sized {
    /// Sends the message on its channels; whether anything was sent.
    fn forward(message: &Message<Self>, channels: &CameraChannels) -> bool;
}

impl Bridged for FrameStream {
    fn forward(message: &Message<Self>, channels: &CameraChannels) -> bool {
        let h = message.header();
        let timestamp_ns = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        channels.frames.lock().expect("frame lock").keep(
            h.sequence,
            (h.width, h.height),
            message.data(),
        );
        channels.send_calibration(timestamp_ns, false);
        if !channels.image.has_sinks() {
            return false;
        }
        channels.image.log_with_time(
            &raw_image(
                &channels.camera,
                timestamp_ns,
                (h.width, h.height),
                "mono8",
                h.stride_bytes.max(h.width),
                message.data().to_vec(),
            ),
            timestamp_ns,
        );
        true
    }
}

impl Bridged for DepthStream {
    fn forward(message: &Message<Self>, channels: &CameraChannels) -> bool {
        let h = message.header();
        let timestamp_ns = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        let size = (h.width, h.height);
        let mut sent = false;
        if channels.depth.has_sinks() {
            let bytes = message
                .data()
                .iter()
                .flat_map(|d| d.to_le_bytes())
                .collect();
            channels.depth.log_with_time(
                &raw_image(
                    &channels.camera,
                    timestamp_ns,
                    size,
                    "32FC1",
                    h.width * 4,
                    bytes,
                ),
                timestamp_ns,
            );
            sent = true;
        }
        if channels.depth_color.has_sinks() {
            let mut rgb = vec![0; message.data().len() * 3];
            colorize_depth(message.data(), &mut rgb);
            channels.depth_color.log_with_time(
                &raw_image(
                    &channels.camera,
                    timestamp_ns,
                    size,
                    "rgb8",
                    h.width * 3,
                    rgb,
                ),
                timestamp_ns,
            );
            sent = true;
        }
        if channels.depth_scale.has_sinks() {
            let scale = scale_json(&h.scale, &channels.camera, h.frame_sequence, timestamp_ns);
            channels.depth_scale.log_with_meta(
                &scale,
                PartialMetadata {
                    log_time: Some(timestamp_ns),
                },
            );
            sent = true;
        }
        sent
    }
}

impl Bridged for CloudStream {
    fn forward(message: &Message<Self>, channels: &CameraChannels) -> bool {
        if !channels.points.has_sinks() {
            return false;
        }
        let h = message.header();
        let timestamp_ns = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        let frames = channels.frames.lock().expect("frame lock");
        let frame = frames.frame(h.frame_sequence);
        let cloud = point_cloud(
            &channels.camera,
            timestamp_ns,
            message.data(),
            CloudGrid::of(h, 1),
            frame.as_ref(),
        );
        drop(frames);
        channels.points.log_with_time(&cloud, timestamp_ns);
        true
    }
}

impl Bridged for CalibrationStream {
    fn forward(message: &Message<Self>, channels: &CameraChannels) -> bool {
        *channels.last_calibration.lock().expect("calibration lock") = Some(*message.data());
        let now_ns = fisheye_depth::clock::realtime_ns();
        channels.send_calibration(now_ns, true);
        true
    }
}
