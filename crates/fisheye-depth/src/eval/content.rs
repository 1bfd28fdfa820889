//! Whether a prediction sees the scene's content, not only the lens's average room: abs_rel per
//! surface class and per ground-truth depth band, and depth-edge scores in the spirit of
//! iBims-1's depth-boundary errors (docs/eval.md).
//!
//! Everything runs on the median-scaled, clamped prediction of [`super::metrics`] (NaN where a
//! pixel is not evaluated), so "valid" below means "evaluated".

use serde::Serialize;

pub use crate::synth::scene::{BODY_FIRST_LABEL, STRUCTURE_FIRST_LABEL};

/// The last label of the room's own faces (walls 1-4, floor 5, ceiling 6).
pub const ROOM_LAST_LABEL: u16 = 6;
/// Ground truth below this is `near`.
pub const NEAR_BELOW_M: f64 = 1.0;
/// Ground truth above this is `far`; `mid` is `[NEAR_BELOW_M, FAR_ABOVE_M]`.
pub const FAR_ABOVE_M: f64 = 3.0;
/// A true depth edge is a label change with a depth jump of more than 10 %: `|ln(a / b)|` above
/// `ln 1.1` ([`edge_jump_log`]); a predicted edge needs half of it as its log-gradient magnitude.
pub const EDGE_JUMP_RATIO: f64 = 1.1;
/// Distances to the nearest predicted edge are capped here for the completeness.
pub const EDGE_CAP_PX: f64 = 10.0;
/// A true edge pixel is recalled with a predicted edge within this distance.
pub const EDGE_RECALL_PX: f64 = 2.0;

/// `ln(EDGE_JUMP_RATIO)`.
pub fn edge_jump_log() -> f64 {
    EDGE_JUMP_RATIO.ln()
}

/// The surface classes of the synthetic label scheme (docs/dataset.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SurfaceClass {
    /// Room faces (1-6) and structural boxes (partitions, pillars).
    Room,
    /// Furniture box faces.
    Furniture,
    /// Non-planar body parts (arms, hands).
    Body,
}

impl SurfaceClass {
    /// The class of a label; `None` for 0 (no surface).
    pub fn of(label: u16) -> Option<Self> {
        if label == 0 {
            None
        } else if label <= ROOM_LAST_LABEL {
            Some(Self::Room)
        } else if label < STRUCTURE_FIRST_LABEL {
            Some(Self::Furniture)
        } else if label < BODY_FIRST_LABEL {
            Some(Self::Room)
        } else {
            Some(Self::Body)
        }
    }

    /// Whether the label is one planar face (everything but body parts).
    pub fn is_planar(label: u16) -> bool {
        label != 0 && label < BODY_FIRST_LABEL
    }
}

/// The depth band of a ground-truth depth: 0 near (< 1 m), 1 mid (1-3 m), 2 far (> 3 m).
pub fn depth_band(ground_truth_m: f64) -> usize {
    if ground_truth_m < NEAR_BELOW_M {
        0
    } else if ground_truth_m <= FAR_ABOVE_M {
        1
    } else {
        2
    }
}

/// abs_rel of one image per class (room, furniture, body) or band (near, mid, far); `None` where
/// the region has fewer than the minimum of evaluated pixels.
pub type RegionAbsRel = [Option<f64>; 3];

/// The content scores of one image.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ImageContent {
    /// Room, furniture, body; all `None` without labels.
    pub classes: RegionAbsRel,
    /// Near, mid, far.
    pub bands: RegionAbsRel,
    /// `None` without labels or with too few true edge pixels.
    pub edges: Option<EdgeScores>,
}

/// Depth-edge scores of one image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeScores {
    /// Mean over true edge pixels of the distance to the nearest predicted edge, capped.
    pub completeness_px: f64,
    /// Mean over predicted edge pixels within the cap of a true edge of their distance to it;
    /// `None` when there is none.
    pub accuracy_px: Option<f64>,
    /// Share of true edge pixels with a predicted edge within [`EDGE_RECALL_PX`].
    pub recall: f64,
}

/// Per-image abs_rel of the pixels that `region` assigns to 0, 1 or 2, each with at least
/// `min_pixels` evaluated pixels.
fn region_abs_rel(
    scaled_m: &[f64],
    ground_truth_m: &[f32],
    min_pixels: usize,
    region: impl Fn(usize, f64) -> Option<usize>,
) -> RegionAbsRel {
    let mut sum = [0.0f64; 3];
    let mut count = [0usize; 3];
    for (index, (&pred, &gt)) in scaled_m.iter().zip(ground_truth_m).enumerate() {
        if !pred.is_finite() {
            continue;
        }
        let gt = f64::from(gt);
        if let Some(r) = region(index, gt) {
            sum[r] += (gt - pred).abs() / gt;
            count[r] += 1;
        }
    }
    std::array::from_fn(|r| (count[r] >= min_pixels.max(1)).then(|| sum[r] / count[r] as f64))
}

/// The content scores of one image (all slices row-major, `width` columns).
pub fn image_content(
    scaled_m: &[f64],
    ground_truth_m: &[f32],
    labels: Option<&[u16]>,
    width: usize,
    min_region_pixels: usize,
    min_edge_pixels: usize,
) -> ImageContent {
    let bands = region_abs_rel(scaled_m, ground_truth_m, min_region_pixels, |_, gt| {
        Some(depth_band(gt))
    });
    let Some(labels) = labels else {
        return ImageContent {
            bands,
            ..ImageContent::default()
        };
    };
    let classes = region_abs_rel(scaled_m, ground_truth_m, min_region_pixels, |i, _| {
        SurfaceClass::of(labels[i]).map(|class| class as usize)
    });
    ImageContent {
        classes,
        bands,
        edges: edge_scores(scaled_m, ground_truth_m, labels, width, min_edge_pixels),
    }
}

/// True depth edges: both pixels of every 4-neighbour pair that are valid, differ in label and
/// whose true depths differ by more than 10 %.
pub fn true_edges(
    valid: &[bool],
    ground_truth_m: &[f32],
    labels: &[u16],
    width: usize,
) -> Vec<bool> {
    let jump = edge_jump_log();
    let mut edges = vec![false; valid.len()];
    let log_gt: Vec<f64> = ground_truth_m.iter().map(|&g| f64::from(g).ln()).collect();
    let mut mark = |p: usize, q: usize| {
        if valid[p] && valid[q] && labels[p] != labels[q] && (log_gt[p] - log_gt[q]).abs() > jump {
            edges[p] = true;
            edges[q] = true;
        }
    };
    for p in 0..valid.len() {
        if (p + 1) % width != 0 {
            mark(p, p + 1);
        }
        if p + width < valid.len() {
            mark(p, p + width);
        }
    }
    edges
}

/// Predicted depth edges: valid pixels whose log-depth central-difference magnitude
/// `m = |(gx, gy)|` exceeds `ln(1.1) / 2` and is at least both neighbours' `m` along x when
/// `|gx| >= |gy|`, else along y. `gx = ln p(x+1) - ln p(x-1)` where both are valid, else 0 (also
/// on the image border); `gy` likewise; `m = 0` outside the valid pixels.
pub fn predicted_edges(scaled_m: &[f64], width: usize) -> Vec<bool> {
    let height = scaled_m.len() / width.max(1);
    let valid = |x: usize, y: usize| scaled_m[y * width + x].is_finite();
    let log = |x: usize, y: usize| scaled_m[y * width + x].ln();
    let mut gx = vec![0.0f64; scaled_m.len()];
    let mut gy = vec![0.0f64; scaled_m.len()];
    let mut magnitude = vec![0.0f64; scaled_m.len()];
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            if !valid(x, y) {
                continue;
            }
            if x > 0 && x + 1 < width && valid(x - 1, y) && valid(x + 1, y) {
                gx[i] = log(x + 1, y) - log(x - 1, y);
            }
            if y > 0 && y + 1 < height && valid(x, y - 1) && valid(x, y + 1) {
                gy[i] = log(x, y + 1) - log(x, y - 1);
            }
            magnitude[i] = gx[i].hypot(gy[i]);
        }
    }
    let m = |x: Option<usize>, y: Option<usize>| match (x, y) {
        (Some(x), Some(y)) if x < width && y < height => magnitude[y * width + x],
        _ => 0.0,
    };
    let threshold = edge_jump_log() / 2.0;
    let mut edges = vec![false; scaled_m.len()];
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let here = magnitude[i];
            if !(valid(x, y) && here > threshold) {
                continue;
            }
            edges[i] = if gx[i].abs() >= gy[i].abs() {
                here >= m(x.checked_sub(1), Some(y)) && here >= m(Some(x + 1), Some(y))
            } else {
                here >= m(Some(x), y.checked_sub(1)) && here >= m(Some(x), Some(y + 1))
            };
        }
    }
    edges
}

/// Stands for "no site" in the squared distances: finite, so the parabola intersections stay
/// finite, and far above any squared distance of an image.
const FAR_SQUARED: f64 = 1e20;

/// Felzenszwalb and Huttenlocher's 1-D squared distance transform of `f` (lower envelope of
/// parabolas), into `d`; `v` and `z` are scratch of at least `n` and `n + 1`.
fn distance_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    let square = |q: usize| (q * q) as f64;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + square(q)) - (f[p] + square(p))) / (2.0 * (q as f64 - p as f64));
            if s <= z[k] && k > 0 {
                k -= 1;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = f64::INFINITY;
                break;
            }
        }
    }
    k = 0;
    for (q, out) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let offset = q as f64 - p as f64;
        *out = offset * offset + f[p];
    }
}

/// The exact Euclidean distance of every pixel to the nearest `true` pixel of `sites`
/// (row-major, `width` columns); infinite everywhere when there is none.
pub fn distance_transform(sites: &[bool], width: usize) -> Vec<f64> {
    if !sites.iter().any(|&s| s) {
        return vec![f64::INFINITY; sites.len()];
    }
    let height = sites.len() / width;
    let longest = width.max(height);
    let mut f = vec![0.0; longest];
    let mut d = vec![0.0; longest];
    let mut v = vec![0usize; longest];
    let mut z = vec![0.0; longest + 1];
    let mut squared: Vec<f64> = sites
        .iter()
        .map(|&s| if s { 0.0 } else { FAR_SQUARED })
        .collect();
    for x in 0..width {
        for (y, value) in f[..height].iter_mut().enumerate() {
            *value = squared[y * width + x];
        }
        distance_1d(&f[..height], &mut d[..height], &mut v, &mut z);
        for (y, &value) in d[..height].iter().enumerate() {
            squared[y * width + x] = value;
        }
    }
    for row in squared.chunks_exact_mut(width) {
        f[..width].copy_from_slice(row);
        distance_1d(&f[..width], row, &mut v, &mut z);
    }
    squared.into_iter().map(f64::sqrt).collect()
}

/// The edge scores of one image; `None` with fewer than `min_true_pixels` true edge pixels.
pub fn edge_scores(
    scaled_m: &[f64],
    ground_truth_m: &[f32],
    labels: &[u16],
    width: usize,
    min_true_pixels: usize,
) -> Option<EdgeScores> {
    let valid: Vec<bool> = scaled_m.iter().map(|d| d.is_finite()).collect();
    let truth = true_edges(&valid, ground_truth_m, labels, width);
    let true_count = truth.iter().filter(|&&t| t).count();
    if true_count < min_true_pixels.max(1) {
        return None;
    }
    let predicted = predicted_edges(scaled_m, width);
    let to_predicted = distance_transform(&predicted, width);
    let to_truth = distance_transform(&truth, width);
    let (mut capped, mut recalled) = (0.0, 0usize);
    for (&t, &d) in truth.iter().zip(&to_predicted) {
        if t {
            capped += d.min(EDGE_CAP_PX);
            recalled += usize::from(d <= EDGE_RECALL_PX);
        }
    }
    let (mut near_sum, mut near_count) = (0.0, 0usize);
    for (&p, &d) in predicted.iter().zip(&to_truth) {
        if p && d <= EDGE_CAP_PX {
            near_sum += d;
            near_count += 1;
        }
    }
    Some(EdgeScores {
        completeness_px: capped / true_count as f64,
        accuracy_px: (near_count > 0).then(|| near_sum / near_count as f64),
        recall: recalled as f64 / true_count as f64,
    })
}

/// The mean over images of one region's abs_rel, with the image count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RegionSummary {
    /// `None` when no image had the region.
    pub abs_rel: Option<f64>,
    pub images: usize,
}

/// Per surface class.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ClassSummary {
    pub room: RegionSummary,
    pub furniture: RegionSummary,
    pub body: RegionSummary,
}

/// Per ground-truth depth band.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct BandSummary {
    pub near: RegionSummary,
    pub mid: RegionSummary,
    pub far: RegionSummary,
}

/// Depth-edge scores averaged over images.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct EdgeSummary {
    pub completeness_px: Option<f64>,
    pub accuracy_px: Option<f64>,
    pub recall: Option<f64>,
    /// Images with enough true edge pixels.
    pub images: usize,
    /// Of those, images with a predicted edge near a true one (the accuracy's count).
    pub accuracy_images: usize,
}

/// Sums of per-image content scores.
#[derive(Clone, Debug, Default)]
pub struct ContentMean {
    classes: [(f64, usize); 3],
    bands: [(f64, usize); 3],
    completeness: f64,
    recall: f64,
    edge_images: usize,
    accuracy: f64,
    accuracy_images: usize,
}

fn mean(sum: f64, count: usize) -> Option<f64> {
    (count > 0).then(|| sum / count as f64)
}

impl ContentMean {
    pub fn add(&mut self, image: &ImageContent) {
        for (total, value) in self.classes.iter_mut().zip(image.classes) {
            if let Some(value) = value {
                total.0 += value;
                total.1 += 1;
            }
        }
        for (total, value) in self.bands.iter_mut().zip(image.bands) {
            if let Some(value) = value {
                total.0 += value;
                total.1 += 1;
            }
        }
        if let Some(edges) = image.edges {
            self.completeness += edges.completeness_px;
            self.recall += edges.recall;
            self.edge_images += 1;
            if let Some(accuracy) = edges.accuracy_px {
                self.accuracy += accuracy;
                self.accuracy_images += 1;
            }
        }
    }

    pub fn classes(&self) -> ClassSummary {
        let [room, furniture, body] = self.classes.map(|(sum, images)| RegionSummary {
            abs_rel: mean(sum, images),
            images,
        });
        ClassSummary {
            room,
            furniture,
            body,
        }
    }

    pub fn bands(&self) -> BandSummary {
        let [near, mid, far] = self.bands.map(|(sum, images)| RegionSummary {
            abs_rel: mean(sum, images),
            images,
        });
        BandSummary { near, mid, far }
    }

    pub fn edges(&self) -> EdgeSummary {
        EdgeSummary {
            completeness_px: mean(self.completeness, self.edge_images),
            accuracy_px: mean(self.accuracy, self.accuracy_images),
            recall: mean(self.recall, self.edge_images),
            images: self.edge_images,
            accuracy_images: self.accuracy_images,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (xorshift) for the brute-force comparisons.
    fn pseudo_random(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn the_distance_transform_matches_brute_force() {
        let mut seed = 0x9e37_79b9_7f4a_7c15;
        for (width, height, share) in [(1, 1, 1.0), (7, 5, 0.1), (13, 9, 0.03), (4, 17, 0.2)] {
            let sites: Vec<bool> = (0..width * height)
                .map(|_| pseudo_random(&mut seed) < share)
                .collect();
            let got = distance_transform(&sites, width);
            for (i, &d) in got.iter().enumerate() {
                let (x, y) = ((i % width) as f64, (i / width) as f64);
                let brute = sites
                    .iter()
                    .enumerate()
                    .filter(|(_, &s)| s)
                    .map(|(j, _)| ((j % width) as f64 - x).hypot((j / width) as f64 - y))
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    (d - brute).abs() < 1e-9,
                    "{width}x{height} at {i}: {d} vs {brute}"
                );
            }
        }
        assert!(distance_transform(&[false; 6], 3)
            .iter()
            .all(|d| d.is_infinite()));
    }

    /// A 12x10 wall at 4 m (label 1) with a pillar at 2 m (label 7) in columns 4..8, every row.
    fn pillar() -> (Vec<f32>, Vec<u16>, usize) {
        let width = 12;
        let mut gt = vec![4.0f32; width * 10];
        let mut labels = vec![1u16; width * 10];
        for (i, (g, l)) in gt.iter_mut().zip(&mut labels).enumerate() {
            if (4..8).contains(&(i % width)) {
                *g = 2.0;
                *l = 7;
            }
        }
        (gt, labels, width)
    }

    /// Predicted edges by the definition, pixel by pixel with explicit neighbours.
    fn brute_predicted_edges(depth: &[f64], width: usize) -> Vec<bool> {
        let height = depth.len() / width;
        let at = |x: i64, y: i64| -> Option<f64> {
            (x >= 0 && y >= 0 && (x as usize) < width && (y as usize) < height)
                .then(|| depth[y as usize * width + x as usize])
                .filter(|d| d.is_finite())
        };
        let gradient = |x: i64, y: i64| -> Option<(f64, f64)> {
            at(x, y)?;
            let diff = |a: Option<f64>, b: Option<f64>| match (a, b) {
                (Some(a), Some(b)) => a.ln() - b.ln(),
                _ => 0.0,
            };
            Some((
                diff(at(x + 1, y), at(x - 1, y)),
                diff(at(x, y + 1), at(x, y - 1)),
            ))
        };
        let magnitude = |x, y| gradient(x, y).map_or(0.0, |(gx, gy): (f64, f64)| gx.hypot(gy));
        (0..depth.len())
            .map(|i| {
                let (x, y) = ((i % width) as i64, (i / width) as i64);
                let Some((gx, gy)) = gradient(x, y) else {
                    return false;
                };
                let m = gx.hypot(gy);
                let (a, b) = if gx.abs() >= gy.abs() {
                    (magnitude(x - 1, y), magnitude(x + 1, y))
                } else {
                    (magnitude(x, y - 1), magnitude(x, y + 1))
                };
                m > edge_jump_log() / 2.0 && m >= a && m >= b
            })
            .collect()
    }

    #[test]
    fn the_edge_detector_matches_its_definition_on_random_depth() {
        let mut seed = 12345;
        let width = 9;
        for _ in 0..20 {
            let depth: Vec<f64> = (0..width * 7)
                .map(|_| {
                    let r = pseudo_random(&mut seed);
                    if r < 0.1 {
                        f64::NAN
                    } else {
                        1.0 + 3.0 * r
                    }
                })
                .collect();
            assert_eq!(
                predicted_edges(&depth, width),
                brute_predicted_edges(&depth, width)
            );
        }
    }

    #[test]
    fn a_perfect_prediction_finds_every_edge_and_a_constant_none() {
        let (gt, labels, width) = pillar();
        let perfect: Vec<f64> = gt.iter().map(|&g| f64::from(g)).collect();
        let valid = vec![true; gt.len()];
        let truth = true_edges(&valid, &gt, &labels, width);
        // Columns 3, 4, 7 and 8, every row.
        assert_eq!(truth.iter().filter(|&&t| t).count(), 4 * 10);
        assert_eq!(predicted_edges(&perfect, width), truth);
        let scores = edge_scores(&perfect, &gt, &labels, width, 10).expect("edges");
        assert!(scores.completeness_px.abs() < 1e-12);
        assert!((scores.recall - 1.0).abs() < 1e-12);
        assert!(scores.accuracy_px.expect("edges near the truth").abs() < 1e-12);
        let constant = vec![3.0; gt.len()];
        let scores = edge_scores(&constant, &gt, &labels, width, 10).expect("edges");
        assert!(scores.recall.abs() < 1e-12);
        assert!((scores.completeness_px - EDGE_CAP_PX).abs() < 1e-12);
        assert_eq!(scores.accuracy_px, None);
        assert!(edge_scores(&perfect, &gt, &labels, width, 41).is_none());
    }

    #[test]
    fn small_steps_and_steps_within_a_label_are_no_true_edges() {
        let (mut gt, mut labels, width) = pillar();
        let valid = vec![true; gt.len()];
        for g in &mut gt {
            if *g < 3.0 {
                *g = 3.8; // 5 %
            }
        }
        assert!(!true_edges(&valid, &gt, &labels, width).contains(&true));
        let (gt, _, _) = pillar();
        labels.fill(1);
        assert!(!true_edges(&valid, &gt, &labels, width).contains(&true));
    }

    #[test]
    fn classes_and_bands_follow_the_label_scheme() {
        use SurfaceClass::{Body, Furniture, Room};
        let classes: Vec<_> = [0, 1, 6, 7, 39_999, 40_000, 59_999, 60_000, 65_535]
            .into_iter()
            .map(SurfaceClass::of)
            .collect();
        assert_eq!(
            classes,
            [
                None,
                Some(Room),
                Some(Room),
                Some(Furniture),
                Some(Furniture),
                Some(Room),
                Some(Room),
                Some(Body),
                Some(Body)
            ]
        );
        assert!(SurfaceClass::is_planar(59_999) && !SurfaceClass::is_planar(60_000));
        let bands: Vec<_> = [0.5, 0.999, 1.0, 3.0, 3.001]
            .into_iter()
            .map(depth_band)
            .collect();
        assert_eq!(bands, [0, 0, 1, 1, 2]);
    }

    #[test]
    fn regions_need_enough_pixels() {
        let (gt, labels, width) = pillar();
        let mut scaled: Vec<f64> = gt.iter().map(|&g| f64::from(g)).collect();
        scaled[0] = 2.0; // a wall pixel at half its depth: abs_rel 0.5
        let content = image_content(&scaled, &gt, Some(&labels), width, 40, 1000);
        // 80 wall pixels, 40 pillar pixels, no body.
        assert_eq!(content.classes[0], Some(0.5 / 80.0));
        assert_eq!(content.classes[1], Some(0.0));
        assert_eq!(content.classes[2], None);
        // Bands: 40 mid (the pillar), 80 far.
        assert_eq!(content.bands, [None, Some(0.0), Some(0.5 / 80.0)]);
        assert_eq!(content.edges, None);
        let without_labels = image_content(&scaled, &gt, None, width, 41, 1);
        assert_eq!(without_labels.classes, [None; 3]);
        assert_eq!(without_labels.bands, [None, None, Some(0.5 / 80.0)]);
    }
}
