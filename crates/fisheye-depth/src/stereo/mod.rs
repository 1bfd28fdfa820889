//! Metric scale from a stereo partner (docs/stereo.md): the student's depth is right up to one
//! unknown factor per frame; the partner camera, at a known baseline, fixes it. A plane sweep
//! over log-scale: sparse textured pixels of the camera, at `scale * depth` along their rays,
//! are moved into the partner through both Kannala-Brandt models and the extrinsic, and the scale
//! whose patches agree best (a truncated, mean-removed patch difference, so occlusions and
//! exposure differences weigh little) is the frame's measurement, refined by a parabola.
//! `ScaleFilter` then filters log-scale over time (a random walk, its variance known) and keeps
//! the last good scale, flagged, when a measurement is missing or unsure; `ScaleTracker` applies
//! it to a camera's depth frame after frame.
//!
//! Everything per frame works in buffers sized at construction: nothing is allocated per frame.

mod filter;
mod tracker;

pub use filter::{FilterSettings, ScaleFilter, ScaleState};
pub use fisheye_depth_wire::ScaleSource;
pub use tracker::{ScaleTracker, StereoReport};

use fisheye_depth_wire::DepthKind;
use glam::{DAffine3, DVec2, DVec3};

use crate::calibration::RigCamera;
use crate::camera::{KannalaBrandt, RayTable};

/// How the sweep samples and scores.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepSettings {
    /// Candidate scales span `min_scale..=max_scale` (log-spaced).
    pub min_scale: f64,
    pub max_scale: f64,
    /// Coarse candidates over the whole span, then as many fine ones around the best.
    pub coarse_steps: usize,
    pub fine_steps: usize,
    /// Sample pixels lie on a grid of this pitch.
    pub grid_px: u32,
    /// A sample pixel needs at least this intensity gradient (grey levels per pixel).
    pub min_gradient: f32,
    /// Weigh the samples so that their depths are distributed like the whole view's: textured
    /// pixels crowd at some depths (posters on the far wall, the edges of near furniture), and
    /// where the student's depth is off by a depth-dependent factor, their scale is not the one
    /// that fits the view's median pixel.
    pub balance_depths: bool,
    /// A patch difference is truncated at this (grey levels, mean over the patch).
    pub truncation: f32,
    /// At most this many sample pixels per frame (evenly thinned out over the view).
    pub max_points: usize,
    /// A frame with fewer usable points gives no measurement.
    pub min_points: usize,
    /// What the depth maps measured hold: z along the optical axis or range along the ray.
    pub depth_kind: DepthKind,
}

impl Default for SweepSettings {
    fn default() -> Self {
        Self {
            min_scale: 0.1,
            max_scale: 10.0,
            coarse_steps: 32,
            fine_steps: 12,
            grid_px: 6,
            min_gradient: 10.0,
            balance_depths: true,
            truncation: 20.0,
            max_points: 600,
            min_points: 40,
            depth_kind: DepthKind::Z,
        }
    }
}

/// One frame's measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScaleMeasurement {
    /// Metric depth = `scale` x the student's depth.
    pub scale: f64,
    /// 0..1: how much better the best scale agrees than its best rival away from it
    /// (`1 - best / rival`).
    pub confidence: f64,
    /// Sample points behind it.
    pub points: usize,
    /// The standard deviation of ln(scale) the cost curve's width implies.
    pub log_sigma: f64,
}

/// Why a pair of cameras cannot give a scale.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StereoError {
    #[error(
        "the cameras do not overlap: {seen:.1} % of the first camera's view lands in the \
         partner's image at 2 m (expected at least {min:.0} %)"
    )]
    NoOverlap { seen: f64, min: f64 },
    #[error("the baseline is {found_m} m (expected 0.01..=1 m between the two cameras' centres)")]
    Baseline { found_m: f64 },
    #[error("camera `{camera}` has no pose in the body frame (`body-from-camera`)")]
    NoPose { camera: String },
    #[error("bad sweep setting {field}: {expected}")]
    Setting {
        field: &'static str,
        expected: &'static str,
    },
}

/// Coarse candidates within this many steps of the best are its own minimum, not rivals.
const RIVAL_STEPS: usize = 3;

/// The depth bins of `balance_depths`: ln(depth) over 0.1..100 m in steps of ln(1000) / 24 (a
/// third more depth per bin).
const DEPTH_BINS: usize = 24;
const BIN_MIN_DEPTH_M: f32 = 0.1;
const BIN_RANGE_LN: f32 = 6.907_755; // ln(1000)
/// A sample's balancing weight is kept within this factor of 1 either way, so that a bin with a
/// single sample does not decide the frame.
const MAX_WEIGHT: f64 = 10.0;

/// The least share of the view that must reach the partner for a scale to be estimated.
const MIN_OVERLAP_PERCENT: f64 = 5.0;

/// A textured sample pixel of the first camera.
#[derive(Clone, Copy, Debug)]
struct Sample {
    index: usize,
    ray: DVec3,
    /// The mean-removed 3x3 patch around the pixel.
    patch: [f32; 9],
    /// Its depth bin and its weight in the cost (`balance_depths`; 1 without).
    bin: usize,
    weight: f64,
}

/// The plane sweep of one camera pair.
pub struct StereoScale {
    camera: KannalaBrandt,
    partner: KannalaBrandt,
    partner_from_camera: DAffine3,
    settings: SweepSettings,
    /// Grid pixels inside the image margin with a valid ray: (index, ray).
    grid: Vec<(usize, DVec3)>,
    samples: Vec<Sample>,
    /// The sum of the samples' weights.
    weight_sum: f64,
    costs: Vec<f64>,
}

/// What a stereo pair needs beyond the cameras: how far apart in time two frames may be to
/// pair, the sweep and the filter (config `[stereo]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairSettings {
    pub max_pair_gap_ns: u64,
    pub sweep: SweepSettings,
    pub filter: FilterSettings,
}

impl Default for PairSettings {
    fn default() -> Self {
        Self {
            max_pair_gap_ns: 5_000_000,
            sweep: SweepSettings::default(),
            filter: FilterSettings::default(),
        }
    }
}

impl StereoScale {
    /// The sweep of `camera` against `partner` from their poses in the body frame.
    pub fn for_pair(
        camera: &RigCamera,
        partner: &RigCamera,
        settings: SweepSettings,
    ) -> Result<Self, StereoError> {
        let pose = |c: &RigCamera| {
            c.body_from_camera.ok_or_else(|| StereoError::NoPose {
                camera: c.name.clone(),
            })
        };
        let partner_from_camera = pose(partner)?.inverse() * pose(camera)?;
        Self::new(&camera.model, &partner.model, partner_from_camera, settings)
    }

    /// The sweep for `camera` against `partner`, `partner_from_camera` mapping points of the
    /// camera's frame into the partner's. Refused when the baseline is implausible or when the
    /// cameras do not overlap.
    pub fn new(
        camera: &KannalaBrandt,
        partner: &KannalaBrandt,
        partner_from_camera: DAffine3,
        settings: SweepSettings,
    ) -> Result<Self, StereoError> {
        if !(settings.min_scale > 0.0 && settings.max_scale > settings.min_scale) {
            return Err(StereoError::Setting {
                field: "min_scale, max_scale",
                expected: "0 < min_scale < max_scale",
            });
        }
        if settings.coarse_steps < 3 || settings.fine_steps < 3 || settings.grid_px == 0 {
            return Err(StereoError::Setting {
                field: "coarse_steps, fine_steps, grid_px",
                expected: "at least 3 steps each and a grid pitch of 1 or more",
            });
        }
        let baseline = partner_from_camera.translation.length();
        if !(0.01..=1.0).contains(&baseline) {
            return Err(StereoError::Baseline { found_m: baseline });
        }
        let rays = RayTable::new(camera);
        let (width, height) = (camera.width(), camera.height());
        let mut grid = Vec::new();
        let mut reaching = 0usize;
        for v in (2..height.saturating_sub(2)).step_by(settings.grid_px as usize) {
            for u in (2..width.saturating_sub(2)).step_by(settings.grid_px as usize) {
                let index = v as usize * width as usize + u as usize;
                if !rays.valid()[index] {
                    continue;
                }
                let r = rays.unit_rays()[index];
                let ray = DVec3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
                let in_partner = partner_from_camera.transform_point3(ray * 2.0);
                if inside_patch(partner, partner.project(in_partner)) {
                    reaching += 1;
                }
                grid.push((index, ray));
            }
        }
        let seen = 100.0 * reaching as f64 / grid.len().max(1) as f64;
        if seen < MIN_OVERLAP_PERCENT {
            return Err(StereoError::NoOverlap {
                seen,
                min: MIN_OVERLAP_PERCENT,
            });
        }
        Ok(Self {
            camera: *camera,
            partner: *partner,
            partner_from_camera,
            settings,
            samples: Vec::with_capacity(grid.len()),
            weight_sum: 0.0,
            grid,
            costs: vec![0.0; settings.coarse_steps.max(settings.fine_steps)],
        })
    }

    /// The scale that makes `depth` (the student's depth of `frame`, the camera's image, both
    /// row-major at its size) agree with `partner_frame`. `None` when a buffer is not of its
    /// camera's size (the caller checks sizes once, at open) or too few textured points with a
    /// depth exist; an unsure measurement comes back with a low confidence.
    pub fn measure(
        &mut self,
        depth: &[f32],
        frame: &[u8],
        partner_frame: &[u8],
    ) -> Option<ScaleMeasurement> {
        let (width, height) = (self.camera.width() as usize, self.camera.height() as usize);
        let partner_len = self.partner.width() as usize * self.partner.height() as usize;
        if depth.len() != width * height || frame.len() != width * height {
            return None;
        }
        if partner_frame.len() != partner_len {
            return None;
        }
        self.select_samples(depth, frame, width);
        if self.samples.len() < self.settings.min_points {
            return None;
        }
        let s = self.settings;
        let (lo, hi) = (s.min_scale.ln(), s.max_scale.ln());
        let coarse_step = (hi - lo) / (s.coarse_steps - 1) as f64;
        let coarse = self.sweep(depth, partner_frame, lo, coarse_step, s.coarse_steps);
        // The best cost away from the minimum (more than `RIVAL_STEPS` coarse steps off): a
        // clear minimum stands out from its rivals, a wrong extrinsic or a blank view does not.
        let rival = self.costs[..s.coarse_steps]
            .iter()
            .enumerate()
            .filter(|(i, _)| i.abs_diff(coarse.0) > RIVAL_STEPS)
            .map(|(_, &c)| c)
            .fold(f64::INFINITY, f64::min);
        let best_coarse = lo + coarse.0 as f64 * coarse_step;
        // Fine candidates over two coarse steps either side of the best.
        let fine_lo = best_coarse - 2.0 * coarse_step;
        let fine_step = 4.0 * coarse_step / (s.fine_steps - 1) as f64;
        let (best, best_cost) = self.sweep(depth, partner_frame, fine_lo, fine_step, s.fine_steps);
        let (offset, curvature) = parabola(&self.costs[..s.fine_steps], best);
        let log_scale = fine_lo + (best as f64 + offset) * fine_step;
        let confidence = if rival.is_finite() && rival > 0.0 {
            (1.0 - best_cost.min(coarse.1) / rival).clamp(0.0, 1.0)
        } else {
            0.0
        };
        // The cost's curvature in ln(scale) units; a flat curve is an unsure one.
        let curvature_log = curvature / (fine_step * fine_step);
        let log_sigma = if curvature_log > 0.0 {
            (best_cost.max(1e-3) / curvature_log).sqrt()
                / (self.samples.len() as f64).sqrt().max(1.0)
        } else {
            f64::INFINITY
        };
        Some(ScaleMeasurement {
            scale: log_scale.exp(),
            confidence,
            points: self.samples.len(),
            log_sigma,
        })
    }

    /// Grid pixels with a finite depth and enough texture, with their patches and weights.
    fn select_samples(&mut self, depth: &[f32], frame: &[u8], width: usize) {
        self.samples.clear();
        let mut view = [0u32; DEPTH_BINS];
        for &(index, ray) in &self.grid {
            let d = depth[index];
            if !(d.is_finite() && d > 0.0) {
                continue;
            }
            let bin = depth_bin(d);
            view[bin] += 1;
            let at = |i: usize| f32::from(frame[i]);
            let gx = at(index + 1) - at(index - 1);
            let gy = at(index + width) - at(index - width);
            if 0.5 * gx.hypot(gy) < self.settings.min_gradient {
                continue;
            }
            let mut patch = [0.0f32; 9];
            for (k, value) in patch.iter_mut().enumerate() {
                let (du, dv) = (k % 3, k / 3);
                *value = at(index + dv * width + du - width - 1);
            }
            remove_mean(&mut patch);
            self.samples.push(Sample {
                index,
                ray,
                patch,
                bin,
                weight: 1.0,
            });
        }
        // Too many: every k-th, so the kept ones still cover the whole view.
        let keep_every = self.samples.len().div_ceil(self.settings.max_points.max(1));
        if keep_every > 1 {
            let mut k = 0;
            self.samples.retain(|_| {
                k += 1;
                (k - 1) % keep_every == 0
            });
        }
        self.weight_sum = self.samples.len() as f64;
        if self.settings.balance_depths && !self.samples.is_empty() {
            let mut sampled = [0u32; DEPTH_BINS];
            for sample in &self.samples {
                sampled[sample.bin] += 1;
            }
            // A bin's share of the view over its share of the samples.
            let view_total = f64::from(view.iter().sum::<u32>());
            let sample_total = self.samples.len() as f64;
            self.weight_sum = 0.0;
            for sample in &mut self.samples {
                let share = f64::from(view[sample.bin]) / view_total;
                let sampled_share = f64::from(sampled[sample.bin]) / sample_total;
                sample.weight = (share / sampled_share).clamp(1.0 / MAX_WEIGHT, MAX_WEIGHT);
                self.weight_sum += sample.weight;
            }
        }
    }

    /// Scores `steps` candidates ln(scale) = lo + i step into `self.costs`; the best index and
    /// its cost.
    fn sweep(
        &mut self,
        depth: &[f32],
        partner_frame: &[u8],
        lo: f64,
        step: f64,
        steps: usize,
    ) -> (usize, f64) {
        let partner_width = self.partner.width() as usize;
        let truncation = f64::from(self.settings.truncation);
        let mut best = (0, f64::INFINITY);
        for i in 0..steps {
            let scale = (lo + i as f64 * step).exp();
            let mut total = 0.0;
            for sample in &self.samples {
                // z-depth along a unit ray: the point is ray * z / ray.z; range: ray * range.
                let d = f64::from(depth[sample.index]) * scale;
                let point = match self.settings.depth_kind {
                    DepthKind::Z => sample.ray * (d / sample.ray.z),
                    DepthKind::Range => sample.ray * d,
                };
                let pixel = self
                    .partner
                    .project(self.partner_from_camera.transform_point3(point));
                total += sample.weight
                    * match pixel.filter(|p| inside_patch(&self.partner, Some(*p))) {
                        Some(p) => f64::from(patch_difference(
                            partner_frame,
                            partner_width,
                            p,
                            &sample.patch,
                        ))
                        .min(truncation),
                        None => truncation,
                    };
            }
            let cost = total / self.weight_sum;
            self.costs[i] = cost;
            if cost < best.1 {
                best = (i, cost);
            }
        }
        best
    }
}

/// The `balance_depths` bin of a positive depth.
fn depth_bin(depth_m: f32) -> usize {
    let t = (depth_m / BIN_MIN_DEPTH_M).ln() / BIN_RANGE_LN * DEPTH_BINS as f32;
    (t.max(0.0) as usize).min(DEPTH_BINS - 1)
}

/// Whether a 3x3 patch around `pixel` lies inside the image and its valid range.
fn inside_patch(camera: &KannalaBrandt, pixel: Option<DVec2>) -> bool {
    let Some(p) = pixel else { return false };
    let (w, h) = (f64::from(camera.width()), f64::from(camera.height()));
    p.x >= 1.0 && p.y >= 1.0 && p.x < w - 2.0 && p.y < h - 2.0 && camera.is_valid_pixel(p)
}

fn remove_mean(patch: &mut [f32; 9]) {
    let mean = patch.iter().sum::<f32>() / 9.0;
    for value in patch.iter_mut() {
        *value -= mean;
    }
}

/// The mean absolute difference of the mean-removed 3x3 patch of `image` around `pixel`
/// (bilinear) against `reference`.
fn patch_difference(image: &[u8], width: usize, pixel: DVec2, reference: &[f32; 9]) -> f32 {
    let (x0, y0) = (pixel.x.floor(), pixel.y.floor());
    let (fx, fy) = ((pixel.x - x0) as f32, (pixel.y - y0) as f32);
    let (x0, y0) = (x0 as usize, y0 as usize);
    let mut patch = [0.0f32; 9];
    for (k, value) in patch.iter_mut().enumerate() {
        let (u, v) = (x0 + k % 3 - 1, y0 + k / 3 - 1);
        let at = |u: usize, v: usize| f32::from(image[v * width + u]);
        let top = at(u, v) + fx * (at(u + 1, v) - at(u, v));
        let bottom = at(u, v + 1) + fx * (at(u + 1, v + 1) - at(u, v + 1));
        *value = top + fy * (bottom - top);
    }
    remove_mean(&mut patch);
    patch
        .iter()
        .zip(reference)
        .map(|(a, b)| (a - b).abs())
        .sum::<f32>()
        / 9.0
}

/// Sub-step offset of the minimum at `best` (-0.5..0.5) and the curve's second difference.
fn parabola(costs: &[f64], best: usize) -> (f64, f64) {
    if best == 0 || best + 1 >= costs.len() {
        return (0.0, 0.0);
    }
    let (a, b, c) = (costs[best - 1], costs[best], costs[best + 1]);
    let curvature = a - 2.0 * b + c;
    if curvature <= 0.0 {
        return (0.0, 0.0);
    }
    ((0.5 * (a - c) / curvature).clamp(-0.5, 0.5), curvature)
}
