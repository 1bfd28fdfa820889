//! MCAP recordings with ROS 2 `sensor_msgs/msg/Image` (CDR) or `foxglove.RawImage`
//! (protobuf) messages on one topic.
//!
//! The file is streamed with mcap's sans-IO linear reader: records are read from the open file
//! into the reader's own buffers, which are reused, so memory stays at about one chunk however
//! large the recording is, and no unsafe memory map is needed. The topic list comes from the
//! summary section when the file has one, else from one linear pass.

use std::collections::HashMap;
use std::fs::File;
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::op;
use mcap::sans_io::{
    LinearReadEvent, LinearReader, LinearReaderOptions, SummaryReadEvent, SummaryReader,
};

use super::image_message::{
    decode_foxglove_raw_image, decode_ros2_image, ImageMessage, ImageMessageError,
};
use super::{
    check_buffer, check_resolution, not_found_or_io, note_color_frame, report_skipped,
    ReplayCounters, ReplayError, ReplayOptions, TimestampMonitor,
};
use crate::capture::{FrameMeta, FrameSource, Next, SourceError};

/// The largest record (chunk or message) read, so a corrupt length cannot ask for more memory.
const MAX_RECORD_BYTES: usize = 1 << 30;

/// How the messages of a topic are serialized.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum McapMessageKind {
    /// `sensor_msgs/msg/Image` in CDR.
    Ros2Image,
    /// `foxglove.RawImage` in protobuf.
    FoxgloveRawImage,
}

impl McapMessageKind {
    fn of(message_encoding: &str, schema_name: &str) -> Option<Self> {
        match (message_encoding, schema_name) {
            ("cdr", "sensor_msgs/msg/Image" | "sensor_msgs/Image" | "") => Some(Self::Ros2Image),
            ("protobuf", "foxglove.RawImage") => Some(Self::FoxgloveRawImage),
            _ => None,
        }
    }

    /// Decodes one payload of this kind.
    pub fn decode(self, payload: &[u8]) -> Result<ImageMessage<'_>, ImageMessageError> {
        match self {
            Self::Ros2Image => decode_ros2_image(payload),
            Self::FoxgloveRawImage => decode_foxglove_raw_image(payload),
        }
    }
}

/// Channel metadata key that `record` sets to `frame` or `depth`; depth channels are never
/// picked as the frame topic when the file has several image topics.
pub const STREAM_METADATA_KEY: &str = "fisheye-depth.stream";

#[derive(Clone, Debug)]
struct ChannelInfo {
    id: u16,
    topic: String,
    message_encoding: String,
    schema_name: String,
    /// A depth map recorded beside the frames (32FC1), not a camera image.
    is_depth: bool,
}

fn is_depth_channel(metadata: &std::collections::BTreeMap<String, String>) -> bool {
    metadata.get(STREAM_METADATA_KEY).map(String::as_str) == Some("depth")
}

/// Replays the image messages of one MCAP topic in file order.
pub struct McapSource {
    path: PathBuf,
    topic: String,
    file: File,
    reader: LinearReader,
    channels: Vec<(u16, McapMessageKind)>,
    width: u32,
    height: u32,
    sixteen_bit_shift: u32,
    skip_bad_frames: bool,
    counters: Arc<ReplayCounters>,
    warned_color: bool,
    timestamps: TimestampMonitor,
    next_sequence: u64,
}

impl std::fmt::Debug for McapSource {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter
            .debug_struct("McapSource")
            .field("path", &self.path)
            .field("topic", &self.topic)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("next_sequence", &self.next_sequence)
            .finish_non_exhaustive()
    }
}

fn linear_reader() -> LinearReader {
    LinearReader::new_with_options(
        LinearReaderOptions::default().with_record_length_limit(MAX_RECORD_BYTES),
    )
}

fn mcap_error(path: &Path) -> impl Fn(mcap::McapError) -> ReplayError + '_ {
    move |source| ReplayError::Mcap {
        path: path.to_owned(),
        source,
    }
}

/// The most bytes handed to a reader at once. A reader's buffer grows by what it is handed, so
/// a record length read from a damaged file costs memory only as far as the file really goes.
const READ_BYTES: usize = 1 << 20;

/// Feeds the reader from the file; called on a `ReadRequest`.
fn feed(
    reader: &mut LinearReader,
    file: &mut File,
    wanted: usize,
    path: &Path,
) -> Result<(), ReplayError> {
    let read = file
        .read(reader.insert(wanted.min(READ_BYTES)))
        .map_err(|source| ReplayError::io(path, source))?;
    reader.notify_read(read);
    Ok(())
}

/// The channels from the summary section, or `None` where the file has none (or a damaged one).
fn channels_from_summary(file: &mut File) -> Option<Vec<ChannelInfo>> {
    let mut reader = SummaryReader::new_with_options(
        mcap::sans_io::SummaryReaderOptions::default().with_record_length_limit(MAX_RECORD_BYTES),
    );
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::SeekRequest(position) => {
                let at = file.seek(position).ok()?;
                reader.notify_seeked(at);
            }
            SummaryReadEvent::ReadRequest(wanted) => {
                let read = file.read(reader.insert(wanted.min(READ_BYTES))).ok()?;
                reader.notify_read(read);
            }
        }
    }
    let summary = reader.finish()?;
    if summary.channels.is_empty() {
        return None;
    }
    let mut channels: Vec<ChannelInfo> = summary
        .channels
        .values()
        .map(|channel| ChannelInfo {
            id: channel.id,
            topic: channel.topic.clone(),
            message_encoding: channel.message_encoding.clone(),
            schema_name: channel
                .schema
                .as_ref()
                .map(|schema| schema.name.clone())
                .unwrap_or_default(),
            is_depth: is_depth_channel(&channel.metadata),
        })
        .collect();
    channels.sort_by_key(|channel| channel.id);
    Some(channels)
}

/// Decompresses every compressed chunk once, into at most its declared size plus one byte, and
/// refuses the file where a chunk's data does not decompress to exactly that size.
///
/// mcap 0.24's streaming decompression loops without end on a chunk whose compressed data ends
/// before its declared uncompressed size (found by the `mcap_file` fuzz target), so such a
/// chunk must never reach the linear reader.
fn check_compressed_chunks(path: &Path) -> Result<(), ReplayError> {
    let mut file =
        crate::files::open_regular(path).map_err(|source| not_found_or_io(path, source))?;
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_record_length_limit(MAX_RECORD_BYTES)
            .with_emit_chunks(true),
    );
    let mut decompressed = Vec::new();
    while let Some(event) = reader.next_event() {
        let (opcode, data) = match event.map_err(mcap_error(path))? {
            LinearReadEvent::ReadRequest(wanted) => {
                feed(&mut reader, &mut file, wanted, path)?;
                continue;
            }
            LinearReadEvent::Record { opcode, data } => (opcode, data),
        };
        if opcode != op::CHUNK {
            continue;
        }
        let mcap::records::Record::Chunk { header, data } =
            mcap::parse_record(opcode, data).map_err(mcap_error(path))?
        else {
            continue;
        };
        let declared = header.uncompressed_size;
        // The chunk's own claim is no bound: a small compressed chunk may declare (and
        // decompress to) any size, so the claim itself is held to the record limit first.
        if !header.compression.is_empty() && declared > MAX_RECORD_BYTES as u64 {
            return Err(ReplayError::Mcap {
                path: path.to_owned(),
                source: mcap::McapError::DecompressionError(format!(
                    "a {} chunk declares uncompressed_size {declared}, more than the \
                     {MAX_RECORD_BYTES} bytes a record may have",
                    header.compression
                )),
            });
        }
        decompressed.clear();
        let read = match header.compression.as_str() {
            "" => {
                check_chunk_records(&data, path)?;
                continue;
            }
            "zstd" => zstd::stream::read::Decoder::new(&data[..]).and_then(|decoder| {
                decoder
                    .take(declared.saturating_add(1))
                    .read_to_end(&mut decompressed)
            }),
            "lz4" => lz4::Decoder::new(&data[..]).and_then(|decoder| {
                decoder
                    .take(declared.saturating_add(1))
                    .read_to_end(&mut decompressed)
            }),
            // The reader refuses unknown compressions.
            _ => continue,
        };
        let found = match read {
            Ok(found) => found as u64,
            Err(error) => {
                return Err(ReplayError::Mcap {
                    path: path.to_owned(),
                    source: mcap::McapError::DecompressionError(format!(
                        "{} chunk: {error}",
                        header.compression
                    )),
                })
            }
        };
        if found != declared {
            return Err(ReplayError::Mcap {
                path: path.to_owned(),
                source: mcap::McapError::DecompressionError(format!(
                    "a {} chunk declares {declared} uncompressed bytes but holds {}",
                    header.compression,
                    if found > declared {
                        "more".to_owned()
                    } else {
                        found.to_string()
                    }
                )),
            });
        }
        check_chunk_records(&decompressed, path)?;
    }
    Ok(())
}

/// Checks that the records of a chunk (opcode, u64 length, body) end where the chunk does:
/// mcap 0.24 sizes its buffer by a record's length before it looks at the chunk's.
fn check_chunk_records(mut records: &[u8], path: &Path) -> Result<(), ReplayError> {
    while !records.is_empty() {
        let fits = records
            .get(1..9)
            .and_then(|length| {
                let mut bytes = [0_u8; 8];
                bytes.copy_from_slice(length);
                usize::try_from(u64::from_le_bytes(bytes)).ok()
            })
            .and_then(|length| length.checked_add(9))
            .filter(|&end| end <= records.len());
        let Some(end) = fits else {
            return Err(ReplayError::Mcap {
                path: path.to_owned(),
                source: mcap::McapError::UnexpectedEoc,
            });
        };
        records = &records[end..];
    }
    Ok(())
}

/// The channels from one pass over the whole file.
fn channels_from_scan(path: &Path) -> Result<Vec<ChannelInfo>, ReplayError> {
    let mut file =
        crate::files::open_regular(path).map_err(|source| not_found_or_io(path, source))?;
    let mut reader = linear_reader();
    let mut schema_names: HashMap<u16, String> = HashMap::new();
    let mut channels: Vec<(ChannelInfo, u16)> = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(mcap_error(path))? {
            LinearReadEvent::ReadRequest(wanted) => feed(&mut reader, &mut file, wanted, path)?,
            LinearReadEvent::Record { opcode, data }
                if opcode == op::SCHEMA || opcode == op::CHANNEL =>
            {
                match mcap::parse_record(opcode, data).map_err(mcap_error(path))? {
                    mcap::records::Record::Schema { header, .. } => {
                        schema_names.insert(header.id, header.name);
                    }
                    mcap::records::Record::Channel(channel) => {
                        let schema_id = channel.schema_id;
                        channels.push((
                            ChannelInfo {
                                id: channel.id,
                                is_depth: is_depth_channel(&channel.metadata),
                                topic: channel.topic,
                                message_encoding: channel.message_encoding,
                                schema_name: String::new(),
                            },
                            schema_id,
                        ));
                    }
                    _ => {}
                }
            }
            LinearReadEvent::Record { .. } => {}
        }
    }
    Ok(channels
        .into_iter()
        .map(|(mut channel, schema_id)| {
            channel.schema_name = schema_names.get(&schema_id).cloned().unwrap_or_default();
            channel
        })
        .collect())
}

/// A message record's channel id, log time and payload (the record body is `channel_id` u16,
/// sequence u32, `log_time` u64, `publish_time` u64, then the payload).
fn split_message(record: &[u8]) -> Option<(u16, u64, &[u8])> {
    let (header, payload) = record.split_first_chunk::<22>()?;
    let channel_id = u16::from_le_bytes([header[0], header[1]]);
    let mut log_time = [0_u8; 8];
    log_time.copy_from_slice(&header[6..14]);
    Some((channel_id, u64::from_le_bytes(log_time), payload))
}

impl McapSource {
    pub fn open(path: &Path, options: &ReplayOptions) -> Result<Self, ReplayError> {
        check_compressed_chunks(path)?;
        let mut file =
            crate::files::open_regular(path).map_err(|source| not_found_or_io(path, source))?;
        let all_channels = match channels_from_summary(&mut file) {
            Some(channels) => channels,
            None => channels_from_scan(path)?,
        };
        let mut topics: Vec<String> = all_channels
            .iter()
            .map(|channel| channel.topic.clone())
            .collect();
        topics.sort();
        topics.dedup();
        let topic = if let Some(topic) = &options.topic {
            topic.clone()
        } else {
            let mut image_topics: Vec<&str> = all_channels
                .iter()
                .filter(|channel| {
                    !channel.is_depth
                        && McapMessageKind::of(&channel.message_encoding, &channel.schema_name)
                            .is_some()
                })
                .map(|channel| channel.topic.as_str())
                .collect();
            image_topics.dedup();
            match image_topics.as_slice() {
                [only] => (*only).to_owned(),
                _ => {
                    return Err(ReplayError::TopicAmbiguous {
                        path: path.to_owned(),
                        available: topics,
                    })
                }
            }
        };
        let mut channels = Vec::new();
        for channel in all_channels.iter().filter(|channel| channel.topic == topic) {
            let Some(kind) = McapMessageKind::of(&channel.message_encoding, &channel.schema_name)
            else {
                return Err(ReplayError::TopicSchema {
                    path: path.to_owned(),
                    topic,
                    schema: format!("{} ({})", channel.schema_name, channel.message_encoding),
                });
            };
            channels.push((channel.id, kind));
        }
        if channels.is_empty() {
            return Err(ReplayError::TopicMissing {
                path: path.to_owned(),
                topic,
                available: topics,
            });
        }
        file.rewind()
            .map_err(|source| ReplayError::io(path, source))?;
        let mut source = Self {
            path: path.to_owned(),
            topic,
            file,
            reader: linear_reader(),
            channels,
            width: 0,
            height: 0,
            sixteen_bit_shift: options.sixteen_bit_shift(path)?,
            skip_bad_frames: options.skip_bad_frames,
            counters: Arc::clone(&options.counters),
            warned_color: false,
            timestamps: TimestampMonitor::default(),
            next_sequence: 0,
        };
        let (width, height) = match options.frame_size {
            Some(size) => size,
            None => source.first_frame_size()?,
        };
        source.width = width;
        source.height = height;
        Ok(source)
    }

    #[must_use]
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Reads up to the topic's first decodable message for its size, then starts over.
    fn first_frame_size(&mut self) -> Result<(u32, u32), ReplayError> {
        let path = self.path.clone();
        let size = loop {
            let Some(event) = self.reader.next_event() else {
                return Err(ReplayError::Empty {
                    path,
                    expected: "image messages on the chosen topic",
                });
            };
            match event.map_err(mcap_error(&path))? {
                LinearReadEvent::ReadRequest(wanted) => {
                    feed(&mut self.reader, &mut self.file, wanted, &path)?;
                }
                LinearReadEvent::Record { opcode, data } if opcode == op::MESSAGE => {
                    let Some((channel_id, log_time_ns, payload)) = split_message(data) else {
                        continue;
                    };
                    let Some(&(_, kind)) = self.channels.iter().find(|(id, _)| *id == channel_id)
                    else {
                        continue;
                    };
                    match kind.decode(payload) {
                        Ok(message) => break (message.width, message.height),
                        Err(source) => {
                            let error = ReplayError::BadMessage {
                                path: path.clone(),
                                topic: self.topic.clone(),
                                log_time_ns,
                                source,
                            };
                            if !self.skip_bad_frames {
                                return Err(error);
                            }
                            tracing::warn!(error = %crate::errors::chain(&error), "cannot read an image message's size; trying the next");
                        }
                    }
                }
                LinearReadEvent::Record { .. } => {}
            }
        };
        self.restart()?;
        Ok(size)
    }

    fn restart(&mut self) -> Result<(), ReplayError> {
        self.file
            .rewind()
            .map_err(|source| ReplayError::io(&self.path, source))?;
        self.reader = linear_reader();
        self.timestamps.reset();
        self.next_sequence = 0;
        Ok(())
    }
}

impl FrameSource for McapSource {
    fn width(&self) -> u32 {
        self.width
    }

    fn height(&self) -> u32 {
        self.height
    }

    fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
        check_buffer(pixels, self.width, self.height)?;
        loop {
            let Some(event) = self.reader.next_event() else {
                return Ok(Next::EndOfStream);
            };
            let event = event.map_err(mcap_error(&self.path))?;
            let (opcode, data) = match event {
                LinearReadEvent::ReadRequest(wanted) => {
                    feed(&mut self.reader, &mut self.file, wanted, &self.path)?;
                    continue;
                }
                LinearReadEvent::Record { opcode, data } => (opcode, data),
            };
            if opcode != op::MESSAGE {
                continue;
            }
            let Some((channel_id, log_time_ns, payload)) = split_message(data) else {
                continue;
            };
            let Some(&(_, kind)) = self.channels.iter().find(|(id, _)| *id == channel_id) else {
                continue;
            };
            let sequence = self.next_sequence;
            self.next_sequence += 1;
            let bad_message = |source| ReplayError::BadMessage {
                path: self.path.clone(),
                topic: self.topic.clone(),
                log_time_ns,
                source,
            };
            let decoded = kind
                .decode(payload)
                .map_err(bad_message)
                .and_then(|message| {
                    check_resolution(
                        &self.path,
                        (self.width, self.height),
                        (message.width, message.height),
                    )?;
                    message
                        .write_gray(pixels, self.sixteen_bit_shift)
                        .map_err(bad_message)?;
                    Ok(message)
                });
            match decoded {
                Ok(message) => {
                    if message.encoding.is_color() {
                        note_color_frame(&self.path, &mut self.warned_color, &self.counters);
                    }
                    // The message's own stamp is the capture time; unset stamps fall back to
                    // the time the recorder logged the message.
                    let timestamp_ns = if message.timestamp_ns == 0 {
                        log_time_ns
                    } else {
                        message.timestamp_ns
                    };
                    self.timestamps
                        .observe(timestamp_ns, &self.path, &self.counters);
                    return Ok(Next::Frame(FrameMeta {
                        sequence,
                        timestamp_ns,
                        ..FrameMeta::default()
                    }));
                }
                Err(error) if self.skip_bad_frames => report_skipped(&error, &self.counters),
                Err(error) => return Err(error.into()),
            }
        }
    }

    fn rewind(&mut self) -> Result<(), SourceError> {
        self.restart()?;
        Ok(())
    }
}
