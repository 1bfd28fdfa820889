//! Replays of recordings as frame sources: ASL / `EuRoC` / TUM VI folders, plain folders of
//! images, raw Y8 streams and MCAP files with ROS 2 or Foxglove image messages.
//!
//! [`open_replay`] detects the format; every source checks each frame against the camera's
//! resolution (never resizing), converts color and 16-bit samples to 8-bit gray, and either
//! stops at the first bad frame or, with [`ReplayOptions::skip_bad_frames`], logs and skips it.

mod asl;
mod csv;
mod error;
mod folder;
mod image_file;
pub mod image_message;
mod mcap_source;
mod raw;

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

pub use asl::AslSource;
pub use csv::{parse_data_csv, CsvError, CsvRow};
pub use error::ReplayError;
pub use folder::ImageFolderSource;
pub use image_message::{
    decode_foxglove_raw_image, decode_ros2_image, ImageMessage, ImageMessageError, PixelEncoding,
};
pub use mcap_source::{McapMessageKind, McapSource, STREAM_METADATA_KEY};
pub use raw::{raw_layout, RawLayout, RawY8Source};

use crate::calibration::Rig;
use crate::capture::FrameSource;

/// The recording formats a replay reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReplayFormat {
    /// `DIR/mav0/camN/data.csv` + `data/*.png` (ASL, `EuRoC`, TUM VI).
    Asl,
    /// A folder of PNG / PGM / JPEG images, sorted by name, timed by [`ReplayOptions::rate_hz`].
    ImageFolder,
    /// An MCAP file with `sensor_msgs/msg/Image` (CDR) or `foxglove.RawImage` (protobuf).
    Mcap,
    /// Concatenated 8-bit gray frames of [`ReplayOptions::frame_size`].
    RawY8,
}

impl ReplayFormat {
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Asl => "asl",
            Self::ImageFolder => "images",
            Self::Mcap => "mcap",
            Self::RawY8 => "raw",
        }
    }

    /// Parses a format name as [`Self::name`] writes it (`euroc` and `y8` also accepted).
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name.to_ascii_lowercase().as_str() {
            "asl" | "euroc" | "tumvi" | "tum-vi" => Self::Asl,
            "images" | "folder" | "image-folder" => Self::ImageFolder,
            "mcap" => Self::Mcap,
            "raw" | "y8" => Self::RawY8,
            _ => return None,
        })
    }
}

/// Counters a replay keeps while running; shared so the caller can read them while the source
/// is boxed away.
#[derive(Debug, Default)]
pub struct ReplayCounters {
    /// Frames whose timestamp was earlier than the previous frame's.
    pub timestamps_backwards: AtomicU64,
    /// Bad frames skipped under [`ReplayOptions::skip_bad_frames`].
    pub frames_skipped: AtomicU64,
    /// Frames that were color and converted to gray.
    pub frames_from_color: AtomicU64,
}

impl ReplayCounters {
    pub fn timestamps_backwards(&self) -> u64 {
        self.timestamps_backwards.load(Ordering::Relaxed)
    }
    pub fn frames_skipped(&self) -> u64 {
        self.frames_skipped.load(Ordering::Relaxed)
    }
    pub fn frames_from_color(&self) -> u64 {
        self.frames_from_color.load(Ordering::Relaxed)
    }
}

/// How a recording is opened and replayed.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// The format, or `None` to detect it from the path.
    pub format: Option<ReplayFormat>,
    /// The camera's frame size (width, height). Frames of another size are errors. `None`:
    /// the calibration's size where the recording has one, else the first frame's. Required
    /// for raw streams.
    pub frame_size: Option<(u32, u32)>,
    /// Which `camN` of an ASL folder to read.
    pub camera_index: usize,
    /// Frame rate for formats without timestamps (image folders, raw streams).
    pub rate_hz: f64,
    /// The MCAP topic; `None` picks the file's only image topic.
    pub topic: Option<String>,
    /// The bits actually used by 16-bit samples (e.g. 10 or 12); `None` for full 16-bit range.
    pub sixteen_bit_depth: Option<u32>,
    /// Log (warn) and skip a bad frame instead of stopping the replay.
    pub skip_bad_frames: bool,
    /// Read `camN/sensor.yaml` or a Kalibr camchain in the ASL folder when present.
    pub load_calibration: bool,
    pub counters: Arc<ReplayCounters>,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            format: None,
            frame_size: None,
            camera_index: 0,
            rate_hz: 30.0,
            topic: None,
            sixteen_bit_depth: None,
            skip_bad_frames: false,
            load_calibration: true,
            counters: Arc::default(),
        }
    }
}

impl ReplayOptions {
    /// How far 16-bit samples are shifted to become 8-bit.
    pub(crate) fn sixteen_bit_shift(&self, path: &Path) -> Result<u32, ReplayError> {
        match self.sixteen_bit_depth {
            None => Ok(8),
            Some(depth @ 8..=16) => Ok(depth - 8),
            Some(depth) => Err(ReplayError::BadOption {
                path: path.to_owned(),
                option: "sixteen-bit-depth",
                expected: "8 to 16 bits",
                found: depth.to_string(),
            }),
        }
    }

    /// The frame period for formats timed by [`Self::rate_hz`].
    pub(crate) fn frame_period_ns(&self, path: &Path) -> Result<u64, ReplayError> {
        if crate::capture::pacing::valid_rate_hz(self.rate_hz) {
            Ok((1e9 / self.rate_hz).round() as u64)
        } else {
            Err(ReplayError::BadOption {
                path: path.to_owned(),
                option: "rate-hz",
                expected: crate::capture::pacing::RATE_RANGE,
                found: self.rate_hz.to_string(),
            })
        }
    }
}

/// An opened replay with what was learnt while opening it.
pub struct OpenedReplay {
    pub source: Box<dyn FrameSource>,
    pub format: ReplayFormat,
    /// The recording's own calibration (ASL `sensor.yaml` / camchain), where it has one.
    pub calibration: Option<Rig>,
    pub counters: Arc<ReplayCounters>,
}

/// Opens a recording, detecting its format unless [`ReplayOptions::format`] names it.
pub fn open_replay(
    path: &Path,
    options: &ReplayOptions,
) -> Result<Box<dyn FrameSource>, ReplayError> {
    Ok(open_replay_detailed(path, options)?.source)
}

/// Like [`open_replay`], also returning the format, calibration and counters.
pub fn open_replay_detailed(
    path: &Path,
    options: &ReplayOptions,
) -> Result<OpenedReplay, ReplayError> {
    let format = match options.format {
        Some(format) => format,
        None => detect_format(path)?,
    };
    let (source, calibration): (Box<dyn FrameSource>, _) = match format {
        ReplayFormat::Asl => {
            let source = AslSource::open(path, options)?;
            let calibration = source.calibration().cloned();
            (Box::new(source), calibration)
        }
        ReplayFormat::ImageFolder => (Box::new(ImageFolderSource::open(path, options)?), None),
        ReplayFormat::Mcap => (Box::new(McapSource::open(path, options)?), None),
        ReplayFormat::RawY8 => (Box::new(RawY8Source::open(path, options)?), None),
    };
    Ok(OpenedReplay {
        source,
        format,
        calibration,
        counters: Arc::clone(&options.counters),
    })
}

/// Tells the format from the path: a folder with `mav0/` (or `data.csv`), a folder of images,
/// `.mcap`, `.raw` / `.y8`.
pub fn detect_format(path: &Path) -> Result<ReplayFormat, ReplayError> {
    let metadata = std::fs::metadata(path).map_err(|source| not_found_or_io(path, source))?;
    if metadata.is_dir() {
        if path.join("mav0").is_dir()
            || path.join("data.csv").is_file()
            || path.join("cam0").is_dir()
        {
            return Ok(ReplayFormat::Asl);
        }
        let entries = std::fs::read_dir(path).map_err(|source| ReplayError::io(path, source))?;
        let mut any_entry = false;
        for entry in entries {
            let entry = entry.map_err(|source| ReplayError::io(path, source))?;
            any_entry = true;
            if folder::is_image_file_name(&entry.path()) {
                return Ok(ReplayFormat::ImageFolder);
            }
        }
        if !any_entry {
            return Err(ReplayError::Empty {
                path: path.to_owned(),
                expected: "mav0/camN/data.csv or PNG/PGM/JPEG images",
            });
        }
        return Err(ReplayError::UnknownFormat {
            path: path.to_owned(),
        });
    }
    let extension = path
        .extension()
        .and_then(|extension| extension.to_str())
        .map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("mcap") => Ok(ReplayFormat::Mcap),
        Some("raw" | "y8" | "gray") => Ok(ReplayFormat::RawY8),
        _ => Err(ReplayError::UnknownFormat {
            path: path.to_owned(),
        }),
    }
}

pub(crate) fn not_found_or_io(path: &Path, source: std::io::Error) -> ReplayError {
    if source.kind() == std::io::ErrorKind::NotFound {
        ReplayError::NotFound {
            path: path.to_owned(),
        }
    } else {
        ReplayError::io(path, source)
    }
}

/// Warns about and counts timestamps that go backwards, logging rate-limited.
#[derive(Debug, Default)]
pub(crate) struct TimestampMonitor {
    previous_ns: Option<u64>,
}

impl TimestampMonitor {
    pub(crate) fn observe(&mut self, timestamp_ns: u64, origin: &Path, counters: &ReplayCounters) {
        if let Some(previous_ns) = self.previous_ns {
            if timestamp_ns < previous_ns {
                let count = counters
                    .timestamps_backwards
                    .fetch_add(1, Ordering::Relaxed)
                    + 1;
                // Log the 1st, 2nd, 4th, 8th, ... occurrence so a bad recording does not flood.
                if count.is_power_of_two() {
                    tracing::warn!(
                        path = %origin.display(),
                        timestamp_ns,
                        previous_ns,
                        count,
                        "frame timestamp goes backwards"
                    );
                }
            }
        }
        self.previous_ns = Some(timestamp_ns);
    }

    pub(crate) fn reset(&mut self) {
        self.previous_ns = None;
    }
}

/// Records a skipped bad frame (the caller has decided to skip it).
pub(crate) fn report_skipped(error: &ReplayError, counters: &ReplayCounters) {
    let count = counters.frames_skipped.fetch_add(1, Ordering::Relaxed) + 1;
    tracing::warn!(error = %crate::errors::chain(&error), skipped = count, "skipping a bad frame");
}

/// Counts a color frame and warns once per source.
pub(crate) fn note_color_frame(origin: &Path, warned: &mut bool, counters: &ReplayCounters) {
    counters.frames_from_color.fetch_add(1, Ordering::Relaxed);
    if !*warned {
        *warned = true;
        tracing::warn!(path = %origin.display(), "recording holds color frames; converting them to gray");
    }
}

/// Checks a frame size against the camera's.
pub(crate) fn check_resolution(
    path: &Path,
    expected: (u32, u32),
    found: (u32, u32),
) -> Result<(), ReplayError> {
    if expected == found {
        Ok(())
    } else {
        Err(ReplayError::Resolution {
            path: path.to_owned(),
            expected_width: expected.0,
            expected_height: expected.1,
            found_width: found.0,
            found_height: found.1,
        })
    }
}

/// Checks the caller's buffer against the frame size.
pub(crate) fn check_buffer(
    pixels: &[u8],
    width: u32,
    height: u32,
) -> Result<(), crate::capture::SourceError> {
    let expected = width as usize * height as usize;
    if pixels.len() == expected {
        Ok(())
    } else {
        Err(crate::capture::SourceError::BufferSize {
            expected,
            found: pixels.len(),
            width,
            height,
        })
    }
}
