//! Frame sources: everything that yields camera frames (the synthetic camera, replays of
//! recordings, and V4L2 devices). A source writes each frame into a buffer the caller provides
//! (in the daemon, a loaned shared-memory sample), so no source allocates per frame. `memory`
//! keeps a source's first frames in memory and loops them (rendered or decoded once).

pub mod memory;
pub mod pacing;
pub mod replay;
pub mod retry;
pub mod synthetic;
pub mod v4l2;

use std::path::PathBuf;

/// What a source knows about one frame besides its pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameMeta {
    /// Frame counter of this source, from 0, without gaps unless frames were skipped.
    pub sequence: u64,
    /// The source's own time of the frame in nanoseconds: a recording's timestamps, a live
    /// device's CLOCK_MONOTONIC stamp at exposure, the synthetic camera's clock. Pacing reads
    /// it; it travels on as `FrameHeader::source_timestamp_ns`.
    pub timestamp_ns: u64,
    pub exposure_us: Option<f32>,
    pub gain: Option<f32>,
}

/// The result of asking a source for its next frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Next {
    /// A frame was written into the caller's buffer.
    Frame(FrameMeta),
    /// The source has no more frames.
    EndOfStream,
}

/// A source of 8-bit grayscale frames of a fixed size.
pub trait FrameSource: Send {
    /// Frame width in pixels.
    fn width(&self) -> u32;
    /// Frame height in pixels.
    fn height(&self) -> u32;
    /// Writes the next frame, row-major with stride = width, into `pixels` (exactly
    /// `width * height` bytes) and returns its metadata.
    fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError>;
    /// Starts again from the first frame (for `loop` pacing); sources that cannot say so.
    fn rewind(&mut self) -> Result<(), SourceError> {
        Err(SourceError::CannotRewind)
    }
    /// Whether frames come from a live device at its own rate, stamped with CLOCK_MONOTONIC at
    /// capture: the capture loop then neither paces them nor stamps them again.
    fn is_live(&self) -> bool {
        false
    }
}

/// Why a source could not deliver a frame. Variants name the file and what was expected.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    #[error("{path}: cannot read")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("frame buffer holds {found} bytes, expected {expected} ({width}x{height})")]
    BufferSize {
        expected: usize,
        found: usize,
        width: u32,
        height: u32,
    },
    #[error("this source cannot start again from its first frame")]
    CannotRewind,
    #[error(transparent)]
    Replay(Box<replay::ReplayError>),
    #[error(transparent)]
    V4l2(Box<v4l2::V4l2Error>),
}

impl SourceError {
    /// The source is waiting for its device to come back (it logged the loss and paces its own
    /// tries): the caller asks again without a warning or a wait of its own.
    pub fn is_reconnecting(&self) -> bool {
        matches!(self, Self::V4l2(error) if matches!(**error, v4l2::V4l2Error::Disconnected { .. }))
    }
}

impl From<v4l2::V4l2Error> for SourceError {
    fn from(error: v4l2::V4l2Error) -> Self {
        Self::V4l2(Box::new(error))
    }
}

impl From<replay::ReplayError> for SourceError {
    fn from(error: replay::ReplayError) -> Self {
        Self::Replay(Box::new(error))
    }
}
