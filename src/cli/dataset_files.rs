//! The files of the dataset layout (docs/dataset.md) that `synth` and `teach` both write.

use std::fs;
use std::path::Path;

use anyhow::Context as _;

/// First line of a camera's `data.csv`.
pub const IMAGES_CSV_HEADER: &str = "#timestamp [ns],filename\n";

/// First line of `state_groundtruth_estimate0/data.csv` (EuRoC's columns).
pub const GROUNDTRUTH_CSV_HEADER: &str =
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], \
     v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], \
     b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n";

pub fn create_dir(path: &Path) -> anyhow::Result<()> {
    fs::create_dir_all(path).with_context(|| format!("{}: cannot create folder", path.display()))
}

pub fn write_text(path: &Path, text: &str) -> anyhow::Result<()> {
    fisheye_depth::files::write_output(path, text.as_bytes())
        .with_context(|| format!("{}: cannot write", path.display()))
}

/// A `width` x `height` 8-bit gray image as PNG, from the caller's pixels (no copy).
pub fn write_gray_png(path: &Path, width: u32, height: u32, pixels: &[u8]) -> anyhow::Result<()> {
    let file = fisheye_depth::files::create_output(path)
        .with_context(|| format!("{}: cannot write", path.display()))?;
    image::write_buffer_with_format(
        &mut std::io::BufWriter::new(file),
        pixels,
        width,
        height,
        image::ExtendedColorType::L8,
        image::ImageFormat::Png,
    )
    .with_context(|| format!("{}: cannot write", path.display()))
}
