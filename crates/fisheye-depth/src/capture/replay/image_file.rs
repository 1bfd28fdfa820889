//! Image files decoded to 8-bit gray, and the sequence of timed image files that ASL folders
//! and plain image folders replay.

use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use image::{ColorType, ImageDecoder, ImageReader};

use super::image_message::{luma, scale_sixteen_bit};
use super::{
    check_buffer, check_resolution, note_color_frame, report_skipped, ReplayCounters, ReplayError,
    TimestampMonitor,
};
use crate::capture::{FrameMeta, Next, SourceError};
use crate::files::MAX_IMAGE_FILE_BYTES;

/// Decodes image files into the caller's gray frame. The file's bytes and, for anything but
/// 8-bit gray, the decoded samples go through buffers kept between frames.
#[derive(Debug)]
pub(crate) struct ImageFileDecoder {
    file_bytes: Vec<u8>,
    samples: Vec<u8>,
    sixteen_bit_shift: u32,
    warned_color: bool,
}

impl ImageFileDecoder {
    pub(crate) fn new(sixteen_bit_shift: u32) -> Self {
        Self {
            file_bytes: Vec::new(),
            samples: Vec::new(),
            sixteen_bit_shift,
            warned_color: false,
        }
    }

    fn load(&mut self, path: &Path) -> Result<(), ReplayError> {
        crate::files::read_regular_into(path, MAX_IMAGE_FILE_BYTES, &mut self.file_bytes)
            .map_err(|source| super::not_found_or_io(path, source))
    }

    fn decoder<'a>(bytes: &'a [u8], path: &Path) -> Result<impl ImageDecoder + 'a, ReplayError> {
        let decode_error = |source| ReplayError::ImageDecode {
            path: path.to_owned(),
            source,
        };
        let mut reader = ImageReader::new(Cursor::new(bytes));
        // The content decides; the extension only where the magic bytes say nothing.
        if let Ok(format) = image::ImageFormat::from_path(path) {
            reader.set_format(format);
        }
        let reader = reader
            .with_guessed_format()
            .map_err(|source| ReplayError::io(path, source))?;
        reader.into_decoder().map_err(decode_error)
    }

    /// The image's size, from its header alone.
    pub(crate) fn dimensions(&mut self, path: &Path) -> Result<(u32, u32), ReplayError> {
        self.load(path)?;
        Ok(Self::decoder(&self.file_bytes, path)?.dimensions())
    }

    /// Decodes `path` into `gray` (stride = width) after checking its size is `expected`.
    pub(crate) fn decode_gray(
        &mut self,
        path: &Path,
        expected: (u32, u32),
        gray: &mut [u8],
        counters: &ReplayCounters,
    ) -> Result<(), ReplayError> {
        self.load(path)?;
        let decoder = Self::decoder(&self.file_bytes, path)?;
        check_resolution(path, expected, decoder.dimensions())?;
        let color_type = decoder.color_type();
        let decode_error = |source| ReplayError::ImageDecode {
            path: path.to_owned(),
            source,
        };
        if color_type == ColorType::L8 {
            return decoder.read_image(gray).map_err(decode_error);
        }
        let Ok(total_bytes) = usize::try_from(decoder.total_bytes()) else {
            return Err(ReplayError::PixelFormat {
                path: path.to_owned(),
                found: format!("{color_type:?} too large"),
            });
        };
        self.samples.resize(total_bytes, 0);
        decoder
            .read_image(&mut self.samples)
            .map_err(decode_error)?;
        let shift = self.sixteen_bit_shift;
        // 16-bit samples come out of the decoder in native byte order.
        let sixteen =
            |bytes: &[u8]| scale_sixteen_bit(u16::from_ne_bytes([bytes[0], bytes[1]]), shift);
        let samples = &self.samples;
        match color_type {
            ColorType::La8 => fill(gray, samples, 2, |pixel| pixel[0]),
            ColorType::L16 => fill(gray, samples, 2, sixteen),
            ColorType::La16 => fill(gray, samples, 4, sixteen),
            ColorType::Rgb8 => fill(gray, samples, 3, |pixel| luma(pixel[0], pixel[1], pixel[2])),
            ColorType::Rgba8 => fill(gray, samples, 4, |pixel| luma(pixel[0], pixel[1], pixel[2])),
            ColorType::Rgb16 | ColorType::Rgba16 => {
                let step = if color_type == ColorType::Rgb16 { 6 } else { 8 };
                fill(gray, samples, step, |pixel| {
                    luma(
                        sixteen(&pixel[0..2]),
                        sixteen(&pixel[2..4]),
                        sixteen(&pixel[4..6]),
                    )
                });
            }
            other => {
                return Err(ReplayError::PixelFormat {
                    path: path.to_owned(),
                    found: format!("{other:?}"),
                })
            }
        }
        if color_type.has_color() {
            note_color_frame(path, &mut self.warned_color, counters);
        }
        Ok(())
    }
}

fn fill(gray: &mut [u8], samples: &[u8], bytes_per_pixel: usize, to_gray: impl Fn(&[u8]) -> u8) {
    for (out, pixel) in gray.iter_mut().zip(samples.chunks_exact(bytes_per_pixel)) {
        *out = to_gray(pixel);
    }
}

/// One frame of an image sequence.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct ImageEntry {
    pub(crate) timestamp_ns: u64,
    pub(crate) path: PathBuf,
}

/// A sequence of timed image files replayed in order.
#[derive(Debug)]
pub(crate) struct ImageSequence {
    entries: Vec<ImageEntry>,
    next_index: usize,
    width: u32,
    height: u32,
    decoder: ImageFileDecoder,
    skip_bad_frames: bool,
    counters: Arc<ReplayCounters>,
    timestamps: TimestampMonitor,
}

impl ImageSequence {
    /// `frame_size` is the camera's; `None` takes the first readable image's.
    pub(crate) fn new(
        origin: &Path,
        entries: Vec<ImageEntry>,
        frame_size: Option<(u32, u32)>,
        options: &super::ReplayOptions,
    ) -> Result<Self, ReplayError> {
        let mut decoder = ImageFileDecoder::new(options.sixteen_bit_shift(origin)?);
        let (width, height) = match frame_size {
            Some(size) => size,
            None => first_dimensions(&mut decoder, origin, &entries, options)?,
        };
        Ok(Self {
            entries,
            next_index: 0,
            width,
            height,
            decoder,
            skip_bad_frames: options.skip_bad_frames,
            counters: Arc::clone(&options.counters),
            timestamps: TimestampMonitor::default(),
        })
    }

    pub(crate) fn width(&self) -> u32 {
        self.width
    }

    pub(crate) fn height(&self) -> u32 {
        self.height
    }

    pub(crate) fn len(&self) -> usize {
        self.entries.len()
    }

    pub(crate) fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
        check_buffer(pixels, self.width, self.height)?;
        while let Some(entry) = self.entries.get(self.next_index) {
            let sequence = self.next_index as u64;
            self.next_index += 1;
            match self.decoder.decode_gray(
                &entry.path,
                (self.width, self.height),
                pixels,
                &self.counters,
            ) {
                Ok(()) => {
                    self.timestamps
                        .observe(entry.timestamp_ns, &entry.path, &self.counters);
                    return Ok(Next::Frame(FrameMeta {
                        sequence,
                        timestamp_ns: entry.timestamp_ns,
                        ..FrameMeta::default()
                    }));
                }
                Err(error) if self.skip_bad_frames => report_skipped(&error, &self.counters),
                Err(error) => return Err(error.into()),
            }
        }
        Ok(Next::EndOfStream)
    }

    pub(crate) fn rewind(&mut self) {
        self.next_index = 0;
        self.timestamps.reset();
    }
}

fn first_dimensions(
    decoder: &mut ImageFileDecoder,
    origin: &Path,
    entries: &[ImageEntry],
    options: &super::ReplayOptions,
) -> Result<(u32, u32), ReplayError> {
    let mut last_error = None;
    for entry in entries {
        match decoder.dimensions(&entry.path) {
            Ok(size) => return Ok(size),
            Err(error) if options.skip_bad_frames => {
                tracing::warn!(error = %crate::errors::chain(&error), "cannot read an image's size; trying the next");
                last_error = Some(error);
            }
            Err(error) => return Err(error),
        }
    }
    Err(last_error.unwrap_or_else(|| ReplayError::Empty {
        path: origin.to_owned(),
        expected: "readable images",
    }))
}
