//! CDR (OMG Common Data Representation, the encoding of ROS 2 messages), both ways: the writer
//! of every ROS 2 message the service builds and the reader of the replay's images. Primitives
//! are aligned to their size, counted from the end of the 4-byte encapsulation header.

use super::decode::{utf8, DecodeError};
use super::split_ns;

/// Bytes of the encapsulation header (representation id and options).
pub const HEADER_BYTES: usize = 4;

/// A little-endian CDR message being written into a caller's buffer.
pub struct CdrWriter<'a> {
    out: &'a mut Vec<u8>,
}

impl<'a> CdrWriter<'a> {
    /// Clears `out` and writes the encapsulation header (plain CDR, little-endian).
    pub fn start(out: &'a mut Vec<u8>) -> Self {
        out.clear();
        out.extend_from_slice(&[0, 1, 0, 0]);
        Self { out }
    }

    fn align(&mut self, size: usize) {
        while !(self.out.len() - HEADER_BYTES).is_multiple_of(size) {
            self.out.push(0);
        }
    }

    pub fn u8(&mut self, value: u8) {
        self.out.push(value);
    }

    pub fn u32(&mut self, value: u32) {
        self.align(4);
        self.out.extend_from_slice(&value.to_le_bytes());
    }

    pub fn f64(&mut self, value: f64) {
        self.align(8);
        self.out.extend_from_slice(&value.to_le_bytes());
    }

    pub fn f64s(&mut self, values: &[f64]) {
        for &value in values {
            self.f64(value);
        }
    }

    /// A string: u32 length including the terminating NUL, the bytes, the NUL.
    pub fn string(&mut self, text: &str) {
        self.u32(text.len() as u32 + 1);
        self.out.extend_from_slice(text.as_bytes());
        self.out.push(0);
    }

    /// A `std_msgs/Header`: the stamp (seconds, nanoseconds) and the frame id.
    pub fn header(&mut self, timestamp_ns: u64, frame_id: &str) {
        let (sec, nanosec) = split_ns(timestamp_ns);
        self.u32(sec);
        self.u32(nanosec);
        self.string(frame_id);
    }

    /// Writes a placeholder u32 and returns where it is, for [`CdrWriter::patch_u32`].
    pub fn u32_placeholder(&mut self) -> usize {
        self.u32(0);
        self.out.len() - 4
    }

    pub fn patch_u32(&mut self, at: usize, value: u32) {
        self.out[at..at + 4].copy_from_slice(&value.to_le_bytes());
    }

    /// The buffer, for bytes that need no alignment (a `uint8[]`'s elements after its length).
    pub fn raw(&mut self) -> &mut Vec<u8> {
        self.out
    }
}

/// A cursor over a CDR body (little- or big-endian); alignment is relative to the end of the
/// encapsulation header.
pub struct CdrReader<'a> {
    body: &'a [u8],
    offset: usize,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Reads the encapsulation header of `payload`.
    pub fn new(payload: &'a [u8]) -> Result<Self, DecodeError> {
        let Some((header, body)) = payload.split_first_chunk::<HEADER_BYTES>() else {
            return Err(DecodeError::Truncated {
                field: "CDR encapsulation header",
                offset: 0,
                needed: HEADER_BYTES,
                available: payload.len(),
            });
        };
        // Plain CDR (00 00 / 00 01) and plain XCDR2 (00 06 / 00 07): even ids are big-endian.
        // For the types read here (at most 4-byte fields) both lay out the same.
        let little_endian = match [header[0], header[1]] {
            [0, 0 | 6] => false,
            [0, 1 | 7] => true,
            found => return Err(DecodeError::CdrRepresentation { found }),
        };
        Ok(Self {
            body,
            offset: 0,
            little_endian,
        })
    }

    /// The next `count` bytes of `field`.
    pub fn bytes(&mut self, field: &'static str, count: usize) -> Result<&'a [u8], DecodeError> {
        let available = self.body.len().saturating_sub(self.offset);
        if count > available {
            return Err(DecodeError::Truncated {
                field,
                offset: self.offset + HEADER_BYTES,
                needed: count,
                available,
            });
        }
        let bytes = &self.body[self.offset..self.offset + count];
        self.offset += count;
        Ok(bytes)
    }

    pub fn u8(&mut self, field: &'static str) -> Result<u8, DecodeError> {
        Ok(self.bytes(field, 1)?[0])
    }

    pub fn u32(&mut self, field: &'static str) -> Result<u32, DecodeError> {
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

    /// A string: u32 length including the terminating NUL, then the bytes.
    pub fn string(&mut self, field: &'static str) -> Result<&'a str, DecodeError> {
        let length = self.u32(field)? as usize;
        let bytes = self.bytes(field, length)?;
        let bytes = match bytes.split_last() {
            Some((0, text)) => text,
            Some(_) => {
                return Err(DecodeError::BadString {
                    field,
                    reason: "no terminating NUL",
                })
            }
            None => bytes,
        };
        utf8(bytes, field)
    }
}

#[cfg(test)]
mod tests {
    use super::{CdrReader, CdrWriter, DecodeError};

    #[test]
    fn what_the_writer_writes_the_reader_reads() {
        let mut out = Vec::new();
        let mut cdr = CdrWriter::start(&mut out);
        cdr.u8(7);
        cdr.u32(0xdead_beef);
        cdr.string("cam0");
        cdr.u8(1);
        cdr.u32(42);
        // 4 header bytes, u8 + 3 padding, u32, string (4 + 5), u8 + 2 padding, u32.
        assert_eq!(out.len(), 4 + 4 + 4 + 9 + 3 + 4);
        let mut reader = CdrReader::new(&out).expect("header");
        assert_eq!(reader.u8("a"), Ok(7));
        assert_eq!(reader.u32("b"), Ok(0xdead_beef));
        assert_eq!(reader.string("c"), Ok("cam0"));
        assert_eq!(reader.u8("d"), Ok(1));
        assert_eq!(reader.u32("e"), Ok(42));
        assert!(matches!(
            reader.u8("f"),
            Err(DecodeError::Truncated { field: "f", .. })
        ));
    }

    #[test]
    fn big_endian_bodies_and_unknown_representations() {
        let payload = [0, 0, 0, 0, 0, 0, 1, 2];
        assert_eq!(
            CdrReader::new(&payload).expect("header").u32("x"),
            Ok(0x0102)
        );
        assert_eq!(
            CdrReader::new(&[0, 3, 0, 0]).err(),
            Some(DecodeError::CdrRepresentation { found: [0, 3] })
        );
        let unterminated = [0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b'];
        assert!(matches!(
            CdrReader::new(&unterminated).expect("header").string("s"),
            Err(DecodeError::BadString { field: "s", .. })
        ));
    }
}
