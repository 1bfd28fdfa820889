//! Image messages inside MCAP recordings, decoded by hand from their bytes: ROS 2
//! `sensor_msgs/msg/Image` in CDR and `foxglove.RawImage` in protobuf. The decoders only borrow
//! the payload; [`ImageMessage::write_gray`] converts the pixels into the caller's frame. The
//! wire formats themselves are `interop::cdr` and `interop::protobuf`; the encoders of these
//! messages are `interop::ros2::image` and `interop::foxglove::raw_image_bytes`.

use crate::interop::cdr::CdrReader;
use crate::interop::decode::{utf8, DecodeError};
use crate::interop::protobuf::{ProtobufReader, ProtobufValue};

/// The most pixels a message may claim before anything is sized from it (a 16k x 16k image).
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;

/// Pixel encodings the replay reads (ROS `sensor_msgs/image_encodings` names).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelEncoding {
    /// `mono8` or `8UC1`.
    Mono8,
    /// `mono16` or `16UC1`.
    Mono16,
    Rgb8,
    Bgr8,
    Rgba8,
    Bgra8,
}

impl PixelEncoding {
    #[must_use]
    pub fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "mono8" | "8UC1" => Self::Mono8,
            "mono16" | "16UC1" => Self::Mono16,
            "rgb8" => Self::Rgb8,
            "bgr8" => Self::Bgr8,
            "rgba8" => Self::Rgba8,
            "bgra8" => Self::Bgra8,
            _ => return None,
        })
    }

    #[must_use]
    pub fn bytes_per_pixel(self) -> u32 {
        match self {
            Self::Mono8 => 1,
            Self::Mono16 => 2,
            Self::Rgb8 | Self::Bgr8 => 3,
            Self::Rgba8 | Self::Bgra8 => 4,
        }
    }

    #[must_use]
    pub fn is_color(self) -> bool {
        !matches!(self, Self::Mono8 | Self::Mono16)
    }
}

/// One decoded image message; `data` borrows the payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageMessage<'a> {
    /// The message's own stamp (header stamp or `RawImage` timestamp).
    pub timestamp_ns: u64,
    pub frame_id: &'a str,
    pub width: u32,
    pub height: u32,
    pub encoding: PixelEncoding,
    /// Byte order of 16-bit samples.
    pub big_endian: bool,
    /// Bytes from one row to the next (at least `width * bytes_per_pixel`).
    pub step: u32,
    pub data: &'a [u8],
}

/// Why an image message's payload could not be decoded.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ImageMessageError {
    /// The CDR or protobuf bytes break their encoding's rules.
    #[error(transparent)]
    Decode(#[from] DecodeError),
    #[error(
        "encoding `{encoding}` is not supported (expected mono8, mono16, 8UC1, 16UC1, rgb8, bgr8, \
         rgba8 or bgra8)"
    )]
    UnsupportedEncoding { encoding: String },
    #[error("step {step} is less than width {width} x {bytes_per_pixel} bytes per pixel")]
    StepTooSmall {
        step: u32,
        width: u32,
        bytes_per_pixel: u32,
    },
    #[error("data holds {found} bytes, expected step {step} x height {height} = {expected} (width {width})")]
    DataSize {
        width: u32,
        height: u32,
        step: u32,
        expected: u64,
        found: usize,
    },
    #[error("{width}x{height} exceeds the {max_pixels} pixels a frame may have")]
    TooLarge {
        width: u32,
        height: u32,
        max_pixels: u64,
    },
    #[error("gray frame holds {found} bytes, the image needs {expected}")]
    OutputSize { expected: usize, found: usize },
    #[error("{width}x{height} image is empty")]
    EmptyImage { width: u32, height: u32 },
    #[error("timestamp {seconds} s {nanos} ns is negative or out of range")]
    BadTimestamp { seconds: i64, nanos: i64 },
}

/// Decodes a CDR-serialized ROS 2 `sensor_msgs/msg/Image` (with its 4-byte encapsulation
/// header; little- or big-endian).
pub fn decode_ros2_image(payload: &[u8]) -> Result<ImageMessage<'_>, ImageMessageError> {
    let mut cdr = CdrReader::new(payload)?;
    let seconds = cdr.u32("header.stamp.sec")? as i32;
    let nanos = cdr.u32("header.stamp.nanosec")?;
    let frame_id = cdr.string("header.frame_id")?;
    let height = cdr.u32("height")?;
    let width = cdr.u32("width")?;
    let encoding_name = cdr.string("encoding")?;
    let big_endian = cdr.u8("is_bigendian")? != 0;
    let step = cdr.u32("step")?;
    let data_len = cdr.u32("data.length")? as usize;
    let data = cdr.bytes("data", data_len)?;
    let message = ImageMessage {
        timestamp_ns: timestamp_ns(i64::from(seconds), i64::from(nanos))?,
        frame_id,
        width,
        height,
        encoding: parse_encoding(encoding_name)?,
        big_endian,
        step,
        data,
    };
    message.validate()?;
    Ok(message)
}

/// Decodes a protobuf-serialized `foxglove.RawImage`.
pub fn decode_foxglove_raw_image(payload: &[u8]) -> Result<ImageMessage<'_>, ImageMessageError> {
    let mut fields = ProtobufReader::new(payload);
    let (mut seconds, mut nanos) = (0_i64, 0_i64);
    let mut frame_id = "";
    let (mut width, mut height, mut step) = (0_u32, 0_u32, 0_u32);
    let mut encoding_name = "";
    let mut data: &[u8] = &[];
    while let Some((field, value)) = fields.next_field()? {
        match (field, value) {
            (1, ProtobufValue::Bytes(timestamp)) => {
                let mut inner = ProtobufReader::new(timestamp);
                while let Some((inner_field, inner_value)) = inner.next_field()? {
                    match (inner_field, inner_value) {
                        (1, ProtobufValue::Varint(value)) => seconds = value as i64,
                        // int32 nanos: negative values are sign-extended to 64 bits.
                        (2, ProtobufValue::Varint(value)) => nanos = value as i64,
                        _ => {}
                    }
                }
            }
            (2, value) => width = value.as_u32(fields.offset())?,
            (3, value) => height = value.as_u32(fields.offset())?,
            (4, ProtobufValue::Bytes(text)) => encoding_name = utf8(text, "encoding")?,
            (5, value) => step = value.as_u32(fields.offset())?,
            (6, ProtobufValue::Bytes(bytes)) => data = bytes,
            (7, ProtobufValue::Bytes(text)) => frame_id = utf8(text, "frame_id")?,
            _ => {}
        }
    }
    let message = ImageMessage {
        timestamp_ns: timestamp_ns(seconds, nanos)?,
        frame_id,
        width,
        height,
        encoding: parse_encoding(encoding_name)?,
        big_endian: false,
        step,
        data,
    };
    message.validate()?;
    Ok(message)
}

impl ImageMessage<'_> {
    /// Checks the sizes against each other, so that [`Self::write_gray`] cannot read out of
    /// bounds.
    pub fn validate(&self) -> Result<(), ImageMessageError> {
        let (width, height) = (self.width, self.height);
        if width == 0 || height == 0 {
            return Err(ImageMessageError::EmptyImage { width, height });
        }
        if u64::from(width) * u64::from(height) > MAX_IMAGE_PIXELS {
            return Err(ImageMessageError::TooLarge {
                width,
                height,
                max_pixels: MAX_IMAGE_PIXELS,
            });
        }
        let bytes_per_pixel = self.encoding.bytes_per_pixel();
        if u64::from(self.step) < u64::from(width) * u64::from(bytes_per_pixel) {
            return Err(ImageMessageError::StepTooSmall {
                step: self.step,
                width,
                bytes_per_pixel,
            });
        }
        let expected = u64::from(self.step) * u64::from(height);
        if self.data.len() as u64 != expected {
            return Err(ImageMessageError::DataSize {
                width,
                height,
                step: self.step,
                expected,
                found: self.data.len(),
            });
        }
        Ok(())
    }

    /// Writes the image as 8-bit gray into `gray` (`width * height` bytes, stride = width).
    /// 16-bit samples are shifted right by `sixteen_bit_shift` (8 for full-range data, 4 for
    /// 12-bit data) and saturated; color is weighted by BT.601 luma.
    pub fn write_gray(
        &self,
        gray: &mut [u8],
        sixteen_bit_shift: u32,
    ) -> Result<(), ImageMessageError> {
        self.validate()?;
        let width = self.width as usize;
        let expected = width * self.height as usize;
        if gray.len() != expected {
            return Err(ImageMessageError::OutputSize {
                expected,
                found: gray.len(),
            });
        }
        let bytes_per_pixel = self.encoding.bytes_per_pixel() as usize;
        let rows = self.data.chunks_exact(self.step as usize);
        for (source_row, gray_row) in rows.zip(gray.chunks_exact_mut(width)) {
            let source_row = &source_row[..width * bytes_per_pixel];
            match self.encoding {
                PixelEncoding::Mono8 => gray_row.copy_from_slice(source_row),
                PixelEncoding::Mono16 => {
                    for (out, sample) in gray_row.iter_mut().zip(source_row.chunks_exact(2)) {
                        let bytes = [sample[0], sample[1]];
                        let value = if self.big_endian {
                            u16::from_be_bytes(bytes)
                        } else {
                            u16::from_le_bytes(bytes)
                        };
                        *out = scale_sixteen_bit(value, sixteen_bit_shift);
                    }
                }
                PixelEncoding::Rgb8 | PixelEncoding::Rgba8 => {
                    for (out, pixel) in gray_row
                        .iter_mut()
                        .zip(source_row.chunks_exact(bytes_per_pixel))
                    {
                        *out = luma(pixel[0], pixel[1], pixel[2]);
                    }
                }
                PixelEncoding::Bgr8 | PixelEncoding::Bgra8 => {
                    for (out, pixel) in gray_row
                        .iter_mut()
                        .zip(source_row.chunks_exact(bytes_per_pixel))
                    {
                        *out = luma(pixel[2], pixel[1], pixel[0]);
                    }
                }
            }
        }
        Ok(())
    }
}

/// BT.601 luma in fixed point (weights sum to 256).
#[must_use]
pub fn luma(red: u8, green: u8, blue: u8) -> u8 {
    ((77 * u32::from(red) + 150 * u32::from(green) + 29 * u32::from(blue) + 128) >> 8) as u8
}

/// A 16-bit sample as 8 bits: shifted by `shift` (16 minus 8 for full range), saturated for
/// data of fewer bits whose samples exceed their nominal range.
#[must_use]
pub fn scale_sixteen_bit(value: u16, shift: u32) -> u8 {
    (u32::from(value) >> shift).min(255) as u8
}

fn parse_encoding(name: &str) -> Result<PixelEncoding, ImageMessageError> {
    PixelEncoding::parse(name).ok_or_else(|| ImageMessageError::UnsupportedEncoding {
        encoding: name.chars().take(64).collect(),
    })
}

fn timestamp_ns(seconds: i64, nanos: i64) -> Result<u64, ImageMessageError> {
    let total = i128::from(seconds) * 1_000_000_000 + i128::from(nanos);
    if seconds < 0 || !(0..1_000_000_000).contains(&nanos) {
        return Err(ImageMessageError::BadTimestamp { seconds, nanos });
    }
    u64::try_from(total).map_err(|_| ImageMessageError::BadTimestamp { seconds, nanos })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn pixels(count: usize) -> Vec<u8> {
        (0..count).map(|index| (index * 7 % 251) as u8).collect()
    }

    #[test]
    fn cdr_round_trip_with_padded_stride() {
        let (width, height, step) = (5_u32, 3_u32, 8_u32);
        let data = pixels((step * height) as usize);
        let payload = crate::interop::ros2::image(
            1_700_000_000_123_456_789,
            "cam0",
            width,
            height,
            "mono8",
            false,
            step,
            &data,
        );
        let message = decode_ros2_image(&payload).unwrap();
        assert_eq!(message.timestamp_ns, 1_700_000_000_123_456_789);
        assert_eq!(message.frame_id, "cam0");
        assert_eq!(
            (message.width, message.height, message.step),
            (width, height, step)
        );
        let mut gray = vec![0; 15];
        message.write_gray(&mut gray, 8).unwrap();
        for row in 0..3 {
            assert_eq!(&gray[row * 5..row * 5 + 5], &data[row * 8..row * 8 + 5]);
        }
    }

    #[test]
    fn protobuf_round_trip_mono16() {
        let data: Vec<u8> = [0x1234_u16, 0xff00, 0x00ff, 0x8000]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let payload =
            crate::interop::foxglove::raw_image_bytes(42, "left", 2, 2, "16UC1", 4, &data);
        let message = decode_foxglove_raw_image(&payload).unwrap();
        assert_eq!(message.timestamp_ns, 42);
        assert_eq!(message.encoding, PixelEncoding::Mono16);
        let mut gray = vec![0; 4];
        message.write_gray(&mut gray, 8).unwrap();
        assert_eq!(gray, [0x12, 0xff, 0x00, 0x80]);
    }

    #[test]
    fn sizes_that_disagree_are_rejected() {
        let payload = crate::interop::ros2::image(0, "", 4, 4, "mono8", false, 4, &[0; 15]);
        assert!(matches!(
            decode_ros2_image(&payload),
            Err(ImageMessageError::DataSize {
                expected: 16,
                found: 15,
                ..
            })
        ));
        let payload = crate::interop::ros2::image(0, "", 4, 4, "rgb8", false, 4, &[0; 16]);
        assert!(matches!(
            decode_ros2_image(&payload),
            Err(ImageMessageError::StepTooSmall { .. })
        ));
        let payload = crate::interop::foxglove::raw_image_bytes(0, "", 4, 4, "yuv422", 8, &[0; 32]);
        assert!(matches!(
            decode_foxglove_raw_image(&payload),
            Err(ImageMessageError::UnsupportedEncoding { .. })
        ));
    }

    #[test]
    fn truncated_payloads_are_errors_at_every_length() {
        let payload = crate::interop::ros2::image(7, "frame", 3, 2, "bgr8", false, 9, &[9; 18]);
        for length in 0..payload.len() {
            assert!(
                decode_ros2_image(&payload[..length]).is_err(),
                "length {length}"
            );
        }
        let payload =
            crate::interop::foxglove::raw_image_bytes(7, "frame", 3, 2, "rgb8", 9, &[9; 18]);
        for length in 0..payload.len() {
            assert!(
                decode_foxglove_raw_image(&payload[..length]).is_err(),
                "length {length}"
            );
        }
    }

    #[test]
    fn color_becomes_luma() {
        assert_eq!(luma(255, 255, 255), 255);
        assert_eq!(luma(0, 0, 0), 0);
        let payload = crate::interop::ros2::image(0, "", 1, 1, "bgr8", false, 3, &[0, 0, 255]);
        let mut gray = [0];
        decode_ros2_image(&payload)
            .unwrap()
            .write_gray(&mut gray, 8)
            .unwrap();
        assert_eq!(gray[0], luma(255, 0, 0));
    }

    /// What the interop profiles write (record, the bridge), the replay reads back.
    #[test]
    fn depth_images_decode_to_the_values_in_both_profiles() {
        use crate::interop::Profile;
        type Decoder = fn(&[u8]) -> Result<ImageMessage<'_>, ImageMessageError>;

        let depth = [0.5f32, 1.25, f32::NAN, 7.0, 2.0, 3.5];
        let expected: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
        for (profile, decode) in [
            (Profile::Foxglove, decode_foxglove_raw_image as Decoder),
            (Profile::Ros2, decode_ros2_image as Decoder),
        ] {
            let payload = profile.depth_image("cam0", 1_500_000_000, (3, 2), &depth);
            // The replay reads gray images only: the header is checked, the encoding refused.
            let error = decode(&payload).expect_err("32FC1 is not a replay encoding");
            assert!(error.to_string().contains("32FC1"), "{profile:?}: {error}");
            assert!(payload.ends_with(&expected), "{profile:?}");
            let image = profile.image(
                "cam0",
                1_500_000_000,
                (3, 2),
                "mono8",
                3,
                &[1, 2, 3, 4, 5, 6],
            );
            let message = decode(&image).expect("a mono8 image");
            assert_eq!((message.width, message.height, message.step), (3, 2, 3));
            assert_eq!(message.timestamp_ns, 1_500_000_000);
            assert_eq!(message.frame_id, "cam0");
            assert_eq!(message.data, &[1, 2, 3, 4, 5, 6]);
        }
    }
}
