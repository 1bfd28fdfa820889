//! The depth metrics of Monodepth2's `evaluate_depth.py`, per image with median scaling.
//!
//! Per image: the pixels with `0 < gt <= max_depth` and a finite prediction are evaluated; the
//! prediction is multiplied by `median(gt) / median(pred)` over those pixels and clamped to
//! `[MIN_DEPTH_M, max_depth]`; then abs_rel, sq_rel, rmse, rmse_log and the delta thresholds are
//! computed. Everything is in f64 (Monodepth2 computes in f32; the definitions are the same).

use serde::Serialize;

/// The clamp floor of scaled predictions (Monodepth2's `MIN_DEPTH`).
pub const MIN_DEPTH_M: f64 = 1e-3;
/// The delta threshold of a1; a2 and a3 use its square and cube.
pub const DELTA_THRESHOLD: f64 = 1.25;

/// The seven metrics of Monodepth2 (errors in metres where they have a unit).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DepthMetrics {
    pub abs_rel: f64,
    pub sq_rel: f64,
    pub rmse: f64,
    pub rmse_log: f64,
    pub a1: f64,
    pub a2: f64,
    pub a3: f64,
}

impl DepthMetrics {
    fn add(&mut self, other: &Self) {
        self.abs_rel += other.abs_rel;
        self.sq_rel += other.sq_rel;
        self.rmse += other.rmse;
        self.rmse_log += other.rmse_log;
        self.a1 += other.a1;
        self.a2 += other.a2;
        self.a3 += other.a3;
    }

    fn scaled(&self, factor: f64) -> Self {
        Self {
            abs_rel: self.abs_rel * factor,
            sq_rel: self.sq_rel * factor,
            rmse: self.rmse * factor,
            rmse_log: self.rmse_log * factor,
            a1: self.a1 * factor,
            a2: self.a2 * factor,
            a3: self.a3 * factor,
        }
    }
}

/// A prediction after median scaling: the ratio and the scaled, clamped depth per pixel, NaN
/// where the pixel is not evaluated.
#[derive(Clone, Debug, PartialEq)]
pub struct ScaledPrediction {
    /// `median(gt) / median(pred)` over the evaluated pixels.
    pub scale_ratio: f64,
    /// Row-major, metres; NaN outside the evaluation mask.
    pub depth_m: Vec<f64>,
    /// Number of evaluated pixels.
    pub valid_pixels: usize,
}

/// Whether a pixel is evaluated: `0 < gt <= max_depth` and a finite prediction.
pub fn is_evaluated(prediction: f32, ground_truth: f32, max_depth_m: f64) -> bool {
    let gt = f64::from(ground_truth);
    prediction.is_finite() && gt > 0.0 && gt <= max_depth_m
}

/// The median as NumPy computes it (the mean of the two middle values for an even count).
/// Reorders `values`; `None` when empty.
pub fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable_by(f64::total_cmp);
    let middle = values.len() / 2;
    Some(if values.len().is_multiple_of(2) {
        0.5 * (values[middle - 1] + values[middle])
    } else {
        values[middle]
    })
}

/// Whether predictions are median-scaled before they are scored (`eval --scaling`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Scaling {
    /// Monodepth2's per-image median scaling (for depth up to an unknown scale).
    #[default]
    Median,
    /// Scored as they are: metric predictions (the ratio is still reported).
    None,
}

impl Scaling {
    pub fn name(self) -> &'static str {
        match self {
            Self::Median => "median",
            Self::None => "none",
        }
    }
}

/// Median-scales `prediction` against `ground_truth` (same length, row-major; with
/// `Scaling::None` the ratio is measured but not applied) and clamps it. `None` when no pixel is
/// evaluated or the prediction's median is not positive (no scale exists).
pub fn scale_prediction(
    prediction: &[f32],
    ground_truth: &[f32],
    max_depth_m: f64,
    scaling: Scaling,
) -> Option<ScaledPrediction> {
    let mut gt_values = Vec::new();
    let mut pred_values = Vec::new();
    for (&pred, &gt) in prediction.iter().zip(ground_truth) {
        if is_evaluated(pred, gt, max_depth_m) {
            gt_values.push(f64::from(gt));
            pred_values.push(f64::from(pred));
        }
    }
    let valid_pixels = gt_values.len();
    let gt_median = median(&mut gt_values)?;
    let pred_median = median(&mut pred_values)?;
    let scale_ratio = gt_median / pred_median;
    if !(pred_median > 0.0 && scale_ratio.is_finite()) {
        return None;
    }
    let applied = match scaling {
        Scaling::Median => scale_ratio,
        Scaling::None => 1.0,
    };
    let depth_m = prediction
        .iter()
        .zip(ground_truth)
        .map(|(&pred, &gt)| {
            if is_evaluated(pred, gt, max_depth_m) {
                (f64::from(pred) * applied).clamp(MIN_DEPTH_M, max_depth_m)
            } else {
                f64::NAN
            }
        })
        .collect();
    Some(ScaledPrediction {
        scale_ratio,
        depth_m,
        valid_pixels,
    })
}

/// Monodepth2's `compute_errors` over the pixels where `scaled_m` is finite. `None` when there
/// is none.
pub fn compute_errors(scaled_m: &[f64], ground_truth: &[f32]) -> Option<DepthMetrics> {
    let mut sum = DepthMetrics::default();
    let mut count = 0usize;
    for (&pred, &gt) in scaled_m.iter().zip(ground_truth) {
        if !pred.is_finite() {
            continue;
        }
        let gt = f64::from(gt);
        let difference = gt - pred;
        let delta = (gt / pred).max(pred / gt);
        sum.abs_rel += difference.abs() / gt;
        sum.sq_rel += difference * difference / gt;
        sum.rmse += difference * difference;
        let log_difference = gt.ln() - pred.ln();
        sum.rmse_log += log_difference * log_difference;
        sum.a1 += f64::from(u8::from(delta < DELTA_THRESHOLD));
        sum.a2 += f64::from(u8::from(delta < DELTA_THRESHOLD.powi(2)));
        sum.a3 += f64::from(u8::from(delta < DELTA_THRESHOLD.powi(3)));
        count += 1;
    }
    if count == 0 {
        return None;
    }
    let mut mean = sum.scaled(1.0 / count as f64);
    mean.rmse = mean.rmse.sqrt();
    mean.rmse_log = mean.rmse_log.sqrt();
    Some(mean)
}

/// The mean of per-image metrics (Monodepth2 averages over images, not pixels).
#[derive(Clone, Debug, Default)]
pub struct MetricsMean {
    sum: DepthMetrics,
    count: usize,
}

impl MetricsMean {
    pub fn add(&mut self, metrics: &DepthMetrics) {
        self.sum.add(metrics);
        self.count += 1;
    }

    pub fn count(&self) -> usize {
        self.count
    }

    /// `None` before the first image.
    pub fn mean(&self) -> Option<DepthMetrics> {
        (self.count > 0).then(|| self.sum.scaled(1.0 / self.count as f64))
    }
}

/// Median of the per-image scale ratios and the standard deviation of `ratio / median`, the
/// two numbers Monodepth2 prints (`Scaling ratios | med | std`). `None` when empty.
pub fn ratio_statistics(ratios: &[f64]) -> Option<(f64, f64)> {
    let mut sorted = ratios.to_vec();
    let median_ratio = median(&mut sorted)?;
    let normalised: Vec<f64> = ratios.iter().map(|r| r / median_ratio).collect();
    let mean = normalised.iter().sum::<f64>() / normalised.len() as f64;
    let variance =
        normalised.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / normalised.len() as f64;
    Some((median_ratio, variance.sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_matches_numpy_for_odd_and_even_counts() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
    }

    #[test]
    fn a_scaled_copy_of_the_truth_scores_perfectly() {
        let gt = [1.0f32, 2.0, 4.0, 0.0, 30.0, f32::NAN];
        let pred: Vec<f32> = gt.iter().map(|g| g * 0.5).collect();
        let scaled =
            scale_prediction(&pred, &gt, 20.0, Scaling::Median).expect("pixels to evaluate");
        assert_eq!(scaled.valid_pixels, 3);
        assert!((scaled.scale_ratio - 2.0).abs() < 1e-12);
        let metrics = compute_errors(&scaled.depth_m, &gt).expect("metrics");
        assert!(metrics.abs_rel.abs() < 1e-12 && metrics.rmse.abs() < 1e-12);
        assert!((metrics.a1 - 1.0).abs() < 1e-12);
    }

    #[test]
    fn no_valid_pixel_or_a_non_positive_median_gives_none() {
        assert!(scale_prediction(&[1.0, 2.0], &[0.0, 25.0], 20.0, Scaling::Median).is_none());
        assert!(
            scale_prediction(&[-1.0, -2.0, 1.0], &[1.0, 1.0, 1.0], 20.0, Scaling::Median).is_none()
        );
    }

    #[test]
    fn ratio_statistics_are_relative_to_the_median() {
        let (median_ratio, std) = ratio_statistics(&[1.0, 2.0, 3.0]).expect("ratios");
        assert!((median_ratio - 2.0).abs() < 1e-12);
        // ratio / median = 0.5, 1, 1.5: population std sqrt(1/6).
        assert!((std - (1.0f64 / 6.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn without_scaling_the_ratio_is_reported_but_not_applied() {
        let gt = [1.0f32, 2.0, 4.0];
        let pred = [0.5f32, 1.0, 2.0];
        let scaled = scale_prediction(&pred, &gt, 20.0, Scaling::None).expect("pixels");
        assert!((scaled.scale_ratio - 2.0).abs() < 1e-12);
        assert_eq!(scaled.depth_m, vec![0.5, 1.0, 2.0]);
        let errors = compute_errors(&scaled.depth_m, &gt).expect("errors");
        assert!((errors.abs_rel - 0.5).abs() < 1e-12);
    }
}
