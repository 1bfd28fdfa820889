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
/// 2nd and 98th percentiles of the valid depths; invalid pixels are black. Writes RGB.
pub fn colorize_depth(depth_m: &[f32], rgb: &mut [u8]) {
    let mut valid: Vec<f32> = depth_m
        .iter()
        .copied()
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    let (near, far) = if valid.is_empty() {
        (1.0, 1.0)
    } else {
        let pick = |q: f64, values: &mut Vec<f32>| {
            let index = crate::pipeline::quantile_index(values.len(), q);
            *values.select_nth_unstable_by(index, f32::total_cmp).1
        };
        (pick(0.02, &mut valid), pick(0.98, &mut valid))
    };
    let (log_near, log_far) = (near.ln(), far.ln());
    let span = (log_far - log_near).max(1e-6);
    for (pixel, &d) in rgb.chunks_exact_mut(3).zip(depth_m) {
        let colour = if d.is_finite() && d > 0.0 {
            // Far maps to 0.05, not 0: the low end of the polynomial fit is not yet blue.
            turbo(1.0 - 0.95 * ((d.ln() - log_near) / span).clamp(0.0, 1.0))
        } else {
            [0, 0, 0]
        };
        pixel.copy_from_slice(&colour);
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
}
