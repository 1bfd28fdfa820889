//! `gateway`: the daemon's streams on Zenoh, off the host. A client of the daemon like `bridge`
//! and `record` (the SDK's subscribers, one thread per stream); per camera it republishes the
//! frames, depth, clouds and calibration in up to two key-expression profiles (`--profile`; by
//! default ros2 alone, which fits a headset's wireless link):
//!
//! - **own** (`<zenoh-prefix>/<camera>/<stream>`): each message's header bytes and then its
//!   payload, exactly the shared-memory wire format (docs/wire.md), so the far side validates it
//!   as the SDK does;
//! - **ros2**: ROS 2 over rmw_zenoh (`interop::rmw_zenoh`): `sensor_msgs/Image` (frames and
//!   32FC1 depth), `PointCloud2`, `CameraInfo` and `tf2_msgs/TFMessage` in CDR on rmw_zenoh's data
//!   keys with its attachment, and liveliness tokens for the node and each publisher, so a ROS 2
//!   graph with rmw_zenoh lists and receives `/cam0/depth`.
//!
//! Sized for a headset's wireless link (`link`): in the ros2 profile the frames go out as
//! `sensor_msgs/CompressedImage` JPEGs on `/<camera>/image_raw/compressed` and the depth in
//! ROS's compressedDepth layout (16-bit PNG of millimetres) on `/<camera>/depth/compressedDepth`,
//! as image_transport names them (`--raw`: `sensor_msgs/Image` on `image_raw` and `depth`), the
//! clouds keep every 4th point in both directions; in both profiles the clouds go out at most 5
//! times a second (`--rate`). The own profile stays the exact wire format (about 40 MB/s per
//! camera at 30 Hz: for a wired link or the same host), so it is published only when asked for.
//!
//! Nothing is encoded for a key no subscriber matches (Zenoh's matching status). A slow or
//! absent remote never holds up the daemon: Zenoh drops what it cannot send (congestion control
//! `drop`), and the gateway's own subscribers lose the oldest samples when it falls behind
//! (counted). Depth goes out at a higher Zenoh priority than frames and calibration, clouds at a
//! lower one (`priority_of`): a link short of bandwidth drops clouds first.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use fisheye_depth::interop::compress::{Compressor, Pixels, COMPRESSED_DEPTH_FORMAT, JPEG_FORMAT};
use fisheye_depth::interop::rate::RateLimit;
use fisheye_depth::interop::rmw_zenoh::{
    self, RosNode, RosType, CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, POINT_CLOUD2, TF_MESSAGE,
};
use fisheye_depth::interop::{ros2, CloudGrid, Profile, RecentFrames};
use fisheye_depth_client::{
    CalibrationStream, Client, CloudStream, DepthStream, FrameStream, Message, StreamKind,
    Subscriber,
};
use fisheye_depth_wire::{Calibration, WireBytes};
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::{Session, Wait};

use super::common::{capture_time_ns, skip_invalid};
use super::link::LinkArgs;

#[derive(Debug, Args)]
pub struct GatewayArgs {
    /// Cameras to republish (repeat for several).
    #[arg(long = "camera", default_values_t = [String::from("cam0")])]
    pub cameras: Vec<String>,
    /// The daemon's service-name prefix.
    #[arg(long, default_value = fisheye_depth_wire::SERVICE_PREFIX)]
    pub prefix: String,
    /// Key-expression profiles to publish (repeat, or comma-separated). The default, ros2, is
    /// compressed for a wireless link; `own` adds the exact wire format (about 40 MB/s a camera).
    #[arg(long = "profile", value_enum, value_delimiter = ',', default_values_t = DEFAULT_PROFILES)]
    pub profiles: Vec<KeyProfile>,
    /// The own profile's first key chunk: `<zenoh-prefix>/<camera>/<stream>`.
    #[arg(long, default_value = fisheye_depth_wire::SERVICE_PREFIX)]
    pub zenoh_prefix: String,
    /// The ROS 2 domain id (ROS_DOMAIN_ID) of the ros2 profile.
    #[arg(long, default_value_t = 0)]
    pub domain: u32,
    /// The ROS 2 node the ros2 profile's publishers belong to.
    #[arg(long, default_value = "fisheye_depth_gateway")]
    pub node_name: String,
    /// Zenoh mode: `peer` (default) or `client` (through a router).
    #[arg(long, value_enum, default_value_t = Mode::Peer)]
    pub mode: Mode,
    /// Endpoints to connect to (repeat), e.g. `tcp/192.168.1.5:7447` (a router: rmw_zenohd).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Endpoints to listen on (repeat), e.g. `tcp/0.0.0.0:7448`.
    #[arg(long)]
    pub listen: Vec<String>,
    /// A Zenoh config file (JSON5) to start from; `--mode`, `--connect` and `--listen` go over it.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Stop after this many seconds (default: until SIGINT or SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Compression, cloud decimation (ros2 profile) and rate limits (both profiles).
    #[command(flatten)]
    pub link: LinkArgs,
}

/// The gateway's rate limits unless `--rate` says otherwise (frame, depth, cloud; Hz): every
/// frame and depth map, the clouds (derived from the depth) at 5 Hz.
const DEFAULT_RATES_HZ: [f64; 3] = [0.0, 0.0, 5.0];

/// The profiles published unless `--profile` says otherwise: ROS 2's, whose compressed images
/// and decimated clouds send about 9 MB/s a camera at 30 Hz (docs/PERFORMANCE.md, "Off the
/// glasses"); the own profile's exact wire format would add about 40 MB/s.
const DEFAULT_PROFILES: [KeyProfile; 1] = [KeyProfile::Ros2];

/// A key-expression profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KeyProfile {
    /// `<zenoh-prefix>/<camera>/<stream>`, payload = the wire format.
    Own,
    /// ROS 2 over rmw_zenoh.
    Ros2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    Peer,
    Client,
}

/// Depth of the ros2 profile's best-effort keep-last QoS, as sensor drivers publish.
const ROS_QOS_DEPTH: u32 = 5;
/// How often the ros2 profile sends the camera's transform again (no late-joiner cache).
const TRANSFORM_EVERY: Duration = Duration::from_secs(1);
/// How long a receive waits before looking at the stop flag.
const WAIT: Duration = Duration::from_millis(100);

pub fn run(args: &GatewayArgs) -> anyhow::Result<ExitCode> {
    if args.profiles.is_empty() {
        bail!("--profile: at least one of own, ros2");
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handlers")?;
    }
    let session = open_session(args)?;
    let zid = session.zid().to_string();
    tracing::info!(zid = %zid, mode = ?args.mode, connect = ?args.connect, listen = ?args.listen, "zenoh session open");
    let ros = args.profiles.contains(&KeyProfile::Ros2).then(|| RosNode {
        domain: args.domain,
        zid,
        node_id: 0,
        namespace: "/".to_owned(),
        name: args.node_name.clone(),
    });
    // The node's token (`ros2 node list`); each publisher declares its own.
    let _node_token = ros
        .as_ref()
        .map(|node| {
            session
                .liveliness()
                .declare_token(node.token())
                .wait()
                .map_err(|e| anyhow::anyhow!("cannot declare the node's liveliness token: {e}"))
        })
        .transpose()?;
    let deadline = args
        .duration_s
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let mut entity_id = 0;
    let mut threads = Vec::new();
    for camera in &args.cameras {
        let running = Running {
            args,
            session: &session,
            ros: ros.as_ref(),
            stop: &stop,
            deadline,
        };
        threads.extend(running.camera(camera, &mut entity_id)?);
    }
    tracing::info!(cameras = ?args.cameras, profiles = ?args.profiles, "gateway running; SIGINT or SIGTERM stops it");
    let mut failed = false;
    for thread in threads {
        match thread.join() {
            Ok(Ok(report)) => tracing::info!(
                stream = %report.name,
                received = report.received,
                lost = report.lost,
                limited = report.limited,
                sent = report.sent,
                bytes = report.bytes,
                unmatched = report.unmatched,
                "stream stopped"
            ),
            Ok(Err(error)) => {
                failed = true;
                tracing::error!(error = %format!("{error:#}"), "a stream failed");
            }
            Err(_) => {
                failed = true;
                tracing::error!("a stream thread panicked");
            }
        }
    }
    drop(session);
    Ok(if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// What setting a camera's streams up needs.
struct Running<'a> {
    args: &'a GatewayArgs,
    session: &'a Session,
    ros: Option<&'a RosNode>,
    stop: &'a Arc<AtomicBool>,
    deadline: Option<Instant>,
}

type StreamThread = std::thread::JoinHandle<anyhow::Result<StreamReport>>;

impl Running<'_> {
    /// Declares `camera`'s outputs in every profile (ROS entity ids counted on from
    /// `entity_id`) and starts a thread per stream.
    fn camera(&self, camera: &str, entity_id: &mut u32) -> anyhow::Result<Vec<StreamThread>> {
        let mut threads = Vec::new();
        let own_profile = self.args.profiles.contains(&KeyProfile::Own);
        let own = |stream: &str| -> anyhow::Result<Option<Output>> {
            own_profile
                .then(|| {
                    Output::declare(
                        self.session,
                        &format!("{}/{camera}/{stream}", self.args.zenoh_prefix),
                        priority_of(stream),
                    )
                })
                .transpose()
        };
        let mut ros2 =
            |topic: &str, ros_type: &RosType, stream: &str| -> anyhow::Result<Option<RosOutput>> {
                self.ros
                    .map(|node| {
                        *entity_id += 1;
                        RosOutput::declare(
                            self.session,
                            node,
                            *entity_id,
                            topic,
                            ros_type,
                            priority_of(stream),
                        )
                    })
                    .transpose()
            };
        let link = &self.args.link;
        let state = Arc::new(CameraState {
            camera: camera.to_owned(),
            cloud_every: link.cloud_every,
            jpeg_quality: link.jpeg_quality,
            raw: link.raw,
            calibration: Mutex::new(None),
            frames: Mutex::new(RecentFrames::default()),
        });
        // image_transport's names: `image_raw` raw, `image_raw/compressed` JPEG, and the
        // depth's `depth/compressedDepth`.
        let (image_topic, depth_topic, image_type) = if link.raw {
            (
                format!("/{camera}/image_raw"),
                format!("/{camera}/depth"),
                &IMAGE,
            )
        } else {
            (
                format!("/{camera}/image_raw/compressed"),
                format!("/{camera}/depth/compressedDepth"),
                &COMPRESSED_IMAGE,
            )
        };
        let frame_outputs = FrameOutputs {
            image: Outputs {
                own: own("frame")?,
                ros2: ros2(&image_topic, image_type, "frame")?,
            },
            camera_info: ros2(
                &format!("/{camera}/camera_info"),
                &CAMERA_INFO,
                "calibration",
            )?,
            transform: ros2("/tf_static", &TF_MESSAGE, "calibration")?,
            calibration: own("calibration")?,
            transform_sent: None,
        };
        let depth = Outputs {
            own: own("depth")?,
            ros2: ros2(&depth_topic, image_type, "depth")?,
        };
        let cloud = Outputs {
            own: own("cloud")?,
            ros2: ros2(&format!("/{camera}/points"), &POINT_CLOUD2, "cloud")?,
        };

        let limits = link.limits(DEFAULT_RATES_HZ);
        let pump = |name: &str, limit: RateLimit| Pump {
            state: Arc::clone(&state),
            stop: Arc::clone(self.stop),
            deadline: self.deadline,
            prefix: self.args.prefix.clone(),
            name: format!("{camera}/{name}"),
            limit,
        };
        threads.push(
            pump("calibration", RateLimit::new(0.0))
                .spawn(move |p, client| p.pump(client.calibration(&p.state.camera)?, ()))?,
        );
        threads.push(
            pump("frame", limits.frame)
                .spawn(move |p, client| p.pump(client.frames(&p.state.camera)?, frame_outputs))?,
        );
        threads.push(
            pump("depth", limits.depth)
                .spawn(move |p, client| p.pump(client.depth(&p.state.camera)?, depth))?,
        );
        threads.push(
            pump("cloud", limits.cloud)
                .spawn(move |p, client| p.pump(client.cloud(&p.state.camera)?, cloud))?,
        );
        Ok(threads)
    }
}

fn open_session(args: &GatewayArgs) -> anyhow::Result<Session> {
    let mut config = match &args.zenoh_config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow::anyhow!("{}: not a Zenoh config: {e}", path.display()))?,
        None => zenoh::Config::default(),
    };
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("Zenoh config `{key}` = {value}: {e}"))
    };
    set(
        "mode",
        match args.mode {
            Mode::Peer => "\"peer\"",
            Mode::Client => "\"client\"",
        }
        .to_owned(),
    )?;
    if !args.connect.is_empty() {
        set("connect/endpoints", serde_json::to_string(&args.connect)?)?;
    }
    if !args.listen.is_empty() {
        set("listen/endpoints", serde_json::to_string(&args.listen)?)?;
    }
    zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))
}

/// One key a stream goes out on, and what it did.
struct Output {
    publisher: Publisher<'static>,
    sent: u64,
    /// Payload bytes of the samples sent (attachments left out).
    bytes: u64,
    unmatched: u64,
}

/// The Zenoh priority of a stream's samples. Each priority has its own transmission queue, so a
/// link too slow for the clouds drops clouds, not depth maps: before, a peer that also took the
/// own profile's clouds missed 35 of 1,542 depth maps (docs/PERFORMANCE.md, "Off the glasses").
fn priority_of(stream: &str) -> Priority {
    match stream {
        "depth" => Priority::DataHigh,
        "cloud" => Priority::DataLow,
        _ => Priority::Data,
    }
}

impl Output {
    fn declare(session: &Session, key: &str, priority: Priority) -> anyhow::Result<Self> {
        let publisher = session
            .declare_publisher(key.to_owned())
            .congestion_control(CongestionControl::Drop)
            .priority(priority)
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot declare a Zenoh publisher on `{key}`: {e}"))?;
        Ok(Self {
            publisher,
            sent: 0,
            bytes: 0,
            unmatched: 0,
        })
    }

    /// Whether any subscriber matches the key (counted when none does: nothing is encoded).
    fn wanted(&mut self) -> bool {
        let matching = self
            .publisher
            .matching_status()
            .wait()
            .map_or(true, |status| status.matching());
        if !matching {
            self.unmatched += 1;
        }
        matching
    }

    fn put(&mut self, payload: Vec<u8>, attachment: Option<[u8; 33]>) {
        let bytes = payload.len() as u64;
        let put = self.publisher.put(payload);
        let result = match attachment {
            Some(bytes) => put.attachment(bytes.to_vec()).wait(),
            None => put.wait(),
        };
        match result {
            Ok(()) => {
                self.sent += 1;
                self.bytes += bytes;
            }
            Err(error) => {
                tracing::debug!(key = %self.publisher.key_expr(), error = %error, "put failed");
            }
        }
    }
}

/// A ROS 2 publisher: its data key, liveliness token, GID and sequence numbers.
struct RosOutput {
    output: Output,
    gid: [u8; 16],
    sequence: i64,
    _token: zenoh::liveliness::LivelinessToken,
}

impl RosOutput {
    fn declare(
        session: &Session,
        node: &RosNode,
        entity_id: u32,
        topic: &str,
        ros_type: &RosType,
        priority: Priority,
    ) -> anyhow::Result<Self> {
        let token = node.publisher_token(
            entity_id,
            topic,
            ros_type,
            &rmw_zenoh::best_effort_qos(ROS_QOS_DEPTH),
        );
        let output = Output::declare(
            session,
            &rmw_zenoh::data_key(node.domain, topic, ros_type),
            priority,
        )?;
        let gid = rmw_zenoh::gid_of(&token);
        let token = session
            .liveliness()
            .declare_token(token.clone())
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot declare the liveliness token `{token}`: {e}"))?;
        Ok(Self {
            output,
            gid,
            sequence: 0,
            _token: token,
        })
    }

    fn put(&mut self, cdr: Vec<u8>, timestamp_ns: u64) {
        self.sequence += 1;
        let stamp = i64::try_from(timestamp_ns).unwrap_or(i64::MAX);
        let attachment = rmw_zenoh::attachment(self.sequence, stamp, &self.gid);
        self.output.put(cdr, Some(attachment));
    }
}

/// A stream's outputs in each profile (`None`: that profile is off).
struct Outputs {
    own: Option<Output>,
    ros2: Option<RosOutput>,
}

/// The frame stream's outputs: the image, in the ros2 profile the camera info with every frame
/// (as ROS camera drivers publish it), and the transform and the own profile's calibration every
/// second (Zenoh keeps no history: a peer that joins later gets them within a second).
struct FrameOutputs {
    image: Outputs,
    camera_info: Option<RosOutput>,
    transform: Option<RosOutput>,
    calibration: Option<Output>,
    transform_sent: Option<Instant>,
}

/// What a camera's streams share.
struct CameraState {
    camera: String,
    cloud_every: u32,
    jpeg_quality: u8,
    /// The ros2 profile's images raw (`--raw`) rather than compressed.
    raw: bool,
    calibration: Mutex<Option<Calibration>>,
    /// For the clouds' intensity.
    frames: Mutex<RecentFrames>,
}

/// What a stream's thread did.
#[derive(Default)]
struct StreamReport {
    name: String,
    received: u64,
    lost: u64,
    /// Left out by the stream's rate limit.
    limited: u64,
    sent: u64,
    bytes: u64,
    unmatched: u64,
}

struct Pump {
    state: Arc<CameraState>,
    stop: Arc<AtomicBool>,
    deadline: Option<Instant>,
    prefix: String,
    name: String,
    limit: RateLimit,
}

/// The bytes of a message as the wire has them: the header, then the payload.
fn wire_message(header: &[u8], payload: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(header.len() + payload.len());
    bytes.extend_from_slice(header);
    bytes.extend_from_slice(payload);
    bytes
}

/// [`wire_message`] of an `f32` payload (depth, clouds), little-endian.
fn wire_message_f32(header: &[u8], payload: &[f32]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(header.len() + payload.len() * 4);
    bytes.extend_from_slice(header);
    bytes.extend(payload.iter().flat_map(|v| v.to_le_bytes()));
    bytes
}

/// What the outputs of a stream did: samples sent, their bytes, and samples not encoded because
/// no subscriber matched.
#[derive(Clone, Copy, Default)]
struct Counts {
    sent: u64,
    bytes: u64,
    unmatched: u64,
}

impl Counts {
    fn add(&mut self, output: &Output) {
        self.sent += output.sent;
        self.bytes += output.bytes;
        self.unmatched += output.unmatched;
    }
}

/// A stream the gateway forwards, and how.
trait Forwarded: StreamKind + Sized {
    type Outputs: Send;
    /// Sends the message on `outputs`; `compressor` encodes the ros2 profile's images.
    fn forward(
        message: &Message<Self>,
        state: &CameraState,
        outputs: &mut Self::Outputs,
        compressor: &mut Compressor,
    );
    fn counts(outputs: &Self::Outputs) -> Counts;
    /// The capture time the stream's rate limit goes by (`None`: never limited).
    fn captured_ns(message: &Message<Self>) -> Option<u64>;
}

fn counts_of(outputs: &Outputs) -> Counts {
    let mut counts = Counts::default();
    if let Some(own) = &outputs.own {
        counts.add(own);
    }
    if let Some(ros) = &outputs.ros2 {
        counts.add(&ros.output);
    }
    counts
}

/// A ros2-profile image in CDR: `sensor_msgs/Image` (`raw`) or, from `compress`, a
/// `sensor_msgs/CompressedImage` of `format`; `None` (logged) when compression fails.
fn compressed_cdr(
    camera: &str,
    timestamp_ns: u64,
    format: &str,
    compress: impl FnOnce(&mut Vec<u8>) -> Result<(), fisheye_depth::interop::foxglove::EncodeError>,
) -> Option<Vec<u8>> {
    let mut cdr = Vec::new();
    match ros2::compressed_image_into(&mut cdr, timestamp_ns, camera, format, compress) {
        Ok(()) => Some(cdr),
        Err(error) => {
            tracing::warn!(camera, error = %error, "cannot compress an image; not sent");
            None
        }
    }
}

impl Forwarded for FrameStream {
    type Outputs = FrameOutputs;

    fn forward(
        message: &Message<Self>,
        state: &CameraState,
        out: &mut FrameOutputs,
        compressor: &mut Compressor,
    ) {
        let h = message.header();
        let timestamp_ns = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        state.frames.lock().expect("frame lock").keep(
            h.sequence,
            (h.width, h.height),
            message.data(),
        );
        if let Some(own) = &mut out.image.own {
            if own.wanted() {
                own.put(wire_message(h.wire_bytes(), message.data()), None);
            }
        }
        let Some(calibration) = *state.calibration.lock().expect("calibration lock") else {
            return;
        };
        let camera = state.camera.as_str();
        if let Some(ros) = &mut out.image.ros2 {
            if ros.output.wanted() {
                let size = (h.width, h.height);
                let step = h.stride_bytes.max(h.width);
                let cdr = if state.raw {
                    Some(Profile::Ros2.image(
                        camera,
                        timestamp_ns,
                        size,
                        "mono8",
                        step,
                        message.data(),
                    ))
                } else {
                    compressed_cdr(camera, timestamp_ns, JPEG_FORMAT, |data| {
                        compressor.jpeg_into(
                            data,
                            size,
                            Pixels::Mono8,
                            step,
                            message.data(),
                            state.jpeg_quality,
                        )
                    })
                };
                if let Some(cdr) = cdr {
                    ros.put(cdr, timestamp_ns);
                }
            }
        }
        if let Some(ros) = &mut out.camera_info {
            if ros.output.wanted() {
                if let Ok(cdr) = Profile::Ros2.calibration(&calibration, camera, timestamp_ns) {
                    ros.put(cdr, timestamp_ns);
                }
            }
        }
        let due = out
            .transform_sent
            .is_none_or(|at| at.elapsed() >= TRANSFORM_EVERY);
        if !due {
            return;
        }
        out.transform_sent = Some(Instant::now());
        if let Some(ros) = &mut out.transform {
            if ros.output.wanted() {
                if let Ok(cdr) = Profile::Ros2.transform(&calibration, camera, timestamp_ns) {
                    ros.put(cdr, timestamp_ns);
                }
            }
        }
        if let Some(own) = &mut out.calibration {
            if own.wanted() {
                own.put(calibration.wire_bytes().to_vec(), None);
            }
        }
    }

    fn counts(out: &FrameOutputs) -> Counts {
        let mut counts = counts_of(&out.image);
        for ros in [&out.camera_info, &out.transform].into_iter().flatten() {
            counts.add(&ros.output);
        }
        if let Some(own) = &out.calibration {
            counts.add(own);
        }
        counts
    }

    fn captured_ns(message: &Message<Self>) -> Option<u64> {
        Some(message.header().capture_timestamp_monotonic_ns)
    }
}

impl Forwarded for DepthStream {
    type Outputs = Outputs;

    fn forward(
        message: &Message<Self>,
        state: &CameraState,
        out: &mut Outputs,
        compressor: &mut Compressor,
    ) {
        let h = message.header();
        if let Some(own) = &mut out.own {
            if own.wanted() {
                own.put(wire_message_f32(h.wire_bytes(), message.data()), None);
            }
        }
        if let Some(ros) = &mut out.ros2 {
            if ros.output.wanted() {
                let timestamp_ns = capture_time_ns(
                    h.capture_timestamp_realtime_ns,
                    h.capture_timestamp_monotonic_ns,
                );
                let size = (h.width, h.height);
                let cdr = if state.raw {
                    Some(Profile::Ros2.depth_image(
                        &state.camera,
                        timestamp_ns,
                        size,
                        message.data(),
                    ))
                } else {
                    compressed_cdr(
                        &state.camera,
                        timestamp_ns,
                        COMPRESSED_DEPTH_FORMAT,
                        |data| compressor.compressed_depth_into(data, size, message.data()),
                    )
                };
                if let Some(cdr) = cdr {
                    ros.put(cdr, timestamp_ns);
                }
            }
        }
    }

    fn counts(out: &Outputs) -> Counts {
        counts_of(out)
    }

    fn captured_ns(message: &Message<Self>) -> Option<u64> {
        Some(message.header().capture_timestamp_monotonic_ns)
    }
}

impl Forwarded for CloudStream {
    type Outputs = Outputs;

    fn forward(
        message: &Message<Self>,
        state: &CameraState,
        out: &mut Outputs,
        _: &mut Compressor,
    ) {
        let h = message.header();
        if let Some(own) = &mut out.own {
            if own.wanted() {
                own.put(wire_message_f32(h.wire_bytes(), message.data()), None);
            }
        }
        if let Some(ros) = &mut out.ros2 {
            if ros.output.wanted() {
                let timestamp_ns = capture_time_ns(
                    h.capture_timestamp_realtime_ns,
                    h.capture_timestamp_monotonic_ns,
                );
                let grid = CloudGrid::of(h, state.cloud_every);
                let frames = state.frames.lock().expect("frame lock");
                let frame = frames.frame(h.frame_sequence);
                let cdr = Profile::Ros2.cloud(
                    &state.camera,
                    timestamp_ns,
                    message.data(),
                    grid,
                    frame.as_ref(),
                );
                drop(frames);
                if let Ok(cdr) = cdr {
                    ros.put(cdr, timestamp_ns);
                }
            }
        }
    }

    fn counts(out: &Outputs) -> Counts {
        counts_of(out)
    }

    fn captured_ns(message: &Message<Self>) -> Option<u64> {
        Some(message.header().capture_timestamp_monotonic_ns)
    }
}

/// The calibration is kept for the frame stream, which sends it on.
impl Forwarded for CalibrationStream {
    type Outputs = ();

    fn forward(message: &Message<Self>, state: &CameraState, (): &mut (), _: &mut Compressor) {
        *state.calibration.lock().expect("calibration lock") = Some(*message.data());
    }

    fn counts((): &()) -> Counts {
        Counts::default()
    }

    fn captured_ns(_: &Message<Self>) -> Option<u64> {
        None
    }
}

impl Pump {
    fn spawn(
        self,
        body: impl FnOnce(&Pump, Client) -> anyhow::Result<StreamReport> + Send + 'static,
    ) -> anyhow::Result<std::thread::JoinHandle<anyhow::Result<StreamReport>>> {
        let name = format!("gateway-{}", self.name.replace('/', "-"));
        Ok(std::thread::Builder::new().name(name).spawn(move || {
            let client = Client::new(&self.prefix)?;
            body(&self, client)
        })?)
    }

    fn done(&self) -> bool {
        self.stop.load(Ordering::Relaxed) || self.deadline.is_some_and(|d| Instant::now() >= d)
    }

    fn pump<K: Forwarded>(
        &self,
        mut subscriber: Subscriber<K>,
        mut outputs: K::Outputs,
    ) -> anyhow::Result<StreamReport> {
        let mut report = StreamReport {
            name: self.name.clone(),
            ..StreamReport::default()
        };
        let mut limit = self.limit;
        let mut compressor = Compressor::default();
        while !self.done() {
            let Some(message) = skip_invalid(subscriber.recv(WAIT))? else {
                continue;
            };
            report.received += 1;
            if K::captured_ns(&message).is_some_and(|at| !limit.admit(at)) {
                report.limited += 1;
                continue;
            }
            K::forward(&message, &self.state, &mut outputs, &mut compressor);
        }
        report.lost = subscriber.stats().lost;
        let counts = K::counts(&outputs);
        (report.sent, report.bytes, report.unmatched) =
            (counts.sent, counts.bytes, counts.unmatched);
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::KeyProfile;
    use crate::cli::{Args, Command};

    fn profiles(argv: &[&str]) -> Vec<KeyProfile> {
        let args = Args::try_parse_from(argv).expect("the arguments parse");
        let Command::Gateway(gateway) = args.command else {
            panic!("not the gateway: {argv:?}");
        };
        gateway.profiles
    }

    #[test]
    fn the_default_profile_is_ros2_alone_and_own_is_asked_for() {
        assert_eq!(profiles(&["fisheye-depth", "gateway"]), [KeyProfile::Ros2]);
        assert_eq!(
            profiles(&["fisheye-depth", "gateway", "--profile", "own,ros2"]),
            [KeyProfile::Own, KeyProfile::Ros2]
        );
        assert_eq!(
            profiles(&["fisheye-depth", "gateway", "--profile", "own"]),
            [KeyProfile::Own]
        );
    }
}
