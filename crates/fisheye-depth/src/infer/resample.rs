//! Separable bilinear resampling tables with half-pixel centres (the convention of OpenCV's
//! `INTER_LINEAR` and PyTorch's `align_corners=False`): destination pixel x samples the source at
//! (x + 0.5) / s - 0.5, clamped to the source. Built once per camera, used every frame.

/// For one destination index: the two source indices and the weight of the second.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tap {
    pub first: u32,
    pub second: u32,
    pub second_weight: f32,
}

/// Taps mapping `destination` samples onto `source` samples spread over the same extent.
pub fn resize_taps(source: u32, destination: u32) -> Vec<Tap> {
    let scale = f64::from(source) / f64::from(destination);
    let last = f64::from(source.saturating_sub(1));
    (0..destination)
        .map(|x| {
            let position = ((f64::from(x) + 0.5) * scale - 0.5).clamp(0.0, last);
            let first = position.floor();
            let weight = position - first;
            let first = first as u32;
            Tap {
                first,
                second: (first + 1).min(source - 1),
                second_weight: weight as f32,
            }
        })
        .collect()
}

/// Whether the taps are the identity (same size): then resampling is a copy.
pub fn is_identity(taps: &[Tap]) -> bool {
    taps.iter()
        .enumerate()
        .all(|(i, t)| t.first as usize == i && t.second_weight == 0.0)
}

/// The one weight of taps that halve: destination sample u blends source samples 2u and 2u + 1,
/// with the same weight for every u (a resize to half the size). `None` for any other taps.
pub fn halving_weight(taps: &[Tap]) -> Option<f32> {
    let weight = taps.first()?.second_weight;
    taps.iter()
        .enumerate()
        .all(|(u, t)| {
            (t.first as usize, t.second as usize) == (2 * u, 2 * u + 1)
                && t.second_weight.to_bits() == weight.to_bits()
        })
        .then_some(weight)
}

/// The two weights of taps that double: destination sample 2i blends source samples i - 1 and
/// i, sample 2i + 1 blends i and i + 1, each with one weight for every i in 1..n - 1 (a resize
/// to twice the size; the two samples at each edge may be clamped). `None` for any other taps.
pub fn doubling_weights(taps: &[Tap]) -> Option<(f32, f32)> {
    let n = taps.len() / 2;
    if n < 3 || taps.len() != 2 * n {
        return None;
    }
    let (even, odd) = (taps[2].second_weight, taps[3].second_weight);
    (1..n - 1)
        .all(|i| {
            let (e, o) = (taps[2 * i], taps[2 * i + 1]);
            (e.first as usize, e.second as usize) == (i - 1, i)
                && (o.first as usize, o.second as usize) == (i, i + 1)
                && e.second_weight.to_bits() == even.to_bits()
                && o.second_weight.to_bits() == odd.to_bits()
        })
        .then_some((even, odd))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_taps_to_twice_the_size_double() {
        assert_eq!(doubling_weights(&resize_taps(320, 640)), Some((0.75, 0.25)));
        assert_eq!(doubling_weights(&resize_taps(640, 640)), None);
        assert_eq!(doubling_weights(&resize_taps(192, 400)), None);
        assert_eq!(doubling_weights(&resize_taps(2, 4)), None);
    }

    #[test]
    fn only_taps_to_half_the_size_halve() {
        assert_eq!(halving_weight(&resize_taps(640, 320)), Some(0.5));
        assert_eq!(halving_weight(&resize_taps(640, 640)), None);
        assert_eq!(halving_weight(&resize_taps(640, 384)), None);
        assert_eq!(halving_weight(&[]), None);
    }

    #[test]
    fn same_size_is_identity() {
        assert!(is_identity(&resize_taps(640, 640)));
        assert!(!is_identity(&resize_taps(400, 384)));
    }

    #[test]
    fn downscale_matches_half_pixel_centres() {
        let taps = resize_taps(400, 384);
        // Destination row 100 samples source row (100.5) * 400/384 - 0.5.
        let expected = 100.5 * 400.0 / 384.0 - 0.5;
        let tap = taps[100];
        let got = f64::from(tap.first) + f64::from(tap.second_weight);
        assert!((got - expected).abs() < 1e-6);
        assert_eq!(taps[0].first, 0);
        assert_eq!(taps[383].second, 399);
    }
}
