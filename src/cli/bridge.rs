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

use std::collections::VecDeque;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use fisheye_depth::output::colorize_depth;
use fisheye_depth_client::{
    AsyncSubscriber, CalibrationStream, Client, ClientError, CloudStream, DepthStream, FrameStream,
    Message, StreamKind, Subscriber,
};
use fisheye_depth_wire::Calibration;
use foxglove::schemas::{
    packed_element_field::NumericType, CameraCalibration, FrameTransform, PackedElementField,
    PointCloud, Pose, Quaternion, RawImage, Timestamp, Vector3,
};
use foxglove::{Channel, WebSocketServer};

use super::common::capture_time_ns;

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

/// Frames kept to give a cloud its intensity (a cloud arrives after its frame).
const FRAMES_KEPT: usize = 4;

/// The body frame every camera's transform hangs from.
const BODY_FRAME: &str = "body";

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
        let channels = Arc::new(CameraChannels::new(camera));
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
    points: Channel<PointCloud>,
    calibration: Channel<CameraCalibration>,
    transform: Channel<FrameTransform>,
    /// The last calibration received, sent again with the frames.
    last_calibration: Mutex<Option<Calibration>>,
    last_calibration_sent: Mutex<Option<Instant>>,
    /// The last few frames, for the clouds' intensity.
    frames: Mutex<VecDeque<KeptFrame>>,
}

/// A frame kept for the clouds made from it.
struct KeptFrame {
    sequence: u64,
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

impl CameraChannels {
    fn new(camera: &str) -> Self {
        Self {
            camera: camera.to_owned(),
            image: Channel::new(format!("/{camera}/image")),
            depth: Channel::new(format!("/{camera}/depth")),
            depth_color: Channel::new(format!("/{camera}/depth_color")),
            points: Channel::new(format!("/{camera}/points")),
            calibration: Channel::new(format!("/{camera}/calibration")),
            transform: Channel::new(format!("/{camera}/tf")),
            last_calibration: Mutex::new(None),
            last_calibration_sent: Mutex::new(None),
            frames: Mutex::new(VecDeque::with_capacity(FRAMES_KEPT)),
        }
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
            let message = subscriber.recv_async().await?;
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
        {
            let mut frames = channels.frames.lock().expect("frame lock");
            // The oldest frame's buffer is reused, so steady state allocates no pixels.
            let mut pixels = if frames.len() == FRAMES_KEPT {
                frames.pop_front().map(|f| f.pixels).unwrap_or_default()
            } else {
                Vec::new()
            };
            pixels.clear();
            pixels.extend_from_slice(message.data());
            frames.push_back(KeptFrame {
                sequence: h.sequence,
                width: h.width,
                height: h.height,
                pixels,
            });
        }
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
        // The cloud's own frame, else the newest (a cloud is at most a few frames late).
        let frame = frames
            .iter()
            .find(|f| f.sequence == h.frame_sequence)
            .or(frames.back())
            .map(|f| GrayImage {
                width: f.width,
                height: f.height,
                pixels: &f.pixels,
            });
        let cloud = point_cloud(
            &channels.camera,
            timestamp_ns,
            message.data(),
            CloudGrid {
                columns: h.columns,
                stride: h.stride,
                depth_width: h.width,
                depth_height: h.height,
            },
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

fn timestamp(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

fn raw_image(
    camera: &str,
    timestamp_ns: u64,
    (width, height): (u32, u32),
    encoding: &str,
    step: u32,
    data: Vec<u8>,
) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(timestamp_ns)),
        frame_id: camera.to_owned(),
        width,
        height,
        encoding: encoding.to_owned(),
        step,
        data: data.into(),
    }
}

/// A gray frame borrowed for the clouds' intensity.
struct GrayImage<'a> {
    width: u32,
    height: u32,
    pixels: &'a [u8],
}

/// Where a cloud's points sit on its depth map.
#[derive(Clone, Copy)]
struct CloudGrid {
    columns: u32,
    stride: u32,
    depth_width: u32,
    depth_height: u32,
}

/// Bytes per point: x, y, z and intensity as little-endian f32.
const POINT_STRIDE: u32 = 16;

/// The cloud as a `foxglove.PointCloud` (x, y, z, intensity as f32), points without depth left
/// out. Intensity is the frame's gray value at the point's pixel (0 without a frame).
fn point_cloud(
    camera: &str,
    timestamp_ns: u64,
    xyz: &[f32],
    grid: CloudGrid,
    frame: Option<&GrayImage<'_>>,
) -> PointCloud {
    let columns = grid.columns.max(1) as usize;
    let mut data = Vec::with_capacity(xyz.len() / 3 * POINT_STRIDE as usize);
    for (index, point) in xyz.chunks_exact(3).enumerate() {
        if !point.iter().all(|v| v.is_finite()) {
            continue;
        }
        let (column, row) = ((index % columns) as u64, (index / columns) as u64);
        let intensity = frame.map_or(0.0, |frame| {
            // The depth pixel of this point, then the frame pixel under it.
            let x = column * u64::from(grid.stride.max(1));
            let y = row * u64::from(grid.stride.max(1));
            let fx = x * u64::from(frame.width) / u64::from(grid.depth_width.max(1));
            let fy = y * u64::from(frame.height) / u64::from(grid.depth_height.max(1));
            let at = fy * u64::from(frame.width) + fx;
            frame
                .pixels
                .get(at as usize)
                .map_or(0.0, |&gray| f32::from(gray))
        });
        for value in [point[0], point[1], point[2], intensity] {
            data.extend_from_slice(&value.to_le_bytes());
        }
    }
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.to_owned(),
        offset,
        r#type: NumericType::Float32 as i32,
    };
    PointCloud {
        timestamp: Some(timestamp(timestamp_ns)),
        frame_id: camera.to_owned(),
        pose: Some(Pose {
            position: Some(Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.0,
            }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
        point_stride: POINT_STRIDE,
        fields: vec![
            field("x", 0),
            field("y", 4),
            field("z", 8),
            field("intensity", 12),
        ],
        data: data.into(),
    }
}

/// The calibration as a `foxglove.CameraCalibration` with OpenCV's fisheye model
/// (`kannala_brandt`, D = k1..k4).
fn camera_calibration(c: &Calibration, camera: &str, timestamp_ns: u64) -> CameraCalibration {
    CameraCalibration {
        timestamp: Some(timestamp(timestamp_ns)),
        frame_id: camera.to_owned(),
        width: c.width,
        height: c.height,
        distortion_model: "kannala_brandt".to_owned(),
        d: c.k.to_vec(),
        k: vec![c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            c.fx_px, 0.0, c.cx_px, 0.0, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

/// `body` -> camera: the calibration's `body_from_camera` as a `foxglove.FrameTransform`.
fn body_to_camera(c: &Calibration, camera: &str, timestamp_ns: u64) -> FrameTransform {
    let m = &c.body_from_camera;
    let rotation = glam::DMat3::from_cols(
        glam::DVec3::new(m[0], m[4], m[8]),
        glam::DVec3::new(m[1], m[5], m[9]),
        glam::DVec3::new(m[2], m[6], m[10]),
    );
    let q = glam::DQuat::from_mat3(&rotation).normalize();
    FrameTransform {
        timestamp: Some(timestamp(timestamp_ns)),
        parent_frame_id: BODY_FRAME.to_owned(),
        child_frame_id: camera.to_owned(),
        translation: Some(Vector3 {
            x: m[3],
            y: m[7],
            z: m[11],
        }),
        rotation: Some(Quaternion {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        }),
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // the values compared are copied through, not computed
mod tests {
    use super::*;

    fn read_f32(bytes: &[u8], at: usize) -> f32 {
        f32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"))
    }

    #[test]
    fn cloud_leaves_out_points_without_depth_and_takes_the_frame_gray() {
        // 2x2 points at stride 2 on a 4x4 depth map; the frame is 8x8 (twice the depth size).
        let nan = f32::NAN;
        let xyz = [
            0.0, 0.0, 1.0, //
            nan, nan, nan, //
            1.0, 2.0, 3.0, //
            4.0, 5.0, 6.0,
        ];
        let pixels: Vec<u8> = (0..64).map(|i| i as u8).collect();
        let frame = GrayImage {
            width: 8,
            height: 8,
            pixels: &pixels,
        };
        let grid = CloudGrid {
            columns: 2,
            stride: 2,
            depth_width: 4,
            depth_height: 4,
        };
        let cloud = point_cloud("cam0", 5, &xyz, grid, Some(&frame));
        assert_eq!(cloud.point_stride, 16);
        assert_eq!(cloud.data.len(), 3 * 16);
        // Point (column 0, row 1) = depth pixel (0, 2) = frame pixel (0, 4): gray 32.
        assert_eq!(read_f32(&cloud.data, 16 + 8), 3.0);
        assert_eq!(read_f32(&cloud.data, 16 + 12), 32.0);
        // Point (1, 1) = depth (2, 2) = frame (4, 4): gray 36.
        assert_eq!(read_f32(&cloud.data, 32 + 12), 36.0);
        let names: Vec<_> = cloud.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["x", "y", "z", "intensity"]);
    }

    #[test]
    fn transform_carries_the_rotation_and_translation() {
        // 90 degrees about z, then 0.1 m along x.
        let c = Calibration {
            body_from_camera: [
                0.0, -1.0, 0.0, 0.1, //
                1.0, 0.0, 0.0, 0.0, //
                0.0, 0.0, 1.0, 0.0, //
                0.0, 0.0, 0.0, 1.0,
            ],
            ..Calibration::default()
        };
        let t = body_to_camera(&c, "cam0", 0);
        let q = t.rotation.expect("rotation");
        let half = std::f64::consts::FRAC_PI_4;
        assert!((q.z - half.sin()).abs() < 1e-12 && (q.w - half.cos()).abs() < 1e-12);
        assert_eq!(t.translation.expect("translation").x, 0.1);
        assert_eq!(
            (t.parent_frame_id.as_str(), t.child_frame_id.as_str()),
            ("body", "cam0")
        );
    }

    #[test]
    fn calibration_is_opencv_fisheye() {
        let c = Calibration {
            fx_px: 200.0,
            fy_px: 201.0,
            cx_px: 320.0,
            cy_px: 200.0,
            k: [0.1, -0.01, 0.001, -0.0001],
            ..Calibration::default()
        };
        let m = camera_calibration(&c, "cam0", 0);
        assert_eq!(m.distortion_model, "kannala_brandt");
        assert_eq!(m.d, c.k);
        assert_eq!(m.k[0], 200.0);
        assert_eq!(m.k[5], 200.0);
        assert_eq!(m.p[2], 320.0);
    }

    #[test]
    fn timestamps_split_into_seconds_and_nanoseconds() {
        let t = timestamp(1_700_000_000_123_456_789);
        assert_eq!((t.sec(), t.nsec()), (1_700_000_000, 123_456_789));
    }
}
