//! Why a message's bytes could not be read: what the CDR and protobuf readers report.

/// A payload that breaks its encoding's rules.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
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
    #[error("protobuf at byte {offset}: {reason}")]
    Protobuf { offset: usize, reason: &'static str },
}

/// `bytes` as UTF-8 text of `field`.
pub fn utf8<'a>(bytes: &'a [u8], field: &'static str) -> Result<&'a str, DecodeError> {
    std::str::from_utf8(bytes).map_err(|_| DecodeError::BadString {
        field,
        reason: "not UTF-8",
    })
}
