//! Whether an int8 model was quantized from the fp32 model beside it: models/quantize.py records
//! the fp32 file's sha256 in the int8 file's `source_sha256` metadata, and a quantization left
//! over from an earlier model (a model update without a new quantization) is refused.

use std::fmt::Write as _;
use std::io::Read;
use std::path::Path;

use sha2::{Digest, Sha256};

use super::{contract::ModelSignature, ModelError};

/// The sha256 of a file's bytes, lower-case hex, read in 1 MiB pieces.
pub fn file_sha256(path: &Path) -> Result<String, ModelError> {
    let unreadable = |source| ModelError::Unreadable {
        path: path.to_path_buf(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(unreadable)?;
    let mut hasher = Sha256::new();
    let mut buffer = vec![0_u8; 1 << 20];
    loop {
        let read = file.read(&mut buffer).map_err(unreadable)?;
        if read == 0 {
            break;
        }
        hasher.update(&buffer[..read]);
    }
    let mut hex = String::with_capacity(64);
    for byte in hasher.finalize() {
        let _ = write!(hex, "{byte:02x}");
    }
    Ok(hex)
}

/// Checks that `int8` records `model`'s sha256. A file without the record (made before
/// quantize.py wrote it) is accepted with a warning; a file that records another model is not.
pub fn check(int8: &Path, model: &Path) -> Result<(), ModelError> {
    let Some(recorded) = ModelSignature::read(int8)?.source_sha256 else {
        tracing::warn!(
            int8 = %int8.display(),
            model = %model.display(),
            "the int8 model does not record which fp32 model it was made from (source_sha256); \
             make it again with models/quantize.py (./scripts/setup.sh does) to have it checked"
        );
        return Ok(());
    };
    if !model.is_file() {
        return Err(ModelError::Missing {
            path: model.to_path_buf(),
        });
    }
    let found = file_sha256(model)?;
    if recorded == found {
        Ok(())
    } else {
        Err(ModelError::Int8Stale {
            path: int8.to_path_buf(),
            model: model.to_path_buf(),
            recorded,
            found,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sha256_of_known_bytes() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("abc");
        std::fs::write(&path, b"abc").expect("write");
        // FIPS 180-2's example for "abc".
        assert_eq!(
            file_sha256(&path).expect("hash"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
