//! Compressed images for links that cannot carry raw pixels (a headset's wireless link): JPEG
//! for gray frames and colour-mapped depth, and depth as a 16-bit PNG of millimetres, lossless at
//! 1 mm from 1 mm to 65.535 m (0 = no depth), alone or in ROS's `compressedDepth` layout
//! (compressed_depth_image_transport: a 12-byte header, then the PNG; format
//! `16UC1; compressedDepth png`). What `bridge` and `gateway` send by default.

use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};

use super::foxglove::EncodeError;

/// The `format` of a JPEG in `foxglove.CompressedImage` and `sensor_msgs/CompressedImage`.
pub const JPEG_FORMAT: &str = "jpeg";
/// The `format` of a PNG in `foxglove.CompressedImage`.
pub const PNG_FORMAT: &str = "png";
/// The `format` of depth in ROS's compressedDepth layout, 16-bit millimetres.
pub const COMPRESSED_DEPTH_FORMAT: &str = "16UC1; compressedDepth png";
/// Bytes before the PNG in the compressedDepth layout: `int32 format` (0: the only one ROS
/// defines) and two `float32` quantisation parameters, unused for 16-bit depth (0).
pub const COMPRESSED_DEPTH_HEADER: usize = 12;

/// JPEG quality the bridge and the gateway use unless told otherwise.
pub const DEFAULT_JPEG_QUALITY: u8 = 80;

/// A depth value in millimetres as a 16-bit PNG stores it: 0 for no depth (not finite, not
/// positive, or beyond 65.535 m, as compressedDepth drops depth beyond its range).
#[must_use]
pub fn depth_mm(depth: f32) -> u16 {
    if !(depth.is_finite() && depth > 0.0) {
        return 0;
    }
    let mm = (depth * 1000.0).round();
    if mm > f32::from(u16::MAX) {
        0
    } else {
        // In 0..=65535 by the checks above.
        mm as u16
    }
}

/// The colour layout of an image to JPEG.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pixels {
    Mono8,
    Rgb8,
}

impl Pixels {
    fn bytes(self) -> usize {
        match self {
            Self::Mono8 => 1,
            Self::Rgb8 => 3,
        }
    }
}

/// Encodes images, keeping its scratch buffers from one call to the next.
#[derive(Debug, Default)]
pub struct Compressor {
    rows: Vec<u8>,
    millimetres: Vec<u8>,
}

impl Compressor {
    /// `pixels` (rows `step` bytes apart) as a JPEG of `quality` (1..=100) into `out` (cleared).
    pub fn jpeg(
        &mut self,
        out: &mut Vec<u8>,
        size: (u32, u32),
        layout: Pixels,
        step: u32,
        pixels: &[u8],
        quality: u8,
    ) -> Result<(), EncodeError> {
        out.clear();
        self.jpeg_into(out, size, layout, step, pixels, quality)
    }

    /// [`Self::jpeg`], appended to `out`.
    pub fn jpeg_into(
        &mut self,
        out: &mut Vec<u8>,
        (width, height): (u32, u32),
        layout: Pixels,
        step: u32,
        pixels: &[u8],
        quality: u8,
    ) -> Result<(), EncodeError> {
        let packed = self.packed(width, height, layout, step, pixels)?;
        let colour = match layout {
            Pixels::Mono8 => ExtendedColorType::L8,
            Pixels::Rgb8 => ExtendedColorType::Rgb8,
        };
        JpegEncoder::new_with_quality(&mut *out, quality.clamp(1, 100))
            .write_image(packed, width, height, colour)
            .map_err(|e| EncodeError::new(format!("JPEG: {e}")))
    }

    /// A depth map of `width` x `height` as a 16-bit gray PNG of millimetres ([`depth_mm`]),
    /// appended to `out`.
    pub fn depth_png_into(
        &mut self,
        out: &mut Vec<u8>,
        (width, height): (u32, u32),
        depth: &[f32],
    ) -> Result<(), EncodeError> {
        let count = pixel_count(width, height)?;
        if depth.len() != count {
            return Err(EncodeError::new(format!(
                "a {width}x{height} depth map needs {count} values, got {}",
                depth.len()
            )));
        }
        self.millimetres.clear();
        self.millimetres
            .extend(depth.iter().flat_map(|&d| depth_mm(d).to_ne_bytes()));
        PngEncoder::new_with_quality(&mut *out, CompressionType::Fast, FilterType::Paeth)
            .write_image(&self.millimetres, width, height, ExtendedColorType::L16)
            .map_err(|e| EncodeError::new(format!("PNG: {e}")))
    }

    /// [`Self::depth_png_into`] into a cleared `out`.
    pub fn depth_png(
        &mut self,
        out: &mut Vec<u8>,
        size: (u32, u32),
        depth: &[f32],
    ) -> Result<(), EncodeError> {
        out.clear();
        self.depth_png_into(out, size, depth)
    }

    /// The depth in ROS's compressedDepth layout ([`COMPRESSED_DEPTH_FORMAT`]) into a cleared
    /// `out`.
    pub fn compressed_depth(
        &mut self,
        out: &mut Vec<u8>,
        size: (u32, u32),
        depth: &[f32],
    ) -> Result<(), EncodeError> {
        out.clear();
        self.compressed_depth_into(out, size, depth)
    }

    /// [`Self::compressed_depth`], appended to `out`.
    pub fn compressed_depth_into(
        &mut self,
        out: &mut Vec<u8>,
        size: (u32, u32),
        depth: &[f32],
    ) -> Result<(), EncodeError> {
        out.extend_from_slice(&0_i32.to_le_bytes());
        out.extend_from_slice(&0_f32.to_le_bytes());
        out.extend_from_slice(&0_f32.to_le_bytes());
        self.depth_png_into(out, size, depth)
    }

    /// The pixels without row padding: `pixels` itself when rows are packed.
    fn packed<'a>(
        &'a mut self,
        width: u32,
        height: u32,
        layout: Pixels,
        step: u32,
        pixels: &'a [u8],
    ) -> Result<&'a [u8], EncodeError> {
        let row = pixel_count(width, 1)? * layout.bytes();
        let rows = pixel_count(height, 1)?;
        let step = step as usize;
        if step < row {
            return Err(EncodeError::new(format!(
                "rows of {step} bytes cannot hold {width} pixels of {} bytes",
                layout.bytes()
            )));
        }
        let needed = if rows == 0 {
            0
        } else {
            step * (rows - 1) + row
        };
        if pixels.len() < needed {
            return Err(EncodeError::new(format!(
                "a {width}x{height} image with rows of {step} bytes needs {needed} bytes, got {}",
                pixels.len()
            )));
        }
        if step == row {
            return Ok(&pixels[..row * rows]);
        }
        self.rows.clear();
        for r in 0..rows {
            self.rows
                .extend_from_slice(&pixels[r * step..r * step + row]);
        }
        Ok(&self.rows)
    }
}

fn pixel_count(width: u32, height: u32) -> Result<usize, EncodeError> {
    usize::try_from(u64::from(width) * u64::from(height))
        .map_err(|_| EncodeError::new(format!("a {width}x{height} image is too large")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::ImageDecoder;

    fn decode_png16(png: &[u8]) -> (u32, u32, Vec<u16>) {
        let decoder = image::codecs::png::PngDecoder::new(std::io::Cursor::new(png)).expect("png");
        let (width, height) = decoder.dimensions();
        assert_eq!(decoder.color_type(), image::ColorType::L16);
        let mut bytes = vec![0; decoder.total_bytes() as usize];
        decoder.read_image(&mut bytes).expect("decode");
        let values = bytes
            .chunks_exact(2)
            .map(|b| u16::from_ne_bytes([b[0], b[1]]))
            .collect();
        (width, height, values)
    }

    #[test]
    fn millimetres_round_and_out_of_range_is_no_depth() {
        assert_eq!(depth_mm(1.2344), 1234);
        assert_eq!(depth_mm(1.2346), 1235);
        assert_eq!(depth_mm(65.535), 65535);
        assert_eq!(depth_mm(65.6), 0);
        assert_eq!(depth_mm(0.0), 0);
        assert_eq!(depth_mm(-1.0), 0);
        assert_eq!(depth_mm(f32::NAN), 0);
        assert_eq!(depth_mm(f32::INFINITY), 0);
    }

    #[test]
    fn depth_png_decodes_to_the_millimetres() {
        let depth: Vec<f32> = (0..12).map(|i| 0.5 + i as f32 * 0.25).collect();
        let mut out = Vec::new();
        Compressor::default()
            .depth_png(&mut out, (4, 3), &depth)
            .expect("encode");
        let (width, height, values) = decode_png16(&out);
        assert_eq!((width, height), (4, 3));
        let expected: Vec<u16> = depth.iter().map(|&d| depth_mm(d)).collect();
        assert_eq!(values, expected);
    }

    #[test]
    fn compressed_depth_has_ros_header_then_the_png() {
        let depth = [1.0_f32, 2.0, f32::NAN, 100.0];
        let mut out = Vec::new();
        Compressor::default()
            .compressed_depth(&mut out, (2, 2), &depth)
            .expect("encode");
        assert_eq!(
            &out[..COMPRESSED_DEPTH_HEADER],
            &[0; COMPRESSED_DEPTH_HEADER]
        );
        let (_, _, values) = decode_png16(&out[COMPRESSED_DEPTH_HEADER..]);
        assert_eq!(values, [1000, 2000, 0, 0]);
    }

    #[test]
    fn a_depth_map_of_the_wrong_size_is_refused() {
        let error = Compressor::default()
            .depth_png(&mut Vec::new(), (4, 4), &[1.0; 15])
            .expect_err("refused");
        assert!(
            error.to_string().contains("needs 16 values, got 15"),
            "{error}"
        );
    }

    #[test]
    fn jpeg_of_padded_rows_matches_the_packed_image() {
        let (width, height) = (16_u32, 8_u32);
        let packed: Vec<u8> = (0..width * height).map(|i| (i * 7 % 251) as u8).collect();
        let mut padded = Vec::new();
        for row in packed.chunks(width as usize) {
            padded.extend_from_slice(row);
            padded.extend_from_slice(&[0xAA; 4]);
        }
        let mut compressor = Compressor::default();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        compressor
            .jpeg(&mut a, (width, height), Pixels::Mono8, width, &packed, 80)
            .expect("packed");
        compressor
            .jpeg(
                &mut b,
                (width, height),
                Pixels::Mono8,
                width + 4,
                &padded,
                80,
            )
            .expect("padded");
        assert_eq!(a, b);
        assert_eq!(&a[..2], &[0xFF, 0xD8], "a JPEG starts with SOI");
        let decoded = image::load_from_memory(&a).expect("decodes");
        assert_eq!((decoded.width(), decoded.height()), (width, height));
    }

    #[test]
    fn jpeg_of_too_few_bytes_is_refused() {
        let error = Compressor::default()
            .jpeg(&mut Vec::new(), (16, 8), Pixels::Rgb8, 48, &[0; 100], 80)
            .expect_err("refused");
        assert!(
            error.to_string().contains("needs 384 bytes, got 100"),
            "{error}"
        );
    }
}
