//! `record`: running cameras into an MCAP file that Foxglove and ROS 2 tools open as it is, and
//! that the replay source reads back (`--source FILE.mcap`).
//!
//! Per camera: the frames, the depth maps (32FC1, metric or up to scale) and beside them their
//! scale (`<depth topic>_scale`: JSON, in a `std_msgs/msg/String` in the ROS 2 profile), the
//! point clouds (x, y, z and
//! the frame's gray value as intensity, points without depth left out), the calibration (with
//! every frame, as ROS camera drivers publish it) and the body -> camera transform, in one of
//! two encodings (`--profile`): Foxglove's schemas in protobuf, or ROS 2 messages in CDR.
//!
//! One receiving thread per stream encodes each message once and hands it to the writer
//! thread; the file is finished (summary and footer) on SIGINT, SIGTERM or when the limits are
//! reached, so an interrupted recording stays readable.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use fisheye_depth::capture::replay::STREAM_METADATA_KEY;
use fisheye_depth::interop::profile::Schema;
use fisheye_depth::interop::scale::{scale_json, SCALE_JSON_SCHEMA, SCALE_SCHEMA_NAME};
use fisheye_depth::interop::{ros2, CloudGrid, Profile, RecentFrames};
use fisheye_depth_client::{
    CalibrationStream, Client, CloudStream, DepthStream, FrameStream, Message, StreamKind,
    Subscriber,
};
use fisheye_depth_wire::Calibration;

use super::common::{capture_time_ns, skip_invalid};

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Cameras to record (repeat for several).
    #[arg(long = "camera", default_values_t = [String::from("cam0")])]
    pub cameras: Vec<String>,
    /// How every message is encoded: `foxglove` (Foxglove's schemas, protobuf) or `ros2`
    /// (sensor_msgs / tf2_msgs in CDR, as rosbag2 writes them).
    #[arg(long, value_enum, default_value_t = Profile::Foxglove)]
    pub profile: Profile,
    /// Streams to record besides the calibration and the transform (repeat, or comma-separated).
    #[arg(long = "stream", value_enum, value_delimiter = ',', default_values_t = [Recorded::Frame, Recorded::Depth, Recorded::Cloud])]
    pub streams: Vec<Recorded>,
    /// Keep every N-th point of the service's clouds in both directions (1: all of them; the
    /// default 4 keeps a 640x400 cloud at 16,000 points, 256 KB a message instead of 4 MB).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub cloud_every: u32,
    /// Service-name prefix.
    #[arg(long, default_value = fisheye_depth_wire::SERVICE_PREFIX)]
    pub prefix: String,
    /// Stop after this many messages per stream and camera.
    #[arg(long)]
    pub frames: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Stop when no message came for this many seconds (default: wait until a signal).
    #[arg(long)]
    pub idle_timeout_s: Option<f64>,
    /// Chunk compression.
    #[arg(long, value_enum, default_value_t = CompressionArg::Zstd)]
    pub compression: CompressionArg,
    /// Replace an existing file.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CompressionArg {
    None,
    Lz4,
    Zstd,
}

/// A data stream `record` can take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Recorded {
    Frame,
    Depth,
    Cloud,
}

/// How many encoded messages may wait for the writer before a receiver blocks (and its
/// subscriber starts losing the oldest samples, which it counts).
const WRITER_QUEUE: usize = 8;

/// How often the Foxglove profile writes the transform again (a viewer that seeks into the
/// file finds one within this time); the ROS 2 profile writes it once on `/tf_static`.
const TRANSFORM_EVERY: Duration = Duration::from_secs(1);

/// One encoded message for the writer.
struct Encoded {
    channel: u16,
    timestamp_ns: u64,
    payload: Vec<u8>,
}

/// What a receiving thread saw.
#[derive(Default)]
struct StreamReport {
    topic: String,
    received: u64,
    lost: u64,
    /// Frames that came before their camera's calibration, not recorded.
    before_calibration: u64,
}

/// The channel ids of one camera (`None`: not recorded).
#[derive(Clone, Copy)]
struct CameraChannels {
    image: u16,
    depth: Option<u16>,
    /// The depth's metric scale (JSON; Foxglove profile).
    depth_scale: Option<u16>,
    points: Option<u16>,
    calibration: u16,
    transform: u16,
}

/// What one camera's receiving threads share.
struct CameraState {
    camera: String,
    profile: Profile,
    cloud_every: u32,
    channels: CameraChannels,
    calibration: Mutex<Option<Calibration>>,
    /// When the transform was last written, and of which calibration.
    transform_written: Mutex<Option<(Instant, Calibration)>>,
    /// For the clouds' intensity.
    frames: Mutex<RecentFrames>,
}

/// The topics of a camera in a profile: image, depth, points, calibration, transform.
fn topics(profile: Profile, camera: &str) -> [String; 5] {
    match profile {
        Profile::Foxglove => [
            format!("/{camera}/image"),
            format!("/{camera}/depth"),
            format!("/{camera}/points"),
            format!("/{camera}/calibration"),
            format!("/{camera}/tf"),
        ],
        Profile::Ros2 => [
            format!("/{camera}/image_raw"),
            format!("/{camera}/depth"),
            format!("/{camera}/points"),
            format!("/{camera}/camera_info"),
            "/tf_static".to_owned(),
        ],
    }
}

type McapWriter = mcap::Writer<BufWriter<File>>;

pub fn run(args: &RecordArgs) -> anyhow::Result<ExitCode> {
    if args.out.exists() && !args.force {
        bail!("{} exists; pass --force to replace it", args.out.display());
    }
    if !args.streams.contains(&Recorded::Frame) {
        bail!("--stream must include frame: the calibration and the transform go with the frames");
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handlers")?;
    }
    let mut writer = open_writer(args)?;
    let schemas = SchemaIds::add(&mut writer, args.profile)?;
    let (sender, receiver) = mpsc::sync_channel::<Encoded>(WRITER_QUEUE);
    let limits = Limits {
        frames: args.frames,
        deadline: args
            .duration_s
            .map(|s| Instant::now() + Duration::from_secs_f64(s)),
        idle: args.idle_timeout_s.map(Duration::from_secs_f64),
    };
    let data_threads_running = Arc::new(AtomicUsize::new(0));
    let mut threads = Vec::new();
    let mut shared_transform = None;
    for camera in &args.cameras {
        let (channels, topics) =
            add_camera_channels(&mut writer, &schemas, args, camera, &mut shared_transform)?;
        let state = Arc::new(CameraState {
            camera: camera.clone(),
            profile: args.profile,
            cloud_every: args.cloud_every,
            channels,
            calibration: Mutex::new(None),
            transform_written: Mutex::new(None),
            frames: Mutex::new(RecentFrames::default()),
        });
        for (stream, topic) in topics {
            let is_data = stream != "calibration";
            if is_data {
                data_threads_running.fetch_add(1, Ordering::SeqCst);
            }
            let receiving = Receiving {
                state: Arc::clone(&state),
                topic,
                stop: Arc::clone(&stop),
                sender: sender.clone(),
                limits,
                data_threads_running: Arc::clone(&data_threads_running),
                is_data,
            };
            threads.push(receiving.spawn(args.prefix.clone(), stream)?);
        }
    }
    drop(sender);
    let written = write_all(&mut writer, receiver, args)?;
    writer
        .finish()
        .with_context(|| format!("cannot finish {}", args.out.display()))?;
    for thread in threads {
        let report = thread
            .join()
            .map_err(|_| anyhow::anyhow!("a receiving thread panicked"))??;
        tracing::info!(
            topic = %report.topic,
            recorded = report.received,
            lost = report.lost,
            before_calibration = report.before_calibration,
            "recorded"
        );
    }
    tracing::info!(messages = written, file = %args.out.display(), "recording finished");
    Ok(ExitCode::SUCCESS)
}

fn open_writer(args: &RecordArgs) -> anyhow::Result<McapWriter> {
    let file = fisheye_depth::files::create_output(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let compression = match args.compression {
        CompressionArg::None => None,
        CompressionArg::Lz4 => Some(mcap::Compression::Lz4),
        CompressionArg::Zstd => Some(mcap::Compression::Zstd),
    };
    mcap::WriteOptions::new()
        .compression(compression)
        .profile(match args.profile {
            Profile::Foxglove => "",
            Profile::Ros2 => "ros2",
        })
        .create(BufWriter::new(file))
        .with_context(|| format!("cannot start {}", args.out.display()))
}

/// The MCAP schema ids of a profile's four message types, and its message encoding.
struct SchemaIds {
    message_encoding: &'static str,
    image: u16,
    points: u16,
    calibration: u16,
    transform: u16,
    /// The depth scale's schema: JSON (Foxglove profile) or `std_msgs/msg/String` holding the
    /// same JSON (ROS 2 profile).
    depth_scale: u16,
}

impl SchemaIds {
    fn add(writer: &mut McapWriter, profile: Profile) -> anyhow::Result<Self> {
        let schemas = profile.schemas()?;
        let mut add = |schema: Schema| {
            writer
                .add_schema(&schema.name, schemas.schema_encoding, &schema.data)
                .context("cannot write an MCAP schema")
        };
        Ok(Self {
            message_encoding: schemas.message_encoding,
            image: add(schemas.image)?,
            points: add(schemas.points)?,
            calibration: add(schemas.calibration)?,
            transform: add(schemas.transform)?,
            depth_scale: match profile {
                Profile::Foxglove => writer.add_schema(
                    SCALE_SCHEMA_NAME,
                    "jsonschema",
                    SCALE_JSON_SCHEMA.as_bytes(),
                ),
                Profile::Ros2 => {
                    let schema = ros2::string_schema();
                    writer.add_schema(schema.name, "ros2msg", schema.text.as_bytes())
                }
            }
            .context("cannot write an MCAP schema")?,
        })
    }
}

/// Adds one camera's channels; returns them and the (stream, topic) pairs to receive.
fn add_camera_channels(
    writer: &mut McapWriter,
    schemas: &SchemaIds,
    args: &RecordArgs,
    camera: &str,
    shared_transform: &mut Option<u16>,
) -> anyhow::Result<(CameraChannels, Vec<(&'static str, String)>)> {
    let [image, depth, points, calibration, transform] = topics(args.profile, camera);
    let mut channel = |topic: &str, schema: u16, stream: &str| {
        let metadata = BTreeMap::from([(STREAM_METADATA_KEY.to_owned(), stream.to_owned())]);
        // The depth scale is JSON in the Foxglove profile's file (a String in the ROS 2
        // profile's, CDR like the rest); everything else the profile's.
        let encoding = if stream == "depth_scale" && matches!(args.profile, Profile::Foxglove) {
            "json"
        } else {
            schemas.message_encoding
        };
        writer
            .add_channel(schema, topic, encoding, &metadata)
            .context("cannot write an MCAP channel")
    };
    let recorded = |stream| args.streams.contains(&stream);
    let channels = CameraChannels {
        image: channel(&image, schemas.image, "frame")?,
        depth: if recorded(Recorded::Depth) {
            Some(channel(&depth, schemas.image, "depth")?)
        } else {
            None
        },
        // The depth's metric scale: JSON, in a std_msgs/String in the ROS 2 profile (ROS 2
        // has no message for it).
        depth_scale: if recorded(Recorded::Depth) {
            Some(channel(
                &format!("{depth}_scale"),
                schemas.depth_scale,
                "depth_scale",
            )?)
        } else {
            None
        },
        points: if recorded(Recorded::Cloud) {
            Some(channel(&points, schemas.points, "cloud")?)
        } else {
            None
        },
        calibration: channel(&calibration, schemas.calibration, "calibration")?,
        // One `/tf_static` for every camera in the ROS 2 profile.
        transform: if let (Profile::Ros2, Some(id)) = (args.profile, *shared_transform) {
            id
        } else {
            let id = channel(&transform, schemas.transform, "transform")?;
            *shared_transform = Some(id);
            id
        },
    };
    let mut streams = vec![("frame", image), ("calibration", calibration)];
    if channels.depth.is_some() {
        streams.push(("depth", depth));
    }
    if channels.points.is_some() {
        streams.push(("cloud", points));
    }
    Ok((channels, streams))
}

/// Writes what the receiving threads send until the last of them ends; how many messages.
fn write_all(
    writer: &mut McapWriter,
    receiver: mpsc::Receiver<Encoded>,
    args: &RecordArgs,
) -> anyhow::Result<u64> {
    let mut written = 0u64;
    for message in receiver {
        let header = mcap::records::MessageHeader {
            channel_id: message.channel,
            sequence: written as u32,
            log_time: message.timestamp_ns,
            publish_time: message.timestamp_ns,
        };
        writer
            .write_to_known_channel(&header, &message.payload)
            .with_context(|| format!("cannot write to {}", args.out.display()))?;
        written += 1;
    }
    Ok(written)
}

#[derive(Clone, Copy)]
struct Limits {
    frames: Option<u64>,
    deadline: Option<Instant>,
    idle: Option<Duration>,
}

struct Receiving {
    state: Arc<CameraState>,
    topic: String,
    stop: Arc<AtomicBool>,
    sender: mpsc::SyncSender<Encoded>,
    limits: Limits,
    /// Data streams still receiving; the calibration thread ends with the last of them.
    data_threads_running: Arc<AtomicUsize>,
    is_data: bool,
}

impl Receiving {
    fn spawn(
        self,
        prefix: String,
        stream: &'static str,
    ) -> anyhow::Result<std::thread::JoinHandle<anyhow::Result<StreamReport>>> {
        let name = format!("record-{}-{stream}", self.state.camera);
        Ok(std::thread::Builder::new().name(name).spawn(move || {
            let receive = || {
                let client = Client::new(&prefix)?;
                let camera = self.state.camera.as_str();
                match stream {
                    "frame" => self.pump(client.frames(camera)?),
                    "depth" => self.pump(client.depth(camera)?),
                    "cloud" => self.pump(client.cloud(camera)?),
                    _ => self.pump(client.calibration(camera)?),
                }
            };
            let report = receive();
            // Also when this stream failed: the calibration thread must not wait for it.
            if self.is_data {
                self.data_threads_running.fetch_sub(1, Ordering::SeqCst);
            }
            report
        })?)
    }

    fn done(&self, received: u64, last_message: Instant) -> bool {
        if self.stop.load(Ordering::Relaxed)
            || self.limits.deadline.is_some_and(|d| Instant::now() >= d)
        {
            return true;
        }
        if !self.is_data {
            return self.data_threads_running.load(Ordering::SeqCst) == 0;
        }
        self.limits.frames.is_some_and(|n| received >= n)
            || self
                .limits
                .idle
                .is_some_and(|idle| last_message.elapsed() >= idle)
    }

    fn pump<K: Recordable>(&self, mut subscriber: Subscriber<K>) -> anyhow::Result<StreamReport> {
        let mut report = StreamReport {
            topic: self.topic.clone(),
            ..StreamReport::default()
        };
        let mut last_message = Instant::now();
        let mut out = Vec::new();
        'receiving: while !self.done(report.received, last_message) {
            let Some(message) = skip_invalid(subscriber.recv(Duration::from_millis(100)))? else {
                continue;
            };
            last_message = Instant::now();
            let recorded = K::encode(&message, &self.state, &mut out)?;
            drop(message);
            if !recorded {
                report.before_calibration += 1;
                continue;
            }
            report.received += 1;
            for encoded in out.drain(..) {
                if self.sender.send(encoded).is_err() {
                    break 'receiving; // the writer has stopped
                }
            }
        }
        report.lost = subscriber.stats().lost;
        Ok(report)
    }
}

/// Messages to write.
type Outgoing = Vec<Encoded>;

fn encoded(channel: u16, timestamp_ns: u64, payload: Vec<u8>) -> Encoded {
    Encoded {
        channel,
        timestamp_ns,
        payload,
    }
}

/// How one stream's messages become recorded messages.
trait Recordable: StreamKind + Sized {
    /// Appends the messages to write; `false` for a frame passed over because its camera's
    /// calibration has not come yet (every recorded frame has its calibration beside it).
    fn encode(
        message: &Message<Self>,
        state: &CameraState,
        out: &mut Outgoing,
    ) -> anyhow::Result<bool>;
}

impl Recordable for FrameStream {
    fn encode(
        message: &Message<Self>,
        state: &CameraState,
        out: &mut Outgoing,
    ) -> anyhow::Result<bool> {
        let Some(calibration) = *state.calibration.lock().expect("calibration lock") else {
            return Ok(false);
        };
        let camera = state.camera.as_str();
        let h = message.header();
        let timestamp_ns = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        if state.channels.points.is_some() {
            state.frames.lock().expect("frame lock").keep(
                h.sequence,
                (h.width, h.height),
                message.data(),
            );
        }
        let image = state.profile.image(
            camera,
            timestamp_ns,
            (h.width, h.height),
            "mono8",
            h.stride_bytes.max(h.width),
            message.data(),
        );
        out.push(encoded(state.channels.image, timestamp_ns, image));
        let info = state
            .profile
            .calibration(&calibration, camera, timestamp_ns)?;
        out.push(encoded(state.channels.calibration, timestamp_ns, info));
        let mut written = state.transform_written.lock().expect("transform lock");
        let due = match *written {
            None => true,
            Some((_, previous)) if previous != calibration => true,
            Some((at, _)) => state.profile == Profile::Foxglove && at.elapsed() >= TRANSFORM_EVERY,
        };
        if due {
            *written = Some((Instant::now(), calibration));
            let transform = state
                .profile
                .transform(&calibration, camera, timestamp_ns)?;
            out.push(encoded(state.channels.transform, timestamp_ns, transform));
        }
        Ok(true)
    }
}

impl Recordable for DepthStream {
    fn encode(
        message: &Message<Self>,
        state: &CameraState,
        out: &mut Outgoing,
    ) -> anyhow::Result<bool> {
        let Some(channel) = state.channels.depth else {
            return Ok(true);
        };
        let h = message.header();
        let timestamp_ns = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        let payload = state.profile.depth_image(
            &state.camera,
            timestamp_ns,
            (h.width, h.height),
            message.data(),
        );
        out.push(encoded(channel, timestamp_ns, payload));
        if let Some(scale_channel) = state.channels.depth_scale {
            let json = scale_json(&h.scale, &state.camera, h.frame_sequence, timestamp_ns);
            let payload = match state.profile {
                Profile::Foxglove => json.into_bytes(),
                Profile::Ros2 => ros2::string_message(&json),
            };
            out.push(encoded(scale_channel, timestamp_ns, payload));
        }
        Ok(true)
    }
}

impl Recordable for CloudStream {
    fn encode(
        message: &Message<Self>,
        state: &CameraState,
        out: &mut Outgoing,
    ) -> anyhow::Result<bool> {
        let Some(channel) = state.channels.points else {
            return Ok(true);
        };
        let h = message.header();
        let timestamp_ns = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        let grid = CloudGrid::of(h, state.cloud_every);
        let frames = state.frames.lock().expect("frame lock");
        let frame = frames.frame(h.frame_sequence);
        let payload = state.profile.cloud(
            &state.camera,
            timestamp_ns,
            message.data(),
            grid,
            frame.as_ref(),
        )?;
        drop(frames);
        out.push(encoded(channel, timestamp_ns, payload));
        Ok(true)
    }
}

impl Recordable for CalibrationStream {
    fn encode(
        message: &Message<Self>,
        state: &CameraState,
        _out: &mut Outgoing,
    ) -> anyhow::Result<bool> {
        // Written with every frame from here on.
        *state.calibration.lock().expect("calibration lock") = Some(*message.data());
        Ok(true)
    }
}
