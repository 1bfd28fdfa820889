//! Why a recording could not be opened or replayed.

use std::path::PathBuf;

use crate::calibration::CalibrationError;

use super::image_message::ImageMessageError;

/// Why a replay could not open its recording or deliver a frame. Every variant names the file
/// and what was expected there.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    #[error("{path}: does not exist")]
    NotFound { path: PathBuf },
    #[error("{path}: cannot read")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: holds no frames (expected {expected})")]
    Empty {
        path: PathBuf,
        expected: &'static str,
    },
    #[error(
        "{path}: cannot tell the recording format (expected a folder with mav0/, a folder of \
         PNG/PGM/JPEG images, an .mcap file, or a .raw/.y8 file; set the format explicitly)"
    )]
    UnknownFormat { path: PathBuf },
    #[error("{path}: line {line}: expected {expected}, found `{found}`")]
    CsvRow {
        path: PathBuf,
        line: usize,
        expected: &'static str,
        found: String,
    },
    #[error("{csv_path}: line {line}: names {image_path}, which does not exist")]
    MissingImage {
        csv_path: PathBuf,
        line: usize,
        image_path: PathBuf,
    },
    #[error("{path}: cannot decode the image")]
    ImageDecode {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error(
        "{path}: frame is {found_width}x{found_height} pixels, the camera is \
         {expected_width}x{expected_height} (frames are never resized)"
    )]
    Resolution {
        path: PathBuf,
        expected_width: u32,
        expected_height: u32,
        found_width: u32,
        found_height: u32,
    },
    #[error("{path}: pixel format {found} is not supported (expected 8- or 16-bit gray or RGB)")]
    PixelFormat { path: PathBuf, found: String },
    #[error("{path}: option `{option}`: expected {expected}, found {found}")]
    BadOption {
        path: PathBuf,
        option: &'static str,
        expected: &'static str,
        found: String,
    },
    #[error(
        "{path}: truncated at byte offset {offset}: the last frame has {found_bytes} of its \
         {frame_bytes} bytes ({width}x{height} Y8)"
    )]
    TruncatedRaw {
        path: PathBuf,
        offset: u64,
        found_bytes: u64,
        frame_bytes: u64,
        width: u32,
        height: u32,
    },
    #[error("{path}: MCAP")]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{path}: has no topic `{topic}` (its topics: {})", list(.available))]
    TopicMissing {
        path: PathBuf,
        topic: String,
        available: Vec<String>,
    },
    #[error(
        "{path}: choose an image topic (expected exactly one sensor_msgs/msg/Image or \
         foxglove.RawImage topic; its topics: {})", list(.available)
    )]
    TopicAmbiguous {
        path: PathBuf,
        available: Vec<String>,
    },
    #[error(
        "{path}: topic `{topic}` has schema `{schema}` (expected sensor_msgs/msg/Image in CDR \
         or foxglove.RawImage in protobuf)"
    )]
    TopicSchema {
        path: PathBuf,
        topic: String,
        schema: String,
    },
    #[error("{path}: topic `{topic}`: message at log time {log_time_ns} ns")]
    BadMessage {
        path: PathBuf,
        topic: String,
        log_time_ns: u64,
        source: ImageMessageError,
    },
    #[error("{path}: calibration")]
    Calibration {
        path: PathBuf,
        source: Box<CalibrationError>,
    },
}

fn list(items: &[String]) -> String {
    if items.is_empty() {
        "none".to_owned()
    } else {
        items.join(", ")
    }
}

impl ReplayError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}
