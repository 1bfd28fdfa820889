//! Colour maps for looking at depth.

/// The turbo colour map (Mikhailov, Google AI 2019) by its published polynomial approximation,
/// for t in [0, 1] from blue (0) to red (1).
pub fn turbo(t: f32) -> [u8; 3] {
    let x = t.clamp(0.0, 1.0);
    let channel = |c: [f32; 6]| {
        let v = c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * (c[4] + x * c[5]))));
        (v.clamp(0.0, 1.0) * 255.0).round() as u8
    };
    [
        channel([
            0.135_721_4,
            4.615_392_6,
            -42.660_32,
            132.131_08,
            -152.942_4,
            59.286_38,
        ]),
        channel([
            0.091_402_61,
            2.194_188_4,
            4.842_966_6,
            -14.185_033,
            4.277_298_6,
            2.829_566,
        ]),
        channel([
            0.106_673_3,
            12.641_946,
            -60.582_05,
            110.362_77,
            -89.903_11,
            27.348_25,
        ]),
    ]
}

/// Colours depth with turbo, near = warm (red), far = cool (blue), on a log scale between the
/// 2nd and 98th percentiles of the valid depths; invalid pixels are black. Writes RGB. For a
/// stream of maps, [`DepthColourizer`] keeps its buffers.
pub fn colorize_depth(depth_m: &[f32], rgb: &mut [u8]) {
    DepthColourizer::default().colorize(depth_m, rgb);
}

/// Entries of the turbo table: finer than 8 bits a channel can show.
const TURBO_STEPS: usize = 1024;

/// The percentiles are taken over every `PERCENTILE_STRIDE`-th valid depth: the same scale to a
/// fraction of a percent on a map of thousands of pixels, at a quarter of the work.
const PERCENTILE_STRIDE: usize = 4;

/// [`colorize_depth`] with its table and its sample buffer kept from one map to the next (the
/// bridge colours every depth map it sends).
pub struct DepthColourizer {
    table: Vec<[u8; 3]>,
    sample: Vec<f32>,
}

impl Default for DepthColourizer {
    fn default() -> Self {
        Self {
            table: (0..TURBO_STEPS)
                .map(|i| turbo(i as f32 / (TURBO_STEPS - 1) as f32))
                .collect(),
            sample: Vec::new(),
        }
    }
}

impl DepthColourizer {
    /// See [`colorize_depth`].
    pub fn colorize(&mut self, depth_m: &[f32], rgb: &mut [u8]) {
        let valid = |d: f32| d.is_finite() && d > 0.0;
        self.sample.clear();
        self.sample.extend(
            depth_m
                .iter()
                .copied()
                .filter(|&d| valid(d))
                .step_by(PERCENTILE_STRIDE),
        );
        let (near, far) = if self.sample.is_empty() {
            (1.0, 1.0)
        } else {
            let pick = |q: f64, values: &mut Vec<f32>| {
                let index = crate::pipeline::quantile_index(values.len(), q);
                *values.select_nth_unstable_by(index, f32::total_cmp).1
            };
            (pick(0.02, &mut self.sample), pick(0.98, &mut self.sample))
        };
        let (log_near, log_far) = (near.ln(), far.ln());
        let scale = (TURBO_STEPS - 1) as f32 / (log_far - log_near).max(1e-6);
        let top = (TURBO_STEPS - 1) as f32;
        for (pixel, &d) in rgb.chunks_exact_mut(3).zip(depth_m) {
            let colour = if valid(d) {
                // Far maps to 0.05, not 0: the low end of the polynomial fit is not yet blue.
                let t = ((d.ln() - log_near) * scale).clamp(0.0, top);
                self.table[(top - 0.95 * t).round() as usize]
            } else {
                [0, 0, 0]
            };
            pixel.copy_from_slice(&colour);
        }
    }
}

/// The gray image on the left, the coloured depth on the right, as one RGB picture.
pub fn side_by_side(gray: &[u8], depth_rgb: &[u8], width: u32, height: u32) -> Vec<u8> {
    let (w, h) = (width as usize, height as usize);
    let mut out = vec![0u8; 2 * w * h * 3];
    for v in 0..h {
        let row = &mut out[v * 2 * w * 3..][..2 * w * 3];
        let (left, right) = row.split_at_mut(w * 3);
        for (pixel, &g) in left.chunks_exact_mut(3).zip(&gray[v * w..][..w]) {
            pixel.copy_from_slice(&[g, g, g]);
        }
        right.copy_from_slice(&depth_rgb[v * w * 3..][..w * 3]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_runs_from_blue_to_red() {
        let [r0, _, b0] = turbo(0.15);
        let [r1, _, b1] = turbo(0.95);
        assert!(b0 > r0, "low end is blue");
        assert!(r1 > b1, "high end is red");
    }

    #[test]
    fn near_is_warm_far_is_cool_invalid_is_black() {
        let depth = [0.5, 10.0, f32::NAN];
        let mut rgb = [0u8; 9];
        colorize_depth(&depth, &mut rgb);
        assert!(rgb[0] > rgb[2], "near pixel is red");
        assert!(rgb[5] > rgb[3], "far pixel is blue");
        assert_eq!(&rgb[6..], &[0, 0, 0]);
    }

    #[test]
    fn the_table_gives_the_polynomials_colours() {
        let depth: Vec<f32> = (1..=400).map(|i| i as f32 * 0.02).collect();
        let mut rgb = vec![0u8; depth.len() * 3];
        DepthColourizer::default().colorize(&depth, &mut rgb);
        // The nearest depth (below the 2nd percentile) is the warm end.
        assert_eq!(&rgb[..3], &turbo(1.0));
        // Everywhere within a step of the table of the exact colour (percentiles of every 4th
        // depth: the 3rd and the 98th of the 100 taken).
        let (near, far) = (depth[8].ln(), depth[388].ln());
        for (i, &d) in depth.iter().enumerate().step_by(7) {
            let t = 1.0 - 0.95 * ((d.ln() - near) / (far - near)).clamp(0.0, 1.0);
            let exact = turbo(t);
            for c in 0..3 {
                let got = rgb[i * 3 + c];
                assert!(
                    got.abs_diff(exact[c]) <= 3,
                    "depth {d}: {got} against {exact:?}"
                );
            }
        }
    }
}
