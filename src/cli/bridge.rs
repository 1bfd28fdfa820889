//! `bridge`: the daemon's streams served over the Foxglove WebSocket protocol, so Foxglove (the
//! app or Studio) shows them live without set-up.
//!
//! A client of the daemon like `echo`: it subscribes through the SDK (the daemon itself opens no
//! socket) and re-publishes, per camera, the frame, the depth (32FC1 and turbo-coloured rgb8),
//! the point cloud (xyz + the frame's gray value as intensity), the calibration
//! (`kannala_brandt`, OpenCV's fisheye model) and the body -> camera transform. One tokio task per
//! stream (the SDK's `AsyncSubscriber`, woken by the daemon's events) on one runtime, which the
//! WebSocket server runs on too, with a worker thread per core at most. Nothing is encoded for a
//! channel no viewer subscribed to.
//!
//! Sized for a headset's wireless link (`link`): by default the frame and the colour map are
//! `foxglove.CompressedImage` JPEGs, the depth a 16-bit PNG of millimetres (lossless at 1 mm),
//! the clouds every 4th point in both directions, and the frame, depth and cloud channels at
//! most 15, 15 and 5 messages a second; `--raw` sends `foxglove.RawImage`s as before. A slow viewer never slows the daemon: the bridge's own subscribers lose the
//! oldest samples when it falls behind (iceoryx2 overflows, counted), and the WebSocket server
//! keeps at most `VIEWER_BACKLOG` messages per viewer, dropping the oldest.

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use fisheye_depth::interop::compress::{Compressor, Pixels, JPEG_FORMAT, PNG_FORMAT};
use fisheye_depth::interop::foxglove::{
    body_to_camera, camera_calibration, point_cloud, raw_image, timestamp,
};
use fisheye_depth::interop::rate::RateLimit;
use fisheye_depth::interop::scale::{scale_json, SCALE_JSON_SCHEMA, SCALE_SCHEMA_NAME};
use fisheye_depth::interop::{CloudGrid, RecentFrames};
use fisheye_depth::output::DepthColourizer;
use fisheye_depth_client::{
    AsyncSubscriber, CalibrationStream, Client, ClientError, CloudStream, DepthStream, FrameStream,
    Message, StreamKind, Subscriber,
};
use fisheye_depth_wire::Calibration;
use foxglove::schemas::{CameraCalibration, CompressedImage, FrameTransform, PointCloud, RawImage};
use foxglove::{Channel, ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServer};

use super::common::{capture_time_ns, skip_invalid};
use super::link::{CpuPriority, LinkArgs};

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
    #[command(flatten)]
    pub link: LinkArgs,
    /// `idle` (Linux SCHED_IDLE): the bridge runs only on cores the daemon leaves idle, so a
    /// viewer never slows the depth down (it gets fewer messages instead); `normal`: the
    /// scheduler's normal share.
    #[arg(long, value_enum, default_value_t = CpuPriority::Idle)]
    pub cpu_priority: CpuPriority,
}

/// The bridge's rate limits unless `--rate` says otherwise (frame, depth, cloud; Hz): a live
/// view, not a recording.
const DEFAULT_RATES_HZ: [f64; 3] = [15.0, 15.0, 5.0];

/// Messages the WebSocket server queues per viewer before it drops the oldest (a frame is
/// 256 KB, a depth map 1 MB at 640x400).
const VIEWER_BACKLOG: usize = 16;

/// How often the calibration and the transform are sent again, so a viewer that connects later
/// gets them within this time.
const CALIBRATION_EVERY: Duration = Duration::from_secs(1);

pub fn run(args: &BridgeArgs) -> anyhow::Result<ExitCode> {
    // Before any thread starts: they inherit it.
    args.cpu_priority.apply_or_warn("bridge");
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
        let channels = Arc::new(CameraChannels::new(camera, &args.link)?);
        let limits = args.link.limits(DEFAULT_RATES_HZ);
        let mut receiving = |stream: &str, limit: RateLimit| {
            let counter = Arc::new(Counter::default());
            counters.push((format!("{camera}/{stream}"), Arc::clone(&counter)));
            Receiving {
                channels: Arc::clone(&channels),
                counter,
                limit,
                work: Work::default(),
            }
        };
        let c = &client;
        let none = RateLimit::new(0.0);
        tasks.push(receiving("frame", limits.frame).spawn(&runtime, c.frames(camera)));
        tasks.push(receiving("depth", limits.depth).spawn(&runtime, c.depth(camera)));
        tasks.push(receiving("cloud", limits.cloud).spawn(&runtime, c.cloud(camera)));
        tasks.push(receiving("calibration", none).spawn(&runtime, c.calibration(camera)));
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
            bytes = counter.bytes.load(Ordering::Relaxed),
            limited = counter.limited.load(Ordering::Relaxed),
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
    /// Bytes of the messages sent (serialized), before the protocol's framing.
    bytes: AtomicU64,
    /// Messages left out by the stream's rate limit.
    limited: AtomicU64,
    /// Samples the bridge's subscriber lost because the bridge fell behind.
    lost: AtomicU64,
}

/// An image channel: raw pixels (`--raw`) or compressed.
enum ImageChannel {
    Raw(Channel<RawImage>),
    Compressed(Channel<CompressedImage>),
}

impl ImageChannel {
    fn new(topic: String, raw: bool) -> Self {
        if raw {
            Self::Raw(Channel::new(topic))
        } else {
            Self::Compressed(Channel::new(topic))
        }
    }

    fn has_sinks(&self) -> bool {
        match self {
            Self::Raw(channel) => channel.has_sinks(),
            Self::Compressed(channel) => channel.has_sinks(),
        }
    }
}

/// One camera's Foxglove channels, and what its streams share.
struct CameraChannels {
    camera: String,
    image: ImageChannel,
    depth: ImageChannel,
    depth_color: ImageChannel,
    jpeg_quality: u8,
    cloud_every: u32,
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
    fn new(camera: &str, link: &LinkArgs) -> anyhow::Result<Self> {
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
            image: ImageChannel::new(format!("/{camera}/image"), link.raw),
            depth: ImageChannel::new(format!("/{camera}/depth"), link.raw),
            depth_color: ImageChannel::new(format!("/{camera}/depth_color"), link.raw),
            jpeg_quality: link.jpeg_quality,
            cloud_every: link.cloud_every,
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
    limit: RateLimit,
    work: Work,
}

/// A stream task's encoder and scratch buffers, kept from one message to the next.
#[derive(Default)]
struct Work {
    compressor: Compressor,
    colourizer: DepthColourizer,
    rgb: Vec<u8>,
}

/// What forwarding one message did.
#[derive(Default)]
struct Forwarded {
    /// Messages sent (a depth map goes out on up to three channels).
    messages: u64,
    bytes: u64,
    /// Left out by the stream's rate limit.
    limited: bool,
}

impl Forwarded {
    const LIMITED: Self = Self {
        messages: 0,
        bytes: 0,
        limited: true,
    };

    fn add(&mut self, bytes: usize) {
        self.messages += 1;
        self.bytes += bytes as u64;
    }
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

    async fn pump<K: Bridged>(mut self, mut subscriber: AsyncSubscriber<K>) -> anyhow::Result<()> {
        loop {
            let Some(message) = skip_invalid(subscriber.recv_async().await.map(Some))? else {
                continue;
            };
            self.counter.received.fetch_add(1, Ordering::Relaxed);
            let forwarded = K::forward(&message, &self.channels, &mut self.limit, &mut self.work);
            if forwarded.limited {
                self.counter.limited.fetch_add(1, Ordering::Relaxed);
            }
            if forwarded.messages > 0 {
                self.counter.sent.fetch_add(1, Ordering::Relaxed);
                self.counter
                    .bytes
                    .fetch_add(forwarded.bytes, Ordering::Relaxed);
            }
            self.counter
                .lost
                .store(subscriber.stats().lost, Ordering::Relaxed);
        }
    }
}

/// How one stream's messages become Foxglove messages.
trait Bridged: StreamKind + Sized {
    /// Sends the message on its channels, if `limit` lets it through.
    fn forward(
        message: &Message<Self>,
        channels: &CameraChannels,
        limit: &mut RateLimit,
        work: &mut Work,
    ) -> Forwarded;
}

/// Logs `pixels` on an image channel: as they are (`Raw`) or compressed (JPEG for `mono8` and
/// `rgb8`); the bytes logged.
#[allow(clippy::too_many_arguments)]
fn log_image(
    channel: &ImageChannel,
    camera: &str,
    timestamp_ns: u64,
    size: (u32, u32),
    layout: Pixels,
    step: u32,
    pixels: &[u8],
    compressor: &mut Compressor,
    quality: u8,
) -> Option<usize> {
    match channel {
        ImageChannel::Raw(channel) => {
            let encoding = match layout {
                Pixels::Mono8 => "mono8",
                Pixels::Rgb8 => "rgb8",
            };
            let bytes = pixels.len();
            channel.log_with_time(
                &raw_image(camera, timestamp_ns, size, encoding, step, pixels.to_vec()),
                timestamp_ns,
            );
            Some(bytes)
        }
        ImageChannel::Compressed(channel) => {
            let mut jpeg = Vec::new();
            if let Err(error) = compressor.jpeg(&mut jpeg, size, layout, step, pixels, quality) {
                tracing::warn!(camera, error = %error, "cannot compress an image; not sent");
                return None;
            }
            let bytes = jpeg.len();
            channel.log_with_time(
                &compressed(camera, timestamp_ns, JPEG_FORMAT, jpeg),
                timestamp_ns,
            );
            Some(bytes)
        }
    }
}

fn compressed(camera: &str, timestamp_ns: u64, format: &str, data: Vec<u8>) -> CompressedImage {
    CompressedImage {
        timestamp: Some(timestamp(timestamp_ns)),
        frame_id: camera.to_owned(),
        data: data.into(),
        format: format.to_owned(),
    }
}

impl Bridged for FrameStream {
    fn forward(
        message: &Message<Self>,
        channels: &CameraChannels,
        limit: &mut RateLimit,
        work: &mut Work,
    ) -> Forwarded {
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
        let mut forwarded = Forwarded::default();
        if !channels.image.has_sinks() {
            return forwarded;
        }
        if !limit.admit(h.capture_timestamp_monotonic_ns) {
            return Forwarded::LIMITED;
        }
        if let Some(bytes) = log_image(
            &channels.image,
            &channels.camera,
            timestamp_ns,
            (h.width, h.height),
            Pixels::Mono8,
            h.stride_bytes.max(h.width),
            message.data(),
            &mut work.compressor,
            channels.jpeg_quality,
        ) {
            forwarded.add(bytes);
        }
        forwarded
    }
}

impl Bridged for DepthStream {
    fn forward(
        message: &Message<Self>,
        channels: &CameraChannels,
        limit: &mut RateLimit,
        work: &mut Work,
    ) -> Forwarded {
        let h = message.header();
        let timestamp_ns = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        let size = (h.width, h.height);
        let mut forwarded = Forwarded::default();
        // The scale is small: every message.
        if channels.depth_scale.has_sinks() {
            let scale = scale_json(&h.scale, &channels.camera, h.frame_sequence, timestamp_ns);
            channels.depth_scale.log_with_meta(
                scale.as_bytes(),
                PartialMetadata {
                    log_time: Some(timestamp_ns),
                },
            );
            forwarded.add(scale.len());
        }
        if !(channels.depth.has_sinks() || channels.depth_color.has_sinks()) {
            return forwarded;
        }
        if !limit.admit(h.capture_timestamp_monotonic_ns) {
            forwarded.limited = true;
            return forwarded;
        }
        match &channels.depth {
            ImageChannel::Raw(channel) if channel.has_sinks() => {
                let bytes: Vec<u8> = message
                    .data()
                    .iter()
                    .flat_map(|d| d.to_le_bytes())
                    .collect();
                forwarded.add(bytes.len());
                channel.log_with_time(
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
            }
            ImageChannel::Compressed(channel) if channel.has_sinks() => {
                let mut png = Vec::new();
                match work.compressor.depth_png(&mut png, size, message.data()) {
                    Ok(()) => {
                        forwarded.add(png.len());
                        channel.log_with_time(
                            &compressed(&channels.camera, timestamp_ns, PNG_FORMAT, png),
                            timestamp_ns,
                        );
                    }
                    Err(error) => {
                        tracing::warn!(camera = %channels.camera, error = %error, "cannot compress a depth map; not sent");
                    }
                }
            }
            _ => {}
        }
        if channels.depth_color.has_sinks() {
            work.rgb.resize(message.data().len() * 3, 0);
            work.colourizer.colorize(message.data(), &mut work.rgb);
            if let Some(bytes) = log_image(
                &channels.depth_color,
                &channels.camera,
                timestamp_ns,
                size,
                Pixels::Rgb8,
                h.width * 3,
                &work.rgb,
                &mut work.compressor,
                channels.jpeg_quality,
            ) {
                forwarded.add(bytes);
            }
        }
        forwarded
    }
}

impl Bridged for CloudStream {
    fn forward(
        message: &Message<Self>,
        channels: &CameraChannels,
        limit: &mut RateLimit,
        _: &mut Work,
    ) -> Forwarded {
        let mut forwarded = Forwarded::default();
        let h = message.header();
        if !channels.points.has_sinks() {
            return forwarded;
        }
        if !limit.admit(h.capture_timestamp_monotonic_ns) {
            return Forwarded::LIMITED;
        }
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
            CloudGrid::of(h, channels.cloud_every),
            frame.as_ref(),
        );
        drop(frames);
        forwarded.add(cloud.data.len());
        channels.points.log_with_time(&cloud, timestamp_ns);
        forwarded
    }
}

impl Bridged for CalibrationStream {
    fn forward(
        message: &Message<Self>,
        channels: &CameraChannels,
        _: &mut RateLimit,
        _: &mut Work,
    ) -> Forwarded {
        *channels.last_calibration.lock().expect("calibration lock") = Some(*message.data());
        let now_ns = fisheye_depth::clock::realtime_ns();
        channels.send_calibration(now_ns, true);
        let mut forwarded = Forwarded::default();
        forwarded.add(std::mem::size_of::<Calibration>());
        forwarded
    }
}
