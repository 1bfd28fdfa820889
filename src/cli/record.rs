//! `record`: frames (and optionally depth) of running cameras into an MCAP file that the replay
//! source reads back (`--source FILE.mcap`) and common MCAP viewers open.
//!
//! One receiving thread per stream copies each message once, into its CDR payload, and hands it
//! to the writer thread; the file is finished (summary and footer) on SIGINT, SIGTERM or when
//! the limits are reached, so an interrupted recording stays readable.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

use super::common::capture_time_ns;
use clap::{Args, ValueEnum};
use fisheye_depth::capture::replay::image_message::encode::ros2_image_cdr_head_into;
use fisheye_depth::capture::replay::STREAM_METADATA_KEY;
use fisheye_depth_client::{Client, DepthStream, FrameStream, Message, StreamKind, Subscriber};

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Cameras to record (repeat for several).
    #[arg(long = "camera", default_values_t = [String::from("cam0")])]
    pub cameras: Vec<String>,
    /// Also record the depth maps (sensor_msgs/Image 32FC1, metres up to scale).
    #[arg(long)]
    pub depth: bool,
    /// Service-name prefix.
    #[arg(long, default_value = fisheye_depth_wire::SERVICE_PREFIX)]
    pub prefix: String,
    /// Stop after this many frames per camera.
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

/// The ROS 2 message definition of `sensor_msgs/msg/Image` (ros2msg, with its dependencies), so
/// viewers decode the messages without a ROS installation.
const IMAGE_SCHEMA: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n\
uint8 is_bigendian\nuint32 step\nuint8[] data\n\
================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

/// How many encoded messages may wait for the writer before a receiver blocks (and its
/// subscriber starts losing the oldest samples, which it counts).
const WRITER_QUEUE: usize = 8;

/// One encoded message for the writer.
struct Encoded {
    channel: usize,
    timestamp_ns: u64,
    payload: Vec<u8>,
}

/// What a receiving thread saw.
#[derive(Default)]
struct StreamReport {
    topic: String,
    received: u64,
    lost: u64,
}

/// How one stream's messages become `sensor_msgs/Image` payloads.
trait Recordable: StreamKind + Sized {
    const ENCODING: &'static str;
    const BYTES_PER_PIXEL: u32;
    /// Capture timestamp (realtime clock, else monotonic), width and height.
    fn stamp(message: &Message<Self>) -> (u64, u32, u32);
    /// Appends the pixels as little-endian bytes.
    fn append_pixels(message: &Message<Self>, out: &mut Vec<u8>);
    fn pixel_count(message: &Message<Self>) -> usize;
}

impl Recordable for FrameStream {
    const ENCODING: &'static str = "mono8";
    const BYTES_PER_PIXEL: u32 = 1;
    fn stamp(message: &Message<Self>) -> (u64, u32, u32) {
        let h = message.header();
        let timestamp = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        (timestamp, h.width, h.height)
    }
    fn append_pixels(message: &Message<Self>, out: &mut Vec<u8>) {
        out.extend_from_slice(message.data());
    }
    fn pixel_count(message: &Message<Self>) -> usize {
        message.data().len()
    }
}

impl Recordable for DepthStream {
    const ENCODING: &'static str = "32FC1";
    const BYTES_PER_PIXEL: u32 = 4;
    fn stamp(message: &Message<Self>) -> (u64, u32, u32) {
        let h = message.header();
        let timestamp = capture_time_ns(
            h.capture_timestamp_realtime_ns,
            h.capture_timestamp_monotonic_ns,
        );
        (timestamp, h.width, h.height)
    }
    fn append_pixels(message: &Message<Self>, out: &mut Vec<u8>) {
        out.extend(message.data().iter().flat_map(|d| d.to_le_bytes()));
    }
    fn pixel_count(message: &Message<Self>) -> usize {
        message.data().len()
    }
}

pub fn run(args: &RecordArgs) -> anyhow::Result<ExitCode> {
    if args.out.exists() && !args.force {
        bail!("{} exists; pass --force to replace it", args.out.display());
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handlers")?;
    }
    let file =
        File::create(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let compression = match args.compression {
        CompressionArg::None => None,
        CompressionArg::Lz4 => Some(mcap::Compression::Lz4),
        CompressionArg::Zstd => Some(mcap::Compression::Zstd),
    };
    let mut writer = mcap::WriteOptions::new()
        .compression(compression)
        .profile("ros2")
        .create(BufWriter::new(file))
        .with_context(|| format!("cannot start {}", args.out.display()))?;
    let schema = writer
        .add_schema("sensor_msgs/msg/Image", "ros2msg", IMAGE_SCHEMA.as_bytes())
        .context("cannot write the MCAP schema")?;

    let (sender, receiver) = mpsc::sync_channel::<Encoded>(WRITER_QUEUE);
    let mut channels = Vec::new();
    let mut threads = Vec::new();
    let limits = Limits {
        frames: args.frames,
        deadline: args
            .duration_s
            .map(|s| Instant::now() + Duration::from_secs_f64(s)),
        idle: args.idle_timeout_s.map(Duration::from_secs_f64),
    };
    for camera in &args.cameras {
        let mut streams = vec![("frame", format!("/{camera}/image_raw"))];
        if args.depth {
            streams.push(("depth", format!("/{camera}/depth")));
        }
        for (stream, topic) in streams {
            let metadata = BTreeMap::from([(STREAM_METADATA_KEY.to_owned(), stream.to_owned())]);
            let channel = writer
                .add_channel(schema, &topic, "cdr", &metadata)
                .context("cannot write an MCAP channel")?;
            let index = channels.len();
            channels.push(channel);
            let (client_prefix, camera, stop, sender) = (
                args.prefix.clone(),
                camera.clone(),
                Arc::clone(&stop),
                sender.clone(),
            );
            let thread = std::thread::Builder::new()
                .name(format!("record-{camera}-{stream}"))
                .spawn(move || -> anyhow::Result<StreamReport> {
                    let client = Client::new(&client_prefix)?;
                    let receiving = Receiving {
                        channel: index,
                        camera: &camera,
                        topic,
                        stop: &stop,
                        sender,
                        limits,
                    };
                    if stream == "frame" {
                        receiving.pump(client.frames(&camera)?)
                    } else {
                        receiving.pump(client.depth(&camera)?)
                    }
                })?;
            threads.push(thread);
        }
    }
    drop(sender);
    let mut written = 0u64;
    let mut sequence = 0u32;
    for message in receiver {
        let header = mcap::records::MessageHeader {
            channel_id: channels[message.channel],
            sequence,
            log_time: message.timestamp_ns,
            publish_time: message.timestamp_ns,
        };
        writer
            .write_to_known_channel(&header, &message.payload)
            .with_context(|| format!("cannot write to {}", args.out.display()))?;
        sequence = sequence.wrapping_add(1);
        written += 1;
    }
    writer
        .finish()
        .with_context(|| format!("cannot finish {}", args.out.display()))?;
    for thread in threads {
        let report = thread
            .join()
            .map_err(|_| anyhow::anyhow!("a receiving thread panicked"))??;
        tracing::info!(topic = %report.topic, received = report.received, lost = report.lost, "recorded");
    }
    tracing::info!(messages = written, file = %args.out.display(), "recording finished");
    Ok(ExitCode::SUCCESS)
}

#[derive(Clone, Copy)]
struct Limits {
    frames: Option<u64>,
    deadline: Option<Instant>,
    idle: Option<Duration>,
}

struct Receiving<'a> {
    channel: usize,
    camera: &'a str,
    topic: String,
    stop: &'a AtomicBool,
    sender: mpsc::SyncSender<Encoded>,
    limits: Limits,
}

impl Receiving<'_> {
    fn pump<K: Recordable>(self, mut subscriber: Subscriber<K>) -> anyhow::Result<StreamReport> {
        let mut report = StreamReport {
            topic: self.topic.clone(),
            ..StreamReport::default()
        };
        let mut last_message = Instant::now();
        while !self.stop.load(Ordering::Relaxed) {
            if self.limits.frames.is_some_and(|n| report.received >= n)
                || self.limits.deadline.is_some_and(|d| Instant::now() >= d)
                || self
                    .limits
                    .idle
                    .is_some_and(|idle| last_message.elapsed() >= idle)
            {
                break;
            }
            let Some(message) = subscriber.recv(Duration::from_millis(100))? else {
                continue;
            };
            last_message = Instant::now();
            let (timestamp_ns, width, height) = K::stamp(&message);
            let data_len = K::pixel_count(&message) * K::BYTES_PER_PIXEL as usize;
            let mut payload = Vec::with_capacity(64 + data_len);
            ros2_image_cdr_head_into(
                &mut payload,
                timestamp_ns,
                self.camera,
                (width, height),
                K::ENCODING,
                false,
                width * K::BYTES_PER_PIXEL,
                data_len,
            );
            K::append_pixels(&message, &mut payload);
            drop(message);
            report.received += 1;
            let encoded = Encoded {
                channel: self.channel,
                timestamp_ns,
                payload,
            };
            if self.sender.send(encoded).is_err() {
                break;
            }
        }
        report.lost = subscriber.stats().lost;
        Ok(report)
    }
}
