//! NumPy `.npy` files of little-endian `f32` arrays (`'<f4'`, C order): depth maps `[H, W]` and
//! three-channel maps `[H, W, 3]`, the interchange format of the dataset and the evaluation.
//!
//! The readers trust nothing in a file: the header size and the element count are capped and the
//! data length is checked against the file before anything is allocated for the data.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// A header longer than this is refused before it is read (real `.npy` headers are ~128 bytes).
pub const MAX_HEADER_BYTES: usize = 64 * 1024;
/// At most this many elements (1 GiB of `f32`) are read: far above any camera image.
pub const MAX_ELEMENTS: usize = 1 << 28;
/// Headers are padded so that the data starts on this alignment, as NumPy writes them.
const ALIGNMENT: usize = 64;

/// Why a `.npy` file could not be written or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NpyError {
    #[error("{path}: cannot read")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a .npy file: magic is {found:02x?}, expected 93 'NUMPY'")]
    BadMagic { path: PathBuf, found: Vec<u8> },
    #[error("{path}: .npy version {major}.{minor}, expected 1.0, 2.0 or 3.0")]
    UnsupportedVersion { path: PathBuf, major: u8, minor: u8 },
    #[error("{path}: header of {found} bytes, expected at most {max}")]
    HeaderTooLarge {
        path: PathBuf,
        found: usize,
        max: usize,
    },
    #[error("{path}: header field `{field}`: expected {expected}, found {found}")]
    BadHeader {
        path: PathBuf,
        field: &'static str,
        expected: &'static str,
        found: String,
    },
    #[error("{path}: shape {found:?} has too many elements (expected at most {max})")]
    TooManyElements {
        path: PathBuf,
        found: Vec<usize>,
        max: usize,
    },
    #[error("{path}: shape {found:?}, expected {expected}")]
    WrongShape {
        path: PathBuf,
        expected: &'static str,
        found: Vec<usize>,
    },
    #[error("{path}: data holds {found} bytes, expected {expected} for shape {shape:?}")]
    DataLength {
        path: PathBuf,
        expected: u64,
        found: u64,
        shape: Vec<usize>,
    },
    #[error("{path}: {len} values do not fill shape {shape:?}")]
    ValueCount {
        path: PathBuf,
        len: usize,
        shape: Vec<usize>,
    },
}

/// A 2-D `f32` array `[height, width]`, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Array2 {
    pub height: usize,
    pub width: usize,
    pub data: Vec<f32>,
}

/// A 3-D `f32` array `[height, width, 3]`, row-major, channels last.
#[derive(Clone, Debug, PartialEq)]
pub struct Array3 {
    pub height: usize,
    pub width: usize,
    pub data: Vec<f32>,
}

/// Writes `data` as a `[height, width]` `'<f4'` array.
pub fn write_f32_hw(
    path: &Path,
    height: usize,
    width: usize,
    data: &[f32],
) -> Result<(), NpyError> {
    write_f32(path, &[height, width], data)
}

/// Writes `data` as a `[height, width, 3]` `'<f4'` array.
pub fn write_f32_hw3(
    path: &Path,
    height: usize,
    width: usize,
    data: &[f32],
) -> Result<(), NpyError> {
    write_f32(path, &[height, width, 3], data)
}

/// Reads a `[height, width]` `'<f4'` array.
pub fn read_f32_hw(path: &Path) -> Result<Array2, NpyError> {
    let (shape, data) = read_f32(path)?;
    match shape[..] {
        [height, width] => Ok(Array2 {
            height,
            width,
            data,
        }),
        _ => Err(NpyError::WrongShape {
            path: path.to_owned(),
            expected: "(height, width)",
            found: shape,
        }),
    }
}

/// Reads a `[height, width, 3]` `'<f4'` array.
pub fn read_f32_hw3(path: &Path) -> Result<Array3, NpyError> {
    let (shape, data) = read_f32(path)?;
    match shape[..] {
        [height, width, 3] => Ok(Array3 {
            height,
            width,
            data,
        }),
        _ => Err(NpyError::WrongShape {
            path: path.to_owned(),
            expected: "(height, width, 3)",
            found: shape,
        }),
    }
}

/// Encodes a C-order `'<f4'` array of any shape into `.npy` bytes (version 1.0, or 2.0 when the
/// header does not fit 1.0's 16-bit length).
pub fn encode_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let shape_text = match shape {
        [single] => format!("({single},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_text}, }}");
    let version_2 = header.len() + 11 > usize::from(u16::MAX);
    let preamble = if version_2 { 12 } else { 10 };
    // Pad with spaces and end with a newline so that the data starts aligned.
    let padded = (preamble + header.len() + 1).div_ceil(ALIGNMENT) * ALIGNMENT;
    header.extend(std::iter::repeat_n(
        ' ',
        padded - preamble - header.len() - 1,
    ));
    header.push('\n');
    let mut bytes = Vec::with_capacity(padded + data.len() * 4);
    bytes.extend_from_slice(MAGIC);
    if version_2 {
        bytes.extend_from_slice(&[2, 0]);
        bytes.extend_from_slice(&(header.len() as u32).to_le_bytes());
    } else {
        bytes.extend_from_slice(&[1, 0]);
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    }
    bytes.extend_from_slice(header.as_bytes());
    for value in data {
        bytes.extend_from_slice(&value.to_le_bytes());
    }
    bytes
}

/// Writes an array of any shape (C order).
pub fn write_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<(), NpyError> {
    if shape.iter().product::<usize>() != data.len() {
        return Err(NpyError::ValueCount {
            path: path.to_owned(),
            len: data.len(),
            shape: shape.to_vec(),
        });
    }
    let io = |source| NpyError::Io {
        path: path.to_owned(),
        source,
    };
    let bytes = encode_f32(shape, data);
    let mut file = crate::files::create_output(path).map_err(io)?;
    file.write_all(&bytes).map_err(io)?;
    Ok(())
}

/// Reads a `'<f4'` C-order array of any rank from a file.
pub fn read_f32(path: &Path) -> Result<(Vec<usize>, Vec<f32>), NpyError> {
    let io = |source| NpyError::Io {
        path: path.to_owned(),
        source,
    };
    let file = crate::files::open_regular(path).map_err(io)?;
    let file_len = file.metadata().map_err(io)?.len();
    decode_f32(std::io::BufReader::new(file), file_len, path)
}

/// Decodes `.npy` bytes from `reader`, which holds `total_len` bytes in all; `path` names the
/// source in errors.
pub fn decode_f32(
    mut reader: impl Read,
    total_len: u64,
    path: &Path,
) -> Result<(Vec<usize>, Vec<f32>), NpyError> {
    let io = |source| NpyError::Io {
        path: path.to_owned(),
        source,
    };
    let mut preamble = [0_u8; 8];
    if total_len < 8 {
        return Err(NpyError::BadMagic {
            path: path.to_owned(),
            found: read_prefix(&mut reader, total_len),
        });
    }
    reader.read_exact(&mut preamble).map_err(io)?;
    if &preamble[..6] != MAGIC {
        return Err(NpyError::BadMagic {
            path: path.to_owned(),
            found: preamble[..6].to_vec(),
        });
    }
    let (major, minor) = (preamble[6], preamble[7]);
    let header_len = match major {
        1 => {
            let mut len = [0_u8; 2];
            reader.read_exact(&mut len).map_err(io)?;
            usize::from(u16::from_le_bytes(len))
        }
        2 | 3 => {
            let mut len = [0_u8; 4];
            reader.read_exact(&mut len).map_err(io)?;
            u32::from_le_bytes(len) as usize
        }
        _ => {
            return Err(NpyError::UnsupportedVersion {
                path: path.to_owned(),
                major,
                minor,
            })
        }
    };
    if minor != 0 {
        return Err(NpyError::UnsupportedVersion {
            path: path.to_owned(),
            major,
            minor,
        });
    }
    let preamble_len = if major == 1 { 10 } else { 12 };
    if header_len > MAX_HEADER_BYTES {
        return Err(NpyError::HeaderTooLarge {
            path: path.to_owned(),
            found: header_len,
            max: MAX_HEADER_BYTES,
        });
    }
    if (preamble_len + header_len) as u64 > total_len {
        return Err(NpyError::DataLength {
            path: path.to_owned(),
            expected: (preamble_len + header_len) as u64,
            found: total_len,
            shape: Vec::new(),
        });
    }
    let mut header = vec![0_u8; header_len];
    reader.read_exact(&mut header).map_err(io)?;
    let header = String::from_utf8_lossy(&header);
    let shape = parse_header(&header, path)?;
    let element_count = shape
        .iter()
        .try_fold(1_usize, |count, &dim| count.checked_mul(dim))
        .filter(|&count| count <= MAX_ELEMENTS)
        .ok_or_else(|| NpyError::TooManyElements {
            path: path.to_owned(),
            found: shape.clone(),
            max: MAX_ELEMENTS,
        })?;
    let expected = element_count as u64 * 4;
    let found = total_len - (preamble_len + header_len) as u64;
    if found != expected {
        return Err(NpyError::DataLength {
            path: path.to_owned(),
            expected,
            found,
            shape,
        });
    }
    let mut bytes = vec![0_u8; element_count * 4];
    reader.read_exact(&mut bytes).map_err(io)?;
    let data = bytes
        .chunks_exact(4)
        .map(|chunk| f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]))
        .collect();
    Ok((shape, data))
}

fn read_prefix(reader: &mut impl Read, len: u64) -> Vec<u8> {
    let mut found = Vec::new();
    // A short read leaves what was read; the error is about the magic either way.
    let _ = reader.take(len.min(8)).read_to_end(&mut found);
    found
}

/// Parses the header dictionary NumPy writes: `{'descr': '<f4', 'fortran_order': False,
/// 'shape': (400, 640), }`, keys in any order.
fn parse_header(header: &str, path: &Path) -> Result<Vec<usize>, NpyError> {
    let bad = |field: &'static str, expected: &'static str, found: &str| NpyError::BadHeader {
        path: path.to_owned(),
        field,
        expected,
        found: found.to_owned(),
    };
    let body = header.trim();
    let body = body
        .strip_prefix('{')
        .and_then(|rest| rest.strip_suffix('}'))
        .ok_or_else(|| bad("header", "a Python dict `{...}`", body))?;
    let descr = field_value(body, "descr").ok_or_else(|| bad("descr", "'<f4'", "nothing"))?;
    let descr_text = descr.trim_end_matches(',').trim();
    if descr_text != "'<f4'" && descr_text != "\"<f4\"" {
        return Err(bad("descr", "'<f4' (little-endian f32)", descr_text));
    }
    let fortran = field_value(body, "fortran_order")
        .ok_or_else(|| bad("fortran_order", "False", "nothing"))?;
    let fortran_text = fortran.trim_end_matches(',').trim();
    if fortran_text != "False" {
        return Err(bad("fortran_order", "False (C order)", fortran_text));
    }
    let shape = field_value(body, "shape").ok_or_else(|| bad("shape", "a tuple", "nothing"))?;
    let tuple = shape
        .trim()
        .strip_prefix('(')
        .and_then(|rest| rest.split_once(')'))
        .map(|(inside, _)| inside)
        .ok_or_else(|| bad("shape", "a tuple such as (400, 640)", shape))?;
    tuple
        .split(',')
        .map(str::trim)
        .filter(|part| !part.is_empty())
        .map(|part| {
            part.parse::<usize>()
                .map_err(|_| bad("shape", "non-negative integers", part))
        })
        .collect()
}

/// The text after `'key':` up to the next key (or the end), for the three keys NumPy writes.
fn field_value<'a>(body: &'a str, key: &str) -> Option<&'a str> {
    let start = ["'", "\""]
        .iter()
        .find_map(|quote| body.find(&format!("{quote}{key}{quote}")))?;
    let after_key = &body[start + key.len() + 2..];
    let after_colon = after_key.trim_start().strip_prefix(':')?;
    let end = [
        "'descr'",
        "'fortran_order'",
        "'shape'",
        "\"descr\"",
        "\"fortran_order\"",
        "\"shape\"",
    ]
    .iter()
    .filter_map(|next| after_colon.find(next))
    .min()
    .unwrap_or(after_colon.len());
    Some(after_colon[..end].trim())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(bytes: &[u8]) -> Result<(Vec<usize>, Vec<f32>), NpyError> {
        decode_f32(bytes, bytes.len() as u64, Path::new("test.npy"))
    }

    #[test]
    fn encoded_header_is_aligned_and_round_trips() {
        let data: Vec<f32> = (0..12).map(|i| i as f32 * 0.5).collect();
        let bytes = encode_f32(&[3, 4], &data);
        assert_eq!((bytes.len() - data.len() * 4) % ALIGNMENT, 0);
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let (shape, decoded) = decode(&bytes).expect("valid");
        assert_eq!(shape, vec![3, 4]);
        assert_eq!(decoded, data);
    }

    #[test]
    fn parses_keys_in_any_order_and_version_2() {
        let header = "{'shape': (2, 1), 'fortran_order': False, 'descr': '<f4'}";
        let mut bytes = b"\x93NUMPY\x02\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u32).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(&1.0_f32.to_le_bytes());
        bytes.extend_from_slice(&2.0_f32.to_le_bytes());
        let (shape, data) = decode(&bytes).expect("valid");
        assert_eq!(shape, vec![2, 1]);
        assert_eq!(data, vec![1.0, 2.0]);
    }

    #[test]
    fn refuses_fortran_order_and_huge_shapes() {
        let mut bytes = encode_f32(&[1, 1], &[0.0]);
        let at = bytes
            .windows(5)
            .position(|w| w == b"False")
            .expect("fortran_order in header");
        bytes[at..at + 5].copy_from_slice(b"True ");
        assert!(matches!(
            decode(&bytes),
            Err(NpyError::BadHeader {
                field: "fortran_order",
                ..
            })
        ));
        let huge = encode_f32(&[1 << 20, 1 << 20], &[]);
        assert!(matches!(
            decode(&huge),
            Err(NpyError::TooManyElements { .. })
        ));
    }
}
