//! Image messages inside MCAP recordings, decoded by hand from their bytes: ROS 2
//! `sensor_msgs/msg/Image` in CDR and `foxglove.RawImage` in protobuf. The decoders only borrow
//! the payload; [`ImageMessage::write_gray`] converts the pixels into the caller's frame.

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
    #[error(
        "payload ends in field `{field}` at byte {offset}: needs {needed} bytes, {available} left"
    )]
    Truncated {
        field: &'static str,
        offset: usize,
        needed: usize,
        available: usize,
    },
    #[error(
        "CDR encapsulation {found:02x?} is not plain CDR (expected 00 00, 00 01, 00 06 or 00 07)"
    )]
    CdrRepresentation { found: [u8; 2] },
    #[error("field `{field}` is not a valid string ({reason})")]
    BadString {
        field: &'static str,
        reason: &'static str,
    },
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
    #[error("protobuf at byte {offset}: {reason}")]
    Protobuf { offset: usize, reason: &'static str },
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
    let mut fields = ProtobufReader {
        bytes: payload,
        offset: 0,
    };
    let (mut seconds, mut nanos) = (0_i64, 0_i64);
    let mut frame_id = "";
    let (mut width, mut height, mut step) = (0_u32, 0_u32, 0_u32);
    let mut encoding_name = "";
    let mut data: &[u8] = &[];
    while let Some((field, value)) = fields.next_field()? {
        match (field, value) {
            (1, ProtobufValue::Bytes(timestamp)) => {
                let mut inner = ProtobufReader {
                    bytes: timestamp,
                    offset: 0,
                };
                while let Some((inner_field, inner_value)) = inner.next_field()? {
                    match (inner_field, inner_value) {
                        (1, ProtobufValue::Varint(value)) => seconds = value as i64,
                        // int32 nanos: negative values are sign-extended to 64 bits.
                        (2, ProtobufValue::Varint(value)) => nanos = value as i64,
                        _ => {}
                    }
                }
            }
            (2, value) => width = value.as_u32(fields.offset, "width")?,
            (3, value) => height = value.as_u32(fields.offset, "height")?,
            (4, ProtobufValue::Bytes(text)) => encoding_name = utf8(text, "encoding")?,
            (5, value) => step = value.as_u32(fields.offset, "step")?,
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

fn utf8<'a>(bytes: &'a [u8], field: &'static str) -> Result<&'a str, ImageMessageError> {
    std::str::from_utf8(bytes).map_err(|_| ImageMessageError::BadString {
        field,
        reason: "not UTF-8",
    })
}

/// A cursor over a CDR body; alignment is relative to the end of the encapsulation header.
struct CdrReader<'a> {
    body: &'a [u8],
    offset: usize,
    little_endian: bool,
}

const CDR_HEADER_BYTES: usize = 4;

impl<'a> CdrReader<'a> {
    fn new(payload: &'a [u8]) -> Result<Self, ImageMessageError> {
        let Some((header, body)) = payload.split_first_chunk::<CDR_HEADER_BYTES>() else {
            return Err(ImageMessageError::Truncated {
                field: "CDR encapsulation header",
                offset: 0,
                needed: CDR_HEADER_BYTES,
                available: payload.len(),
            });
        };
        // Plain CDR (00 00 / 00 01) and plain XCDR2 (00 06 / 00 07): even ids are big-endian.
        // For this message's types (at most 4-byte fields) both lay out the same.
        let little_endian = match [header[0], header[1]] {
            [0, 0 | 6] => false,
            [0, 1 | 7] => true,
            found => return Err(ImageMessageError::CdrRepresentation { found }),
        };
        Ok(Self {
            body,
            offset: 0,
            little_endian,
        })
    }

    fn bytes(&mut self, field: &'static str, count: usize) -> Result<&'a [u8], ImageMessageError> {
        let available = self.body.len().saturating_sub(self.offset);
        if count > available {
            return Err(ImageMessageError::Truncated {
                field,
                offset: self.offset + CDR_HEADER_BYTES,
                needed: count,
                available,
            });
        }
        let bytes = &self.body[self.offset..self.offset + count];
        self.offset += count;
        Ok(bytes)
    }

    fn u8(&mut self, field: &'static str) -> Result<u8, ImageMessageError> {
        Ok(self.bytes(field, 1)?[0])
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, ImageMessageError> {
        let padding = (4 - self.offset % 4) % 4;
        self.offset = (self.offset + padding).min(self.body.len());
        let bytes = self.bytes(field, 4)?;
        let bytes = [bytes[0], bytes[1], bytes[2], bytes[3]];
        Ok(if self.little_endian {
            u32::from_le_bytes(bytes)
        } else {
            u32::from_be_bytes(bytes)
        })
    }

    /// A CDR string: u32 length including the terminating NUL, then the bytes.
    fn string(&mut self, field: &'static str) -> Result<&'a str, ImageMessageError> {
        let length = self.u32(field)? as usize;
        let bytes = self.bytes(field, length)?;
        let bytes = match bytes.split_last() {
            Some((0, text)) => text,
            Some(_) => {
                return Err(ImageMessageError::BadString {
                    field,
                    reason: "no terminating NUL",
                })
            }
            None => bytes,
        };
        utf8(bytes, field)
    }
}

enum ProtobufValue<'a> {
    Varint(u64),
    Fixed64,
    Bytes(&'a [u8]),
    Fixed32(u32),
}

impl ProtobufValue<'_> {
    fn as_u32(&self, offset: usize, _field: &'static str) -> Result<u32, ImageMessageError> {
        match *self {
            Self::Fixed32(value) => Ok(value),
            Self::Varint(value) => u32::try_from(value).map_err(|_| ImageMessageError::Protobuf {
                offset,
                reason: "a uint32 field holds a larger value",
            }),
            Self::Fixed64 | Self::Bytes(_) => Err(ImageMessageError::Protobuf {
                offset,
                reason: "a uint32 field has a 64-bit or length-delimited wire type",
            }),
        }
    }
}

struct ProtobufReader<'a> {
    bytes: &'a [u8],
    offset: usize,
}

impl<'a> ProtobufReader<'a> {
    fn error(&self, reason: &'static str) -> ImageMessageError {
        ImageMessageError::Protobuf {
            offset: self.offset,
            reason,
        }
    }

    fn varint(&mut self) -> Result<u64, ImageMessageError> {
        let mut value = 0_u64;
        for shift in (0..64).step_by(7) {
            let Some(&byte) = self.bytes.get(self.offset) else {
                return Err(self.error("varint runs past the end"));
            };
            self.offset += 1;
            value |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(self.error("varint longer than 10 bytes"))
    }

    fn take(&mut self, count: usize) -> Result<&'a [u8], ImageMessageError> {
        if count > self.bytes.len() - self.offset {
            return Err(self.error("field runs past the end"));
        }
        let taken = &self.bytes[self.offset..self.offset + count];
        self.offset += count;
        Ok(taken)
    }

    fn next_field(&mut self) -> Result<Option<(u64, ProtobufValue<'a>)>, ImageMessageError> {
        if self.offset >= self.bytes.len() {
            return Ok(None);
        }
        let key = self.varint()?;
        let field = key >> 3;
        if field == 0 {
            return Err(self.error("field number 0"));
        }
        let value = match key & 7 {
            0 => ProtobufValue::Varint(self.varint()?),
            1 => {
                self.take(8)?;
                ProtobufValue::Fixed64
            }
            2 => {
                let length = usize::try_from(self.varint()?)
                    .map_err(|_| self.error("length does not fit in memory"))?;
                ProtobufValue::Bytes(self.take(length)?)
            }
            5 => {
                let bytes = self.take(4)?;
                ProtobufValue::Fixed32(u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]))
            }
            _ => return Err(self.error("unsupported wire type (groups or unknown)")),
        };
        Ok(Some((field, value)))
    }
}

/// Payload encoders: `record` writes its MCAP messages with them, and integration tests and fuzz
/// targets build payloads without a ROS or protobuf dependency.
pub mod encode {
    /// Serializes a `sensor_msgs/msg/Image` as little-endian CDR.
    #[allow(clippy::too_many_arguments)]
    #[must_use]
    pub fn ros2_image_cdr(
        timestamp_ns: u64,
        frame_id: &str,
        width: u32,
        height: u32,
        encoding: &str,
        big_endian: bool,
        step: u32,
        data: &[u8],
    ) -> Vec<u8> {
        let mut out = Vec::with_capacity(64 + data.len());
        ros2_image_cdr_head_into(
            &mut out,
            timestamp_ns,
            frame_id,
            (width, height),
            encoding,
            big_endian,
            step,
            data.len(),
        );
        out.extend_from_slice(data);
        out
    }

    /// Everything of a `sensor_msgs/msg/Image` in CDR up to its pixel bytes, into a cleared
    /// buffer: the caller appends exactly `data_len` bytes (e.g. f32 values as they are
    /// converted, with no intermediate byte buffer).
    #[allow(clippy::too_many_arguments)]
    pub fn ros2_image_cdr_head_into(
        out: &mut Vec<u8>,
        timestamp_ns: u64,
        frame_id: &str,
        (width, height): (u32, u32),
        encoding: &str,
        big_endian: bool,
        step: u32,
        data_len: usize,
    ) {
        out.clear();
        out.extend_from_slice(&[0, 1, 0, 0]);
        let push_u32 = |out: &mut Vec<u8>, value: u32| {
            while !(out.len() - 4).is_multiple_of(4) {
                out.push(0);
            }
            out.extend_from_slice(&value.to_le_bytes());
        };
        let push_string = |out: &mut Vec<u8>, text: &str| {
            push_u32(out, text.len() as u32 + 1);
            out.extend_from_slice(text.as_bytes());
            out.push(0);
        };
        push_u32(out, (timestamp_ns / 1_000_000_000) as u32);
        push_u32(out, (timestamp_ns % 1_000_000_000) as u32);
        push_string(out, frame_id);
        push_u32(out, height);
        push_u32(out, width);
        push_string(out, encoding);
        out.push(u8::from(big_endian));
        push_u32(out, step);
        push_u32(out, data_len as u32);
    }

    /// Serializes a `foxglove.RawImage` in protobuf (width, height and step as fixed32, as
    /// the schema declares them).
    #[must_use]
    pub fn foxglove_raw_image(
        timestamp_ns: u64,
        frame_id: &str,
        width: u32,
        height: u32,
        encoding: &str,
        step: u32,
        data: &[u8],
    ) -> Vec<u8> {
        fn varint(out: &mut Vec<u8>, mut value: u64) {
            while value >= 0x80 {
                out.push((value as u8) | 0x80);
                value >>= 7;
            }
            out.push(value as u8);
        }
        fn bytes_field(out: &mut Vec<u8>, field: u64, bytes: &[u8]) {
            varint(out, field << 3 | 2);
            varint(out, bytes.len() as u64);
            out.extend_from_slice(bytes);
        }
        fn fixed32_field(out: &mut Vec<u8>, field: u64, value: u32) {
            varint(out, field << 3 | 5);
            out.extend_from_slice(&value.to_le_bytes());
        }
        let mut timestamp = Vec::new();
        varint(&mut timestamp, 1 << 3);
        varint(&mut timestamp, timestamp_ns / 1_000_000_000);
        varint(&mut timestamp, 2 << 3);
        varint(&mut timestamp, timestamp_ns % 1_000_000_000);
        let mut out = Vec::with_capacity(data.len() + 64);
        // Data last, so that a payload cut anywhere is missing pixels (tests rely on it).
        bytes_field(&mut out, 7, frame_id.as_bytes());
        bytes_field(&mut out, 1, &timestamp);
        fixed32_field(&mut out, 2, width);
        fixed32_field(&mut out, 3, height);
        bytes_field(&mut out, 4, encoding.as_bytes());
        fixed32_field(&mut out, 5, step);
        bytes_field(&mut out, 6, data);
        out
    }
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
        let payload = encode::ros2_image_cdr(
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
        let payload = encode::foxglove_raw_image(42, "left", 2, 2, "16UC1", 4, &data);
        let message = decode_foxglove_raw_image(&payload).unwrap();
        assert_eq!(message.timestamp_ns, 42);
        assert_eq!(message.encoding, PixelEncoding::Mono16);
        let mut gray = vec![0; 4];
        message.write_gray(&mut gray, 8).unwrap();
        assert_eq!(gray, [0x12, 0xff, 0x00, 0x80]);
    }

    #[test]
    fn sizes_that_disagree_are_rejected() {
        let payload = encode::ros2_image_cdr(0, "", 4, 4, "mono8", false, 4, &[0; 15]);
        assert!(matches!(
            decode_ros2_image(&payload),
            Err(ImageMessageError::DataSize {
                expected: 16,
                found: 15,
                ..
            })
        ));
        let payload = encode::ros2_image_cdr(0, "", 4, 4, "rgb8", false, 4, &[0; 16]);
        assert!(matches!(
            decode_ros2_image(&payload),
            Err(ImageMessageError::StepTooSmall { .. })
        ));
        let payload = encode::foxglove_raw_image(0, "", 4, 4, "yuv422", 8, &[0; 32]);
        assert!(matches!(
            decode_foxglove_raw_image(&payload),
            Err(ImageMessageError::UnsupportedEncoding { .. })
        ));
    }

    #[test]
    fn truncated_payloads_are_errors_at_every_length() {
        let payload = encode::ros2_image_cdr(7, "frame", 3, 2, "bgr8", false, 9, &[9; 18]);
        for length in 0..payload.len() {
            assert!(
                decode_ros2_image(&payload[..length]).is_err(),
                "length {length}"
            );
        }
        let payload = encode::foxglove_raw_image(7, "frame", 3, 2, "rgb8", 9, &[9; 18]);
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
        let payload = encode::ros2_image_cdr(0, "", 1, 1, "bgr8", false, 3, &[0, 0, 255]);
        let mut gray = [0];
        decode_ros2_image(&payload)
            .unwrap()
            .write_gray(&mut gray, 8)
            .unwrap();
        assert_eq!(gray[0], luma(255, 0, 0));
    }
}
