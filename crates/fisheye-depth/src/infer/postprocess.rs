//! The network output (sigmoid disparity at network size) to depth at sensor size: depth pixel
//! (u, v) belongs to image pixel (u, v); pixels outside the calibration's valid range, outside a
//! crop, or whose output is not a number are NaN. A camera whose lens is not the student's
//! samples the output through the training camera instead (`Postprocessor::resampled`, `lens`).

use crate::camera::RayTable;

use super::lens::{self, PointTap, OUTSIDE};
use super::preprocess::crop_origin;
use super::resample::{doubling_weights, resize_taps, Tap};
use super::{DepthBounds, FrameFit, InferError, ModelError};

/// What post-processing saw in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PostprocessStats {
    /// Network outputs that were NaN or infinite (their pixels are marked invalid).
    pub non_finite_outputs: usize,
    /// Valid depth pixels written.
    pub valid_pixels: usize,
}

/// Maps disparity to depth at sensor resolution; tables are built once.
#[derive(Clone, Debug)]
pub struct Postprocessor {
    sensor_width: u32,
    sensor_height: u32,
    network_width: u32,
    network_height: u32,
    bounds: DepthBounds,
    mapping: Mapping,
}

/// Where each sensor pixel samples the network output.
#[derive(Clone, Debug)]
enum Mapping {
    /// The inverse of the input's resize or crop: a tap per sensor row and column.
    Separable(Separable),
    /// Lens resampling: a bilinear tap per sensor pixel (`OUTSIDE` for invalid pixels too).
    Gather(Vec<PointTap>),
}

/// The tables of a resize or crop's inverse.
#[derive(Clone, Debug)]
struct Separable {
    /// For each sensor row/column: where it samples the output (`None`: outside a crop).
    rows: Vec<Option<Tap>>,
    columns: Vec<Option<Tap>>,
    /// 0 for a valid sensor pixel, NaN for an invalid one: added to the depth, it makes
    /// the vertical pass branch-free.
    invalid: Vec<f32>,
    /// Per sensor row, where its valid pixels are one run `start..end` (the lens's image
    /// circle): the vertical pass then fills the rest with NaN and reads `zeros` as the
    /// run's mask, which stays in cache, instead of the row's 2.5 KB of `invalid`. `None`:
    /// the row's valid pixels are not one run, and `invalid` is read.
    runs: Vec<Option<(usize, usize)>>,
    /// One sensor row of 0.0.
    zeros: Vec<f32>,
    /// Every network row interpolated to the sensor's columns (network height x sensor
    /// width), once per frame: each output row then blends two of these, so the horizontal
    /// taps are applied once per network row instead of twice per sensor pixel.
    widened: Vec<f32>,
    /// The columns' two weights when they are an exact 2x widening
    /// (`resample::doubling_weights`): the horizontal pass then runs without per-column
    /// taps.
    twice: Option<(f32, f32)>,
}

impl Postprocessor {
    pub fn new(
        sensor_rays: &RayTable,
        network_width: u32,
        network_height: u32,
        fit: FrameFit,
        bounds: DepthBounds,
    ) -> Result<Self, ModelError> {
        let (sw, sh) = (sensor_rays.width(), sensor_rays.height());
        let (rows, columns, twice) = match fit {
            // The inverse of the input resize: sensor pixel u samples the output at
            // (u + 0.5) * network / sensor - 0.5.
            FrameFit::Resize => {
                let columns = resize_taps(network_width, sw);
                let twice = doubling_weights(&columns);
                (
                    resize_taps(network_height, sh)
                        .into_iter()
                        .map(Some)
                        .collect(),
                    columns.into_iter().map(Some).collect(),
                    twice,
                )
            }
            FrameFit::Crop => {
                let (left, top) = crop_origin(sw, sh, network_width, network_height)?;
                let inside = |start: u32, count: u32, sensor: u32| {
                    (0..sensor)
                        .map(|i| {
                            (i >= start && i < start + count).then(|| Tap {
                                first: i - start,
                                second: i - start,
                                second_weight: 0.0,
                            })
                        })
                        .collect::<Vec<_>>()
                };
                (
                    inside(top, network_height, sh),
                    inside(left, network_width, sw),
                    None,
                )
            }
        };
        Ok(Self {
            sensor_width: sw,
            sensor_height: sh,
            network_width,
            network_height,
            bounds,
            mapping: Mapping::Separable(Separable {
                twice,
                rows,
                columns,
                invalid: nan_if_invalid(sensor_rays.valid()),
                runs: sensor_rays
                    .valid()
                    .chunks_exact(sw as usize)
                    .map(valid_run)
                    .collect(),
                zeros: vec![0.0; sw as usize],
                widened: vec![0.0; network_height as usize * sw as usize],
            }),
        })
    }

    /// Depth for the pixels of `sensor_rays`' camera from the output of a network that sees
    /// `network_camera` (the training camera at the network's size): each pixel samples the
    /// output where its ray meets the network's image, NaN where it does not (module `lens`).
    pub fn resampled(
        sensor_rays: &RayTable,
        network_camera: &crate::camera::KannalaBrandt,
        bounds: DepthBounds,
    ) -> Self {
        Self {
            sensor_width: sensor_rays.width(),
            sensor_height: sensor_rays.height(),
            network_width: network_camera.width(),
            network_height: network_camera.height(),
            bounds,
            mapping: Mapping::Gather(lens::point_taps(sensor_rays, network_camera)),
        }
    }

    /// Writes depth (metres up to the model's unknown scale) for `disparity` into `depth`.
    pub fn run(
        &mut self,
        disparity: &[f32],
        depth: &mut [f32],
    ) -> Result<PostprocessStats, InferError> {
        let network_len = self.network_width as usize * self.network_height as usize;
        let sensor_len = self.sensor_width as usize * self.sensor_height as usize;
        if disparity.len() != network_len {
            return Err(InferError::TensorSize {
                what: "network output",
                expected: network_len,
                found: disparity.len(),
            });
        }
        if depth.len() != sensor_len {
            return Err(InferError::TensorSize {
                what: "depth map",
                expected: sensor_len,
                found: depth.len(),
            });
        }
        let mut stats = PostprocessStats {
            non_finite_outputs: disparity.iter().filter(|s| !s.is_finite()).count(),
            valid_pixels: 0,
        };
        let nw = self.network_width as usize;
        let sw = self.sensor_width as usize;
        let DepthBounds { scale, offset } = self.bounds;
        stats.valid_pixels = match &mut self.mapping {
            Mapping::Gather(taps) => gather(taps, disparity, nw, scale, offset, depth),
            Mapping::Separable(tables) => separable(tables, disparity, depth, nw, sw, self.bounds),
        };
        Ok(stats)
    }
}

crate::simd::kernel! {
    /// The resize or crop's inverse: the horizontal pass into `widened`, then the vertical pass
    /// and `D = 1 / (a s + b)` into `depth`; the valid pixels written.
    fn separable(
        tables: &mut Separable,
        disparity: &[f32],
        depth: &mut [f32],
        nw: usize,
        sw: usize,
        bounds: DepthBounds,
    ) -> usize {
        let Separable {
            rows,
            columns,
            invalid,
            runs,
            zeros,
            widened,
            twice,
        } = tables;
        let DepthBounds { scale, offset } = bounds;
        // Horizontal pass: each network row at the sensor's columns (NaN outside a crop).
        for (network_row, widened) in
            disparity.chunks_exact(nw).zip(widened.chunks_exact_mut(sw))
        {
            match *twice {
                Some(weights) => widen_twice(network_row, widened, columns, weights),
                None => widen(network_row, widened, columns),
            }
        }
        // Vertical pass and D = 1 / (a s + b); NaN stays NaN, invalid pixels are NaN.
        let mut valid_pixels = 0;
        for (v, row_tap) in rows.iter().enumerate() {
            let out_row = &mut depth[v * sw..][..sw];
            let Some(row_tap) = row_tap else {
                out_row.fill(f32::NAN);
                continue;
            };
            let top = &widened[row_tap.first as usize * sw..][..sw];
            let bottom = &widened[row_tap.second as usize * sw..][..sw];
            let (start, end, mask) = match runs[v] {
                Some((start, end)) => (start, end, &zeros[start..end]),
                None => (0, sw, &invalid[v * sw..][..sw]),
            };
            out_row[..start].fill(f32::NAN);
            out_row[end..].fill(f32::NAN);
            valid_pixels += vertical_row(
                &mut out_row[start..end],
                &top[start..end],
                &bottom[start..end],
                mask,
                row_tap.second_weight,
                scale,
                offset,
            );
        }
        valid_pixels
    }
}

/// One network row at the sensor's columns through their taps (NaN outside a crop).
#[inline(always)]
fn widen(network_row: &[f32], widened: &mut [f32], columns: &[Option<Tap>]) {
    for (out, column) in widened.iter_mut().zip(columns) {
        *out = match column {
            Some(c) => {
                let (left, right) = (
                    network_row[c.first as usize],
                    network_row[c.second as usize],
                );
                left + c.second_weight * (right - left)
            }
            None => f32::NAN,
        };
    }
}

/// `widen` for an exact 2x widening (`resample::doubling_weights`): the same blends, by position instead of
/// through a tap per column, so the loop has no gathers; the two columns at each edge go
/// through their taps.
#[inline(always)]
fn widen_twice(
    network_row: &[f32],
    widened: &mut [f32],
    columns: &[Option<Tap>],
    (even, odd): (f32, f32),
) {
    let n = network_row.len();
    for (pair, w) in widened[2..2 * n - 2]
        .chunks_exact_mut(2)
        .zip(network_row.windows(3))
    {
        let (left, centre, right) = (w[0], w[1], w[2]);
        pair[0] = left + even * (centre - left);
        pair[1] = centre + odd * (right - centre);
    }
    for u in [0, 1, 2 * n - 2, 2 * n - 1] {
        widen(network_row, &mut widened[u..=u], &columns[u..=u]);
    }
}

crate::simd::kernel! {
    /// The lens-resampled depth: each sensor pixel's bilinear tap into the disparity (`lens`).
    /// Returns the valid pixels written. Two passes: the taps (scalar gathers) write the disparity
    /// into `depth`, then `disparity_to_depth` turns it into depth in vector lanes.
    fn gather(
        taps: &[PointTap],
        disparity: &[f32],
        network_width: usize,
        scale: f32,
        offset: f32,
        depth: &mut [f32],
    ) -> usize {
        for (out, &tap) in depth.iter_mut().zip(taps) {
            *out = if tap.index == OUTSIDE {
                f32::NAN
            } else {
                // Extrapolated at the border (`lens::PointTap`): clamped back to a sigmoid below.
                lens::sample(disparity, network_width, tap)
            };
        }
        disparity_to_depth(depth, scale, offset)
    }
}

/// `D = 1 / (a clamp(s, 0, 1) + b)` in place, NaN where `s` is NaN or the depth is not finite.
/// Returns the valid pixels written. Branch-free over fixed chunks, so it vectorizes.
#[inline(always)]
fn disparity_to_depth(values: &mut [f32], scale: f32, offset: f32) -> usize {
    let pixel = |s: f32| {
        let d = 1.0 / (scale * s.clamp(0.0, 1.0) + offset);
        let keep = d.is_finite();
        (if keep { d } else { f32::NAN }, u32::from(keep))
    };
    let mut counts = [0u32; LANES];
    let mut chunks = values.chunks_exact_mut(LANES);
    for chunk in &mut chunks {
        for k in 0..LANES {
            let (d, keep) = pixel(chunk[k]);
            chunk[k] = d;
            counts[k] += keep;
        }
    }
    let mut valid: usize = counts.iter().map(|&c| c as usize).sum();
    for value in chunks.into_remainder() {
        let (d, keep) = pixel(*value);
        *value = d;
        valid += keep as usize;
    }
    valid
}

/// Where a row's valid pixels are one run `start..end` (`(0, 0)` for none); `None` when they
/// are not.
fn valid_run(row: &[bool]) -> Option<(usize, usize)> {
    let Some(start) = row.iter().position(|&v| v) else {
        return Some((0, 0));
    };
    let end = row.iter().rposition(|&v| v).map_or(start, |last| last + 1);
    row[start..end].iter().all(|&v| v).then_some((start, end))
}

fn nan_if_invalid(valid: &[bool]) -> Vec<f32> {
    valid
        .iter()
        .map(|&v| if v { 0.0 } else { f32::NAN })
        .collect()
}

/// Lanes of the vertical pass: fixed-size chunks the compiler turns into vector instructions.
const LANES: usize = 8;

/// One output row of the vertical pass: `D = 1 / (a s + b)` of the two widened rows blended by
/// `wy`, NaN where the pixel is invalid (`invalid` NaN) or the depth is not finite. Returns the
/// valid pixels written. Branch-free over fixed chunks, so it vectorizes.
#[inline(always)]
fn vertical_row(
    out: &mut [f32],
    top: &[f32],
    bottom: &[f32],
    invalid: &[f32],
    wy: f32,
    scale: f32,
    offset: f32,
) -> usize {
    let pixel = |t: f32, b: f32, m: f32| {
        let d = 1.0 / (scale * (t + wy * (b - t)) + offset) + m;
        let keep = d.is_finite();
        (if keep { d } else { f32::NAN }, u32::from(keep))
    };
    let mut counts = [0u32; LANES];
    let mut chunks = out.chunks_exact_mut(LANES);
    let mut t_chunks = top.chunks_exact(LANES);
    let mut b_chunks = bottom.chunks_exact(LANES);
    let mut m_chunks = invalid.chunks_exact(LANES);
    for (((o, t), b), m) in (&mut chunks)
        .zip(&mut t_chunks)
        .zip(&mut b_chunks)
        .zip(&mut m_chunks)
    {
        for k in 0..LANES {
            let (d, keep) = pixel(t[k], b[k], m[k]);
            o[k] = d;
            counts[k] += keep;
        }
    }
    let mut valid: usize = counts.iter().map(|&c| c as usize).sum();
    for (((o, &t), &b), &m) in chunks
        .into_remainder()
        .iter_mut()
        .zip(t_chunks.remainder())
        .zip(b_chunks.remainder())
        .zip(m_chunks.remainder())
    {
        let (d, keep) = pixel(t, b, m);
        *o = d;
        valid += keep as usize;
    }
    valid
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::KannalaBrandt;
    use crate::config::synthetic_camera_params;

    fn rays() -> RayTable {
        RayTable::new(&KannalaBrandt::new(synthetic_camera_params()).expect("valid"))
    }

    #[test]
    fn constant_disparity_gives_the_bounded_depth_everywhere() {
        let bounds = DepthBounds::from_range(0.1, 100.0);
        let mut post = Postprocessor::new(&rays(), 640, 384, FrameFit::Resize, bounds).expect("ok");
        let mut depth = vec![0.0; 640 * 400];
        for (s, expected) in [(0.0, 100.0), (1.0, 0.1), (0.5, 1.0 / (9.99 * 0.5 + 0.01))] {
            let stats = post.run(&vec![s; 640 * 384], &mut depth).expect("runs");
            assert_eq!(stats.valid_pixels, 640 * 400);
            for d in &depth {
                assert!((d - expected).abs() <= 1e-4 * expected, "{d} vs {expected}");
            }
        }
    }

    #[test]
    fn non_finite_outputs_are_counted_and_invalid() {
        let bounds = DepthBounds::from_range(0.1, 100.0);
        let mut post = Postprocessor::new(&rays(), 640, 384, FrameFit::Crop, bounds).expect("ok");
        let mut disparity = vec![0.5; 640 * 384];
        disparity[0] = f32::NAN;
        let mut depth = vec![0.0; 640 * 400];
        let stats = post.run(&disparity, &mut depth).expect("runs");
        assert_eq!(stats.non_finite_outputs, 1);
        // Crop: the first 8 sensor rows are outside the network's view.
        assert!(depth[..8 * 640].iter().all(|d| d.is_nan()));
        assert!(depth[8 * 640].is_nan(), "the NaN output's pixel");
        assert!(depth[8 * 640 + 1].is_finite());
    }

    fn twice_of(post: &mut Postprocessor) -> &mut Option<(f32, f32)> {
        match &mut post.mapping {
            Mapping::Separable(tables) => &mut tables.twice,
            Mapping::Gather(_) => panic!("not separable"),
        }
    }

    fn runs_of(post: &mut Postprocessor) -> &mut Vec<Option<(usize, usize)>> {
        match &mut post.mapping {
            Mapping::Separable(tables) => &mut tables.runs,
            Mapping::Gather(_) => panic!("not separable"),
        }
    }

    #[test]
    fn valid_runs_are_found_per_row() {
        assert_eq!(valid_run(&[false, true, true, false]), Some((1, 3)));
        assert_eq!(valid_run(&[true, true]), Some((0, 2)));
        assert_eq!(valid_run(&[false, false]), Some((0, 0)));
        assert_eq!(valid_run(&[true, false, true]), None);
        // The synthetic lens: every row's valid pixels are one run.
        let mut post = Postprocessor::new(
            &rays(),
            320,
            192,
            FrameFit::Resize,
            DepthBounds::from_range(0.1, 100.0),
        )
        .expect("ok");
        assert!(runs_of(&mut post).iter().all(Option::is_some));
    }

    #[test]
    fn the_2x_widening_and_the_valid_runs_match_the_taps_and_the_mask_bit_for_bit() {
        let bounds = DepthBounds::from_range(0.1, 100.0);
        let resized = |w, h, fit| Postprocessor::new(&rays(), w, h, fit, bounds).expect("ok");
        let mut post = resized(320, 192, FrameFit::Resize);
        assert_eq!(*twice_of(&mut post), Some((0.75, 0.25)));
        assert_eq!(*twice_of(&mut resized(640, 384, FrameFit::Resize)), None);
        assert_eq!(*twice_of(&mut resized(320, 192, FrameFit::Crop)), None);
        assert_eq!(*twice_of(&mut resized(256, 160, FrameFit::Resize)), None);
        // A disparity with structure at every column, NaNs included.
        let mut disparity: Vec<f32> = (0..320 * 192u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) % 1000) as f32 / 1000.0)
            .collect();
        disparity[5 * 320 + 7] = f32::NAN;
        let mut fast = vec![0.0; 640 * 400];
        let fast_stats = post.run(&disparity, &mut fast).expect("runs");
        // The plain path: the taps of every column and the mask of every pixel.
        *twice_of(&mut post) = None;
        runs_of(&mut post).fill(None);
        let mut plain = vec![0.0; 640 * 400];
        let plain_stats = post.run(&disparity, &mut plain).expect("runs");
        assert_eq!(fast_stats, plain_stats);
        assert!(fast
            .iter()
            .zip(&plain)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn the_vector_copies_give_the_same_bits() {
        let bounds = DepthBounds::from_range(0.1, 100.0);
        let sensor = rays();
        // A training camera that sees wider than the sensor, for the lens-resampled path.
        let mut params = synthetic_camera_params();
        params.fx *= 0.6;
        params.fy *= 0.6;
        let training = KannalaBrandt::new(params)
            .and_then(|camera| camera.resized(320, 192))
            .expect("valid");
        let mut disparity: Vec<f32> = (0..320 * 192u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) % 1000) as f32 / 1000.0)
            .collect();
        disparity[5 * 320 + 7] = f32::NAN;
        disparity[100 * 320 + 160] = f32::INFINITY;
        for (name, mut post) in [
            (
                "2x widening",
                Postprocessor::new(&sensor, 320, 192, FrameFit::Resize, bounds).expect("ok"),
            ),
            (
                "column taps",
                Postprocessor::new(&sensor, 256, 160, FrameFit::Resize, bounds).expect("ok"),
            ),
            (
                "crop",
                Postprocessor::new(&sensor, 320, 192, FrameFit::Crop, bounds).expect("ok"),
            ),
            (
                "lens-resampled",
                Postprocessor::resampled(&sensor, &training, bounds),
            ),
        ] {
            let len = (post.network_width * post.network_height) as usize;
            let disparity = &disparity[..len];
            let mut wide = vec![0.0; 640 * 400];
            let wide_stats = post.run(disparity, &mut wide).expect("runs");
            let mut narrow = vec![0.0; 640 * 400];
            let narrow_stats =
                crate::simd::baseline(|| post.run(disparity, &mut narrow)).expect("runs");
            assert_eq!(wide_stats, narrow_stats, "{name}");
            assert!(
                wide.iter()
                    .zip(&narrow)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{name}"
            );
        }
    }
}
