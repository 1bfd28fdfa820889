//! Binary little-endian PLY point clouds: x, y, z float and an optional gray intensity.

use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use super::OutputError;

/// Writes the finite points of `points` (x, y, z triples) as binary PLY; `intensity`, when given,
/// holds one gray value per point. Returns the number of points written.
pub fn write_ply(
    path: &Path,
    points: &[f32],
    intensity: Option<&[u8]>,
) -> Result<usize, OutputError> {
    let io_error = |error| OutputError::Io {
        path: path.to_owned(),
        error,
    };
    let count = points.len() / 3;
    if let Some(gray) = intensity {
        if gray.len() != count {
            return Err(OutputError::Size {
                what: "intensities",
                expected: count,
                found: gray.len(),
                width: count as u32,
                height: 1,
            });
        }
    }
    let is_valid = |p: &[f32]| p.iter().all(|v| v.is_finite());
    let valid = points.chunks_exact(3).filter(|p| is_valid(p)).count();
    let file = crate::files::create_output(path).map_err(io_error)?;
    let mut out = BufWriter::new(file);
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment fisheye-depth point cloud (camera frame: x right, y down, z forward; metres up to scale)\nelement vertex {valid}\nproperty float x\nproperty float y\nproperty float z\n"
    );
    if intensity.is_some() {
        header.push_str("property uchar intensity\n");
    }
    header.push_str("end_header\n");
    out.write_all(header.as_bytes()).map_err(io_error)?;
    for (i, p) in points.chunks_exact(3).enumerate() {
        if !is_valid(p) {
            continue;
        }
        for v in p {
            out.write_all(&v.to_le_bytes()).map_err(io_error)?;
        }
        if let Some(gray) = intensity {
            out.write_all(&[gray[i]]).map_err(io_error)?;
        }
    }
    out.flush().map_err(io_error)?;
    Ok(valid)
}

/// Why a PLY file could not be read back.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlyError {
    #[error("{path}: cannot read")]
    Io {
        path: PathBuf,
        #[source]
        error: std::io::Error,
    },
    #[error("{path}: not a binary little-endian xyz PLY: {problem}")]
    Format { path: PathBuf, problem: String },
}

/// Reads the xyz points of a PLY written by `write_ply` (for tests and tools).
pub fn read_ply_points(path: &Path) -> Result<Vec<[f32; 3]>, PlyError> {
    let format = |problem: &str| PlyError::Format {
        path: path.to_owned(),
        problem: problem.to_owned(),
    };
    let file = crate::files::open_regular(path).map_err(|error| PlyError::Io {
        path: path.to_owned(),
        error,
    })?;
    let mut reader = BufReader::new(file);
    let mut vertices = None;
    let mut stride = 0usize;
    let mut line = String::new();
    loop {
        line.clear();
        let read = reader.read_line(&mut line).map_err(|error| PlyError::Io {
            path: path.to_owned(),
            error,
        })?;
        if read == 0 {
            return Err(format("no end_header"));
        }
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["end_header"] => break,
            ["format", kind, _] if *kind != "binary_little_endian" => {
                return Err(format("format is not binary_little_endian"))
            }
            ["element", "vertex", n] => {
                vertices = Some(n.parse::<usize>().map_err(|_| format("bad vertex count"))?);
            }
            ["property", "float", _] => stride += 4,
            ["property", "uchar", _] => stride += 1,
            _ => {}
        }
    }
    let count = vertices.ok_or_else(|| format("no vertex element"))?;
    if stride < 12 {
        return Err(format("fewer than three float properties"));
    }
    let mut data = Vec::new();
    reader
        .read_to_end(&mut data)
        .map_err(|error| PlyError::Io {
            path: path.to_owned(),
            error,
        })?;
    if data.len() != count * stride {
        return Err(format("data length does not match the vertex count"));
    }
    Ok(data
        .chunks_exact(stride)
        .map(|v| {
            let f = |i: usize| f32::from_le_bytes([v[i], v[i + 1], v[i + 2], v[i + 3]]);
            [f(0), f(4), f(8)]
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_skips_invalid_points() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("c.ply");
        let points = [1.0, 2.0, 3.0, f32::NAN, 0.0, 0.0, -1.0, 0.5, 4.0];
        let written = write_ply(&path, &points, Some(&[10, 20, 30])).expect("writes");
        assert_eq!(written, 2);
        let back = read_ply_points(&path).expect("reads");
        assert_eq!(back, vec![[1.0, 2.0, 3.0], [-1.0, 0.5, 4.0]]);
    }
}
