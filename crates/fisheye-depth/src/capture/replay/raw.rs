//! Raw Y8 streams: `width * height`-byte gray frames, one after another, nothing else.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::{check_buffer, not_found_or_io, ReplayCounters, ReplayError, ReplayOptions};
use crate::capture::FrameSource;
use crate::capture::{FrameMeta, Next, SourceError};

/// How a raw stream of a given length splits into frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawLayout {
    pub frame_bytes: u64,
    pub whole_frames: u64,
    /// Bytes of a last, incomplete frame (0 when the length is a whole number of frames).
    pub trailing_bytes: u64,
}

/// Splits a stream of `stream_bytes` into `width x height` frames; `None` for a zero size.
#[must_use]
pub fn raw_layout(stream_bytes: u64, width: u32, height: u32) -> Option<RawLayout> {
    let frame_bytes = u64::from(width) * u64::from(height);
    if frame_bytes == 0 {
        return None;
    }
    Some(RawLayout {
        frame_bytes,
        whole_frames: stream_bytes / frame_bytes,
        trailing_bytes: stream_bytes % frame_bytes,
    })
}

/// Replays a raw Y8 stream; frame `i` is stamped `i / rate_hz` seconds. A truncated last frame
/// is an error naming its byte offset, after the whole frames before it were delivered.
#[derive(Debug)]
pub struct RawY8Source<R = File> {
    reader: R,
    path: PathBuf,
    width: u32,
    height: u32,
    layout: RawLayout,
    period_ns: u64,
    next_index: u64,
    skip_bad_frames: bool,
    counters: Arc<ReplayCounters>,
}

impl RawY8Source<File> {
    pub fn open(path: &Path, options: &ReplayOptions) -> Result<Self, ReplayError> {
        let file =
            crate::files::open_regular(path).map_err(|source| not_found_or_io(path, source))?;
        Self::from_reader(file, path, options)
    }
}

impl<R: Read + Seek> RawY8Source<R> {
    /// Reads a stream from any seekable reader; `path` names it in messages.
    pub fn from_reader(
        mut reader: R,
        path: &Path,
        options: &ReplayOptions,
    ) -> Result<Self, ReplayError> {
        let Some((width, height)) = options.frame_size else {
            return Err(ReplayError::BadOption {
                path: path.to_owned(),
                option: "frame-size",
                expected: "the WIDTHxHEIGHT of the raw frames",
                found: "none".to_owned(),
            });
        };
        let bad_size = || ReplayError::BadOption {
            path: path.to_owned(),
            option: "frame-size",
            expected: "a width and height of at least 1 pixel",
            found: format!("{width}x{height}"),
        };
        let stream_bytes = reader
            .seek(SeekFrom::End(0))
            .and_then(|end| reader.seek(SeekFrom::Start(0)).map(|_| end))
            .map_err(|source| ReplayError::io(path, source))?;
        let layout = raw_layout(stream_bytes, width, height).ok_or_else(bad_size)?;
        if stream_bytes == 0 {
            return Err(ReplayError::Empty {
                path: path.to_owned(),
                expected: "raw Y8 frames",
            });
        }
        Ok(Self {
            reader,
            path: path.to_owned(),
            width,
            height,
            layout,
            period_ns: options.frame_period_ns(path)?,
            next_index: 0,
            skip_bad_frames: options.skip_bad_frames,
            counters: Arc::clone(&options.counters),
        })
    }

    pub fn layout(&self) -> RawLayout {
        self.layout
    }
}

impl<R: Read + Seek + Send> FrameSource for RawY8Source<R> {
    fn width(&self) -> u32 {
        self.width
    }

    fn height(&self) -> u32 {
        self.height
    }

    fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
        check_buffer(pixels, self.width, self.height)?;
        let index = self.next_index;
        if index < self.layout.whole_frames {
            if let Err(source) = self.reader.read_exact(pixels) {
                if source.kind() == std::io::ErrorKind::UnexpectedEof {
                    // The file shrank while being read (a recording cut short): it ends here,
                    // and a rewind measures it again.
                    self.layout.whole_frames = index;
                    self.layout.trailing_bytes = 0;
                    self.next_index = index + 1;
                }
                return Err(ReplayError::io(&self.path, source).into());
            }
            self.next_index += 1;
            return Ok(Next::Frame(FrameMeta {
                sequence: index,
                timestamp_ns: index.saturating_mul(self.period_ns),
                ..FrameMeta::default()
            }));
        }
        if index == self.layout.whole_frames && self.layout.trailing_bytes > 0 {
            // Reported once; the stream then ends.
            self.next_index += 1;
            let error = ReplayError::TruncatedRaw {
                path: self.path.clone(),
                offset: index * self.layout.frame_bytes,
                found_bytes: self.layout.trailing_bytes,
                frame_bytes: self.layout.frame_bytes,
                width: self.width,
                height: self.height,
            };
            if self.skip_bad_frames {
                super::report_skipped(&error, &self.counters);
            } else {
                return Err(error.into());
            }
        }
        Ok(Next::EndOfStream)
    }

    fn rewind(&mut self) -> Result<(), SourceError> {
        // Measured again: the file may have changed since it was opened.
        let stream_bytes = self
            .reader
            .seek(SeekFrom::End(0))
            .and_then(|end| self.reader.seek(SeekFrom::Start(0)).map(|_| end))
            .map_err(|source| ReplayError::io(&self.path, source))?;
        if let Some(layout) = raw_layout(stream_bytes, self.width, self.height) {
            self.layout = layout;
        }
        self.next_index = 0;
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use std::io::Cursor;

    use super::*;

    #[test]
    fn whole_frames_then_a_truncation_error_with_its_offset() {
        let bytes: Vec<u8> = (0..(3 * 6 + 4)).map(|value| value as u8).collect();
        let options = ReplayOptions {
            frame_size: Some((3, 2)),
            ..ReplayOptions::default()
        };
        let mut source =
            RawY8Source::from_reader(Cursor::new(bytes.clone()), Path::new("x.raw"), &options)
                .unwrap();
        let mut frame = [0_u8; 6];
        for index in 0..3_u64 {
            let Next::Frame(meta) = source.next_frame(&mut frame).unwrap() else {
                panic!("frame {index}")
            };
            assert_eq!(meta.sequence, index);
            assert_eq!(
                &frame[..],
                &bytes[index as usize * 6..index as usize * 6 + 6]
            );
        }
        let error = source.next_frame(&mut frame).unwrap_err();
        assert!(error.to_string().contains("byte offset 18"), "{error}");
        assert_eq!(source.next_frame(&mut frame).unwrap(), Next::EndOfStream);
        source.rewind().unwrap();
        assert!(matches!(
            source.next_frame(&mut frame).unwrap(),
            Next::Frame(_)
        ));
    }

    #[test]
    fn a_file_cut_short_while_read_ends_and_is_measured_again_on_rewind() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cut.raw");
        std::fs::write(&path, [7_u8; 6 * 4]).unwrap();
        let options = ReplayOptions {
            frame_size: Some((3, 2)),
            ..ReplayOptions::default()
        };
        let mut source = RawY8Source::open(&path, &options).unwrap();
        let mut frame = [0_u8; 6];
        assert!(matches!(
            source.next_frame(&mut frame).unwrap(),
            Next::Frame(_)
        ));
        // Cut to one and a half frames while open.
        std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .unwrap()
            .set_len(9)
            .unwrap();
        let error = source.next_frame(&mut frame).unwrap_err();
        assert!(error.to_string().contains("cut.raw"), "{error}");
        assert_eq!(source.next_frame(&mut frame).unwrap(), Next::EndOfStream);
        source.rewind().unwrap();
        assert!(matches!(
            source.next_frame(&mut frame).unwrap(),
            Next::Frame(_)
        ));
        // The half frame left is reported once, then the stream ends.
        assert!(source.next_frame(&mut frame).is_err());
        assert_eq!(source.next_frame(&mut frame).unwrap(), Next::EndOfStream);
    }
}
