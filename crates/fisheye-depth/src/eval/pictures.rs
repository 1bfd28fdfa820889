//! `eval --pictures`: one PNG per evaluated image to look at what a prediction sees: the input
//! frame | true inverse depth | predicted inverse depth (median-scaled) | abs_rel error.
//!
//! Truth and prediction share one turbo scale of inverse depth (near = red), from the 2nd to the
//! 98th percentile of the image's true inverse depth; the error runs from 0 (blue) to
//! [`ERROR_MAX`] (red); pixels that are not evaluated are black.

use std::path::Path;

use crate::output::{turbo, write_rgb_png, OutputError};
use crate::pipeline::quantile_index;

/// The abs_rel at the top of the error panel's scale.
pub const ERROR_MAX: f64 = 0.5;

/// The picture as RGB, `4 * width` by `height`. `frame` is the 8-bit input (black when `None`).
pub fn compose(
    frame: Option<&[u8]>,
    ground_truth_m: &[f32],
    scaled_m: &[f64],
    width: usize,
) -> Vec<u8> {
    let height = ground_truth_m.len() / width.max(1);
    let valid = |i: usize| scaled_m[i].is_finite();
    let mut inverse: Vec<f64> = (0..ground_truth_m.len())
        .filter(|&i| valid(i))
        .map(|i| 1.0 / f64::from(ground_truth_m[i]))
        .collect();
    let (low, high) = if inverse.is_empty() {
        (0.0, 1.0)
    } else {
        let mut pick = |q: f64| {
            let index = quantile_index(inverse.len(), q);
            *inverse.select_nth_unstable_by(index, f64::total_cmp).1
        };
        (pick(0.02), pick(0.98))
    };
    let span = (high - low).max(1e-12);
    let colour = |value: f64, low: f64, span: f64| turbo(((value - low) / span) as f32);
    let mut out = vec![0u8; 4 * width * height * 3];
    for y in 0..height {
        let row = &mut out[y * 4 * width * 3..][..4 * width * 3];
        for x in 0..width {
            let i = y * width + x;
            let g = frame.map_or(0, |f| f[i]);
            row[x * 3..x * 3 + 3].copy_from_slice(&[g, g, g]);
            if !valid(i) {
                continue;
            }
            let truth = f64::from(ground_truth_m[i]);
            let predicted = scaled_m[i];
            let panels = [
                colour(1.0 / truth, low, span),
                colour(1.0 / predicted, low, span),
                colour((truth - predicted).abs() / truth, 0.0, ERROR_MAX),
            ];
            for (panel, rgb) in panels.iter().enumerate() {
                let at = ((panel + 1) * width + x) * 3;
                row[at..at + 3].copy_from_slice(rgb);
            }
        }
    }
    out
}

/// Reads the 8-bit input frame `path` when it exists and has the size `width` x `height`.
pub fn read_frame(path: &Path, width: usize, height: usize) -> Option<Vec<u8>> {
    let image = super::dataset::open_image(path).ok()?.to_luma8();
    (image.width() as usize == width && image.height() as usize == height).then(|| image.into_raw())
}

/// Composes and writes the picture to `path` (its folder is created).
pub fn write(
    path: &Path,
    frame: Option<&[u8]>,
    ground_truth_m: &[f32],
    scaled_m: &[f64],
    width: usize,
) -> Result<(), OutputError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|error| OutputError::Io {
            path: parent.to_owned(),
            error,
        })?;
    }
    let height = ground_truth_m.len() / width.max(1);
    let rgb = compose(frame, ground_truth_m, scaled_m, width);
    write_rgb_png(path, &rgb, (4 * width) as u32, height as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_and_a_perfect_prediction_look_the_same_and_invalid_is_black() {
        let gt = [1.0f32, 2.0, 4.0, 0.0];
        let scaled = [1.0, 2.0, 4.0, f64::NAN];
        let rgb = compose(Some(&[9, 9, 9, 9]), &gt, &scaled, 2);
        assert_eq!(rgb.len(), 8 * 2 * 3);
        let pixel = |x: usize, y: usize| &rgb[(y * 8 + x) * 3..][..3];
        assert_eq!(pixel(0, 0), [9, 9, 9]);
        for (x, y) in [(0, 0), (1, 0), (0, 1)] {
            assert_eq!(pixel(2 + x, y), pixel(4 + x, y));
            assert_eq!(pixel(6 + x, y), turbo(0.0));
        }
        assert_eq!(pixel(3, 1), [0, 0, 0]);
        assert_eq!(pixel(5, 1), [0, 0, 0]);
        // Nearest is the warm end, farthest the cool end.
        assert_eq!(pixel(2, 0), turbo(1.0));
        assert_eq!(pixel(2, 1), turbo(0.0));
    }
}
