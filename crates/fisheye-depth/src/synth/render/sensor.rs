//! The sensor: radiance to 8-bit pixels under a condition's exposure, with shot and read noise
//! (from a table of standard normal values), bloom (box blurs) and the tone curve.

use super::super::prng::SplitMix64;
use super::super::Condition;
use super::{Exposure, Renderer, NORMAL_EXPOSURE_US};

/// Electrons collected from a white surface at the normal exposure: sets the shot noise.
pub(super) const ELECTRONS_AT_UNIT_RADIANCE: f32 = 1200.0;

/// Read noise of the sensor (electrons, standard deviation).
pub(super) const READ_NOISE_ELECTRONS: f32 = 4.0;

/// Sensor noise draws its standard normal values from a table of this many (a power of two),
/// indexed by `GAUSSIAN_INDEX_BITS` random bits: several pixels per random draw, no arithmetic.
pub(super) const GAUSSIAN_INDEX_BITS: u32 = 12;

pub(super) const GAUSSIAN_INDEX_MASK: u64 = (1 << GAUSSIAN_INDEX_BITS) - 1;

pub(super) const GAUSSIANS_PER_DRAW: u32 = 64 / GAUSSIAN_INDEX_BITS;

/// Standard normal values (sums of twelve uniforms, then shifted and scaled to mean 0 and
/// variance 1 exactly), made once with IEEE-exact arithmetic only.
pub(super) fn gaussian_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut rng = SplitMix64::new(0x6A05_5C1A_7AB1);
        let mut values: Vec<f64> = (0..1_usize << GAUSSIAN_INDEX_BITS)
            .map(|_| (0..12).map(|_| rng.next_f64()).sum::<f64>() - 6.0)
            .collect();
        let count = values.len() as f64;
        let mean = values.iter().sum::<f64>() / count;
        let variance = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / count;
        let scale = 1.0 / variance.sqrt();
        for value in &mut values {
            *value = (*value - mean) * scale;
        }
        values.into_iter().map(|v| v as f32).collect()
    })
}

/// Linear exposure to 8 bits with a square-root tone curve (close to sRGB's, and exact in IEEE
/// arithmetic everywhere).
pub(super) fn encode(linear: f32) -> u8 {
    (linear.clamp(0.0, 1.0).sqrt() * 255.0 + 0.5) as u8
}

/// One pass of a separable box blur of radius `radius` (clamped at the edges).
pub(super) fn box_blur(
    values: &mut [f32],
    scratch: &mut [f32],
    column_sums: &mut Vec<f32>,
    width: usize,
    height: usize,
    radius: usize,
) {
    let norm = 1.0 / (2 * radius + 1) as f32;
    let last_x = width - 1;
    for (row, out) in values
        .chunks_exact(width)
        .zip(scratch.chunks_exact_mut(width))
    {
        let mut sum: f32 = (0..=2 * radius)
            .map(|i| row[i.saturating_sub(radius).min(last_x)])
            .sum();
        for (x, value) in out.iter_mut().enumerate() {
            *value = sum * norm;
            let add = (x + radius + 1).min(last_x);
            let remove = x.saturating_sub(radius);
            sum += row[add] - row[remove];
        }
    }
    // Vertically, whole rows at a time: one running sum per column, read and written in order
    // (the same additions in the same order as a column-by-column pass).
    let row_at = |y: isize| {
        let y = y.clamp(0, height as isize - 1) as usize;
        &scratch[y * width..(y + 1) * width]
    };
    column_sums.clear();
    column_sums.resize(width, 0.0);
    for y in -(radius as isize)..=radius as isize {
        for (sum, &value) in column_sums.iter_mut().zip(row_at(y)) {
            *sum += value;
        }
    }
    for (y, out) in values.chunks_exact_mut(width).enumerate() {
        for (value, &sum) in out.iter_mut().zip(column_sums.iter()) {
            *value = sum * norm;
        }
        let add = row_at((y + radius + 1) as isize);
        let remove = row_at(y as isize - radius as isize);
        for ((sum, &added), &removed) in column_sums.iter_mut().zip(add).zip(remove) {
            *sum += added - removed;
        }
    }
}

impl Renderer {
    /// Turns radiance into 8-bit pixels under the condition's exposure, noise and bloom.
    pub(super) fn expose(
        &mut self,
        condition: Condition,
        noise_stream: (u64, u64),
        image: &mut [u8],
    ) {
        let Exposure { exposure_us, gain } = condition.exposure();
        let scale = exposure_us / NORMAL_EXPOSURE_US * gain;
        match condition {
            Condition::Normal | Condition::Textureless => {
                for (pixel, &radiance) in image.iter_mut().zip(&self.radiance) {
                    *pixel = encode(radiance * scale);
                }
            }
            Condition::LowLight => {
                // Shot noise (Poisson, as a Gaussian of variance = mean) and read noise, in
                // electrons, then the analogue gain. Both are Gaussian, so one draw of their
                // summed variance stands for the two.
                let gaussians = gaussian_table();
                let mut rng = SplitMix64::for_stream(noise_stream.0, noise_stream.1);
                let electrons_per_radiance =
                    ELECTRONS_AT_UNIT_RADIANCE * exposure_us / NORMAL_EXPOSURE_US;
                let to_signal = gain / ELECTRONS_AT_UNIT_RADIANCE;
                let read_variance = READ_NOISE_ELECTRONS * READ_NOISE_ELECTRONS;
                let mut bits = 0_u64;
                let mut bits_left = 0_u32;
                for ((pixel, &radiance), &valid) in
                    image.iter_mut().zip(&self.radiance).zip(&self.pixel_valid)
                {
                    if !valid {
                        *pixel = 0;
                        continue;
                    }
                    if bits_left == 0 {
                        bits = rng.next_u64();
                        bits_left = GAUSSIANS_PER_DRAW;
                    }
                    let gaussian = gaussians[(bits & GAUSSIAN_INDEX_MASK) as usize];
                    bits >>= GAUSSIAN_INDEX_BITS;
                    bits_left -= 1;
                    let electrons = radiance * electrons_per_radiance;
                    let sigma = (electrons.max(0.0) + read_variance).sqrt();
                    *pixel = encode((electrons + sigma * gaussian) * to_signal);
                }
            }
            Condition::OverExposed => {
                // Charge beyond full scale spreads to the neighbours (blooming): blur the excess
                // with three box passes (close to a Gaussian) and add it back.
                let pixel_count = self.radiance.len();
                self.bloom.clear();
                self.bloom
                    .extend(self.radiance.iter().map(|&r| (r * scale - 1.0).max(0.0)));
                self.blur_scratch.resize(pixel_count, 0.0);
                for _ in 0..3 {
                    box_blur(
                        &mut self.bloom,
                        &mut self.blur_scratch,
                        &mut self.column_sums,
                        self.width,
                        self.height,
                        9,
                    );
                }
                for ((pixel, &radiance), &bloom) in
                    image.iter_mut().zip(&self.radiance).zip(&self.bloom)
                {
                    *pixel = encode(radiance * scale + 0.8 * bloom);
                }
            }
        }
    }
}
