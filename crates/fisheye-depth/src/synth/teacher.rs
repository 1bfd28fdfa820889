//! A stand-in for the teacher network's output, for testing the distillation and evaluation code
//! without running a large model. It is NOT a depth estimate: like a monocular relative-depth
//! network it gives inverse depth with the right ordering but the wrong geometry:
//!
//! 1. normalised inverse depth `x = (1/z) / max(1/z)` in (0, 1];
//! 2. a smooth monotone distortion that differs per image, `x^gamma` with gamma in 0.6..1.6;
//! 3. an unknown per-image scale and shift, `s * x^gamma + b`;
//! 4. softened edges (a 5x5 box blur applied twice);
//! 5. mild low-frequency noise (smooth value noise, 1.5 % of the scale), so its planes are not
//!    noise-free planes.
//!
//! Invalid pixels (NaN depth) stay NaN.

use glam::DVec2;

use super::prng::SplitMix64;
use super::texture::value_noise;

/// The per-image parameters the stand-in used (hidden from the code under test).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeacherDistortion {
    pub gamma: f32,
    pub scale: f32,
    pub shift: f32,
    pub noise_amplitude: f32,
}

impl TeacherDistortion {
    /// The distortion of image `frame` under `seed`.
    pub fn for_frame(seed: u64, frame: u64) -> Self {
        let mut rng = SplitMix64::for_stream(seed ^ 0x7EAC_4E50, frame);
        let scale = rng.range(0.5, 3.0) as f32;
        Self {
            gamma: rng.range(0.6, 1.6) as f32,
            scale,
            shift: rng.range(-0.2, 0.5) as f32,
            noise_amplitude: 0.015 * scale,
        }
    }
}

/// Reusable buffers of the stand-in teacher.
#[derive(Default)]
pub struct Teacher {
    values: Vec<f32>,
    weights: Vec<f32>,
    scratch: Vec<f32>,
    scratch_weights: Vec<f32>,
}

impl Teacher {
    /// Writes the stand-in teacher output of a `width x height` depth map into `out`.
    pub fn run(
        &mut self,
        depth_m: &[f32],
        width: usize,
        height: usize,
        distortion: TeacherDistortion,
        noise_seed: u64,
        out: &mut [f32],
    ) {
        let pixel_count = width * height;
        let max_inverse = depth_m
            .iter()
            .filter(|d| d.is_finite() && **d > 0.0)
            .map(|d| 1.0 / d)
            .fold(0.0_f32, f32::max);
        self.values.clear();
        self.weights.clear();
        for &depth in &depth_m[..pixel_count] {
            if depth.is_finite() && depth > 0.0 && max_inverse > 0.0 {
                let x = (1.0 / depth) / max_inverse;
                self.values
                    .push(distortion.scale * x.powf(distortion.gamma) + distortion.shift);
                self.weights.push(1.0);
            } else {
                self.values.push(0.0);
                self.weights.push(0.0);
            }
        }
        self.scratch.resize(pixel_count, 0.0);
        self.scratch_weights.resize(pixel_count, 0.0);
        for _ in 0..2 {
            blur_weighted(
                &mut self.values,
                &mut self.weights,
                &mut self.scratch,
                &mut self.scratch_weights,
                width,
                height,
                2,
            );
        }
        let cell_px = 96.0;
        for (index, value) in out[..pixel_count].iter_mut().enumerate() {
            let depth = depth_m[index];
            *value = if depth.is_finite() && depth > 0.0 && self.weights[index] > 0.0 {
                let point = DVec2::new((index % width) as f64, (index / width) as f64) / cell_px;
                let noise = value_noise(noise_seed, point) - 0.5;
                self.values[index] / self.weights[index] + 2.0 * distortion.noise_amplitude * noise
            } else {
                f32::NAN
            };
        }
    }
}

/// Box blur of weighted values (a normalised convolution: invalid pixels carry weight 0 and do
/// not pull valid ones towards 0). Values hold weight * value.
fn blur_weighted(
    values: &mut [f32],
    weights: &mut [f32],
    scratch: &mut [f32],
    scratch_weights: &mut [f32],
    width: usize,
    height: usize,
    radius: usize,
) {
    for y in 0..height {
        for x in 0..width {
            let (lo, hi) = (x.saturating_sub(radius), (x + radius).min(width - 1));
            let row = y * width;
            scratch[row + x] = values[row + lo..=row + hi].iter().sum();
            scratch_weights[row + x] = weights[row + lo..=row + hi].iter().sum();
        }
    }
    for y in 0..height {
        let (lo, hi) = (y.saturating_sub(radius), (y + radius).min(height - 1));
        for x in 0..width {
            let mut value = 0.0;
            let mut weight = 0.0;
            for yy in lo..=hi {
                value += scratch[yy * width + x];
                weight += scratch_weights[yy * width + x];
            }
            let count = ((hi - lo + 1) * (2 * radius + 1)) as f32;
            values[y * width + x] = value / count;
            weights[y * width + x] = weight / count;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_ordering_of_a_ramp_but_not_its_values() {
        let (width, height) = (64, 8);
        let depth: Vec<f32> = (0..width * height)
            .map(|i| 1.0 + (i % width) as f32 * 0.1)
            .collect();
        let mut out = vec![0.0; width * height];
        let distortion = TeacherDistortion {
            noise_amplitude: 0.0,
            ..TeacherDistortion::for_frame(1, 0)
        };
        Teacher::default().run(&depth, width, height, distortion, 3, &mut out);
        let row = &out[4 * width..5 * width];
        // Farther is smaller inverse depth, away from the blurred borders.
        for pair in row[3..width - 3].windows(2) {
            assert!(pair[1] < pair[0], "{pair:?}");
        }
        let inverse_ratio = row[10] / row[50];
        assert!((inverse_ratio - (1.0 + 5.0) / (1.0 + 1.0)).abs() > 1e-3);
    }

    #[test]
    fn invalid_stays_nan() {
        let depth = vec![f32::NAN, 2.0, 2.0, 2.0];
        let mut out = vec![0.0; 4];
        Teacher::default().run(
            &depth,
            2,
            2,
            TeacherDistortion::for_frame(2, 5),
            1,
            &mut out,
        );
        assert!(out[0].is_nan());
        assert!(out[1].is_finite());
    }
}
