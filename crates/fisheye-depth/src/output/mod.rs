//! Files people open: depth as 16-bit PNG in millimetres (the ROS / ARCore convention, 0 =
//! invalid), colour-mapped depth (turbo, near = warm), a side-by-side image | depth picture, and
//! point clouds as binary PLY that Open3D, MeshLab and CloudCompare read.

mod colormap;
mod ply;

pub use colormap::{colorize_depth, side_by_side, turbo, DepthColourizer};
pub use ply::{read_ply_points, write_ply, PlyError};

use std::path::{Path, PathBuf};

/// Why an output file could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    #[error("{path}: cannot write")]
    Io {
        path: PathBuf,
        #[source]
        error: std::io::Error,
    },
    #[error("{path}: cannot encode PNG: {message}")]
    Png { path: PathBuf, message: String },
    #[error("{what} holds {found} values, expected {expected} ({width}x{height})")]
    Size {
        what: &'static str,
        expected: usize,
        found: usize,
        width: u32,
        height: u32,
    },
}

pub(crate) fn check_size(
    what: &'static str,
    found: usize,
    width: u32,
    height: u32,
    per_pixel: usize,
) -> Result<(), OutputError> {
    let expected = width as usize * height as usize * per_pixel;
    if found == expected {
        Ok(())
    } else {
        Err(OutputError::Size {
            what,
            expected,
            found,
            width,
            height,
        })
    }
}

/// Depth in metres to millimetres as u16: 0 for invalid or out-of-range (> 65.535 m) pixels.
pub fn depth_to_millimetres(depth_m: &[f32], millimetres: &mut [u16]) {
    for (mm, &d) in millimetres.iter_mut().zip(depth_m) {
        let value = (d * 1000.0).round();
        *mm = if value.is_finite() && value >= 1.0 && value <= f32::from(u16::MAX) {
            value as u16
        } else {
            0
        };
    }
}

/// Writes depth as a 16-bit gray PNG in millimetres.
pub fn write_depth_png_mm(
    path: &Path,
    depth_m: &[f32],
    width: u32,
    height: u32,
) -> Result<(), OutputError> {
    check_size("depth map", depth_m.len(), width, height, 1)?;
    let mut millimetres = vec![0u16; depth_m.len()];
    depth_to_millimetres(depth_m, &mut millimetres);
    let image = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, height, millimetres)
        .ok_or_else(|| OutputError::Png {
            path: path.to_owned(),
            message: "buffer does not match the size".to_owned(),
        })?;
    save_png(path, &image::DynamicImage::ImageLuma16(image))
}

/// Writes an RGB picture as PNG.
pub fn write_rgb_png(path: &Path, rgb: &[u8], width: u32, height: u32) -> Result<(), OutputError> {
    check_size("RGB picture", rgb.len(), width, height, 3)?;
    let image =
        image::RgbImage::from_raw(width, height, rgb.to_vec()).ok_or_else(|| OutputError::Png {
            path: path.to_owned(),
            message: "buffer does not match the size".to_owned(),
        })?;
    save_png(path, &image::DynamicImage::ImageRgb8(image))
}

fn save_png(path: &Path, image: &image::DynamicImage) -> Result<(), OutputError> {
    let file = crate::files::create_output(path).map_err(|error| OutputError::Io {
        path: path.to_owned(),
        error,
    })?;
    image
        .write_to(&mut std::io::BufWriter::new(file), image::ImageFormat::Png)
        .map_err(|error| match error {
            image::ImageError::IoError(error) => OutputError::Io {
                path: path.to_owned(),
                error,
            },
            other => OutputError::Png {
                path: path.to_owned(),
                message: crate::errors::chain(&other).to_string(),
            },
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn millimetres_round_and_mark_invalid_as_zero() {
        let depth = [1.2345, f32::NAN, 70.0, 0.0004, -1.0, 0.1];
        let mut mm = [9u16; 6];
        depth_to_millimetres(&depth, &mut mm);
        assert_eq!(mm, [1235, 0, 0, 0, 0, 100]);
    }

    #[test]
    fn depth_png_reads_back_in_millimetres() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("d.png");
        let depth: Vec<f32> = (0..12).map(|i| 0.5 + i as f32).collect();
        write_depth_png_mm(&path, &depth, 4, 3).expect("writes");
        let image = image::open(&path).expect("reads").into_luma16();
        assert_eq!(image.get_pixel(1, 0).0[0], 1500);
        assert_eq!(image.dimensions(), (4, 3));
    }
}
