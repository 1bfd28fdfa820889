//! Protobuf's wire format, both ways: the reader of the replay's `foxglove.RawImage` messages
//! and the writer of the hand-built ones (`foxglove::raw_image_bytes`), with no protobuf
//! dependency. Only what those messages use: varints, fixed32, length-delimited fields; fixed64
//! fields are skipped when read.

use super::decode::DecodeError;

/// One field's value as the wire type gives it.
pub enum ProtobufValue<'a> {
    Varint(u64),
    /// Skipped: no field read here has this wire type.
    Fixed64,
    Bytes(&'a [u8]),
    Fixed32(u32),
}

impl ProtobufValue<'_> {
    /// A `uint32` or `fixed32` field's value; `offset` names where it ended, for the error.
    pub fn as_u32(&self, offset: usize) -> Result<u32, DecodeError> {
        match *self {
            Self::Fixed32(value) => Ok(value),
            Self::Varint(value) => u32::try_from(value).map_err(|_| DecodeError::Protobuf {
                offset,
                reason: "a uint32 field holds a larger value",
            }),
            Self::Fixed64 | Self::Bytes(_) => Err(DecodeError::Protobuf {
                offset,
                reason: "a uint32 field has a 64-bit or length-delimited wire type",
            }),
        }
    }
}

/// A cursor over a message's fields.
pub struct ProtobufReader<'a> {
    bytes: &'a [u8],
    offset: usize,
}

impl<'a> ProtobufReader<'a> {
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, offset: 0 }
    }

    /// Where the cursor is: the end of the field read last.
    pub fn offset(&self) -> usize {
        self.offset
    }

    fn error(&self, reason: &'static str) -> DecodeError {
        DecodeError::Protobuf {
            offset: self.offset,
            reason,
        }
    }

    fn varint(&mut self) -> Result<u64, DecodeError> {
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

    fn take(&mut self, count: usize) -> Result<&'a [u8], DecodeError> {
        if count > self.bytes.len() - self.offset {
            return Err(self.error("field runs past the end"));
        }
        let taken = &self.bytes[self.offset..self.offset + count];
        self.offset += count;
        Ok(taken)
    }

    /// The next field's number and value; `None` at the end of the message.
    pub fn next_field(&mut self) -> Result<Option<(u64, ProtobufValue<'a>)>, DecodeError> {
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

/// A message being written into a caller's buffer, field by field in the order called.
pub struct ProtobufWriter<'a> {
    out: &'a mut Vec<u8>,
}

impl<'a> ProtobufWriter<'a> {
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        Self { out }
    }

    fn varint(&mut self, mut value: u64) {
        while value >= 0x80 {
            self.out.push((value as u8) | 0x80);
            value >>= 7;
        }
        self.out.push(value as u8);
    }

    pub fn varint_field(&mut self, field: u64, value: u64) {
        self.varint(field << 3);
        self.varint(value);
    }

    pub fn fixed32_field(&mut self, field: u64, value: u32) {
        self.varint(field << 3 | 5);
        self.out.extend_from_slice(&value.to_le_bytes());
    }

    pub fn bytes_field(&mut self, field: u64, bytes: &[u8]) {
        self.bytes_field_head(field, bytes.len());
        self.out.extend_from_slice(bytes);
    }

    /// The key and length of a length-delimited field: the caller appends exactly `len` bytes
    /// before any other field.
    pub fn bytes_field_head(&mut self, field: u64, len: usize) {
        self.varint(field << 3 | 2);
        self.varint(len as u64);
    }
}

#[cfg(test)]
mod tests {
    use super::{DecodeError, ProtobufReader, ProtobufValue, ProtobufWriter};

    #[test]
    fn what_the_writer_writes_the_reader_reads() {
        let mut out = Vec::new();
        let mut writer = ProtobufWriter::new(&mut out);
        writer.varint_field(1, 300);
        writer.fixed32_field(2, 640);
        writer.bytes_field(3, b"mono8");
        let mut reader = ProtobufReader::new(&out);
        assert!(matches!(
            reader.next_field(),
            Ok(Some((1, ProtobufValue::Varint(300))))
        ));
        let Ok(Some((2, value))) = reader.next_field() else {
            panic!("field 2")
        };
        assert_eq!(value.as_u32(reader.offset()), Ok(640));
        assert!(matches!(
            reader.next_field(),
            Ok(Some((3, ProtobufValue::Bytes(b"mono8"))))
        ));
        assert!(matches!(reader.next_field(), Ok(None)));
    }

    #[test]
    fn lies_in_lengths_and_keys_are_errors() {
        // A length-delimited field claiming 100 bytes where 1 follows.
        let mut reader = ProtobufReader::new(&[3 << 3 | 2, 100, 0]);
        assert!(matches!(
            reader.next_field(),
            Err(DecodeError::Protobuf {
                reason: "field runs past the end",
                ..
            })
        ));
        assert!(matches!(
            ProtobufReader::new(&[0, 1]).next_field(),
            Err(DecodeError::Protobuf {
                reason: "field number 0",
                ..
            })
        ));
        assert!(matches!(
            ProtobufReader::new(&[0x80; 11]).next_field(),
            Err(DecodeError::Protobuf {
                reason: "varint longer than 10 bytes",
                ..
            })
        ));
    }
}
