//! Canonical-lens resampling (docs/lenses.md): a student learns the lens it was trained on, so a
//! camera with another lens is shown to it through that lens. The frame is resampled into the
//! training camera's image (at the network's size) through the rays the two cameras share, the
//! network runs there, and its depth is resampled back onto the running camera's pixels.
//!
//! Both cameras are placed at the same centre with the same axes (the training camera is a
//! virtual lens on the running one), so a running pixel and the training-image point it samples
//! look along the same ray. The distance along that ray (range) is the same in both images, and so
//! is z = range cos(theta), theta being the ray's angle to the shared optical axis: the z <-> range
//! conversions through each camera's ray cancel at the sample point, and the depth value carries
//! over as it is. Only the interpolation between the four neighbours differs, and it is done on
//! the network's disparity, as the plain post-processing does. Pixels the training camera does
//! not see are NaN in the depth; frame pixels it sees but the running camera does not are black,
//! like the dark border of a fisheye image.
//!
//! The tables are built once per camera from the cameras' `RayTable`s and `project`, in f64.

use glam::DVec3;

use crate::camera::{KannalaBrandt, KannalaBrandtParams, RayTable};

use super::contract::ModelSignature;
use super::{ModelError, ModelSettings};

/// The metadata key of a student's training camera: the Kannala-Brandt intrinsics and image size
/// of the frames it was trained on, as JSON (`{"model": "kannala-brandt", "fx": .., "fy": ..,
/// "cx": .., "cy": .., "k": [k1, k2, k3, k4], "width": .., "height": ..}`).
pub const TRAINING_CAMERA_KEY: &str = "training_camera";

/// Where a destination pixel samples a source image bilinearly: the top-left source pixel of the
/// four and the weights of the right column and the bottom row (-0.5..=1.5: within half a pixel
/// of the border the two border pixels are extrapolated). `index == OUTSIDE`: the source does not
/// see the pixel's ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointTap {
    pub index: u32,
    pub wx: f32,
    pub wy: f32,
}

/// The `PointTap::index` of a pixel whose ray the source camera does not see.
pub const OUTSIDE: u32 = u32::MAX;

/// Relative difference under which two cameras' intrinsics count as the same.
const SAME_CAMERA_TOLERANCE: f64 = 1e-9;

/// For every pixel of `destination` (its rays, row-major), where the same ray meets `source`'s
/// image: inside the image and the calibration's valid range, or `OUTSIDE` (also for every
/// pixel of a source under 2x2, which has no four neighbours). An invalid destination pixel is
/// `OUTSIDE`.
pub fn point_taps(destination: &RayTable, source: &KannalaBrandt) -> Vec<PointTap> {
    let (width, height) = (source.width(), source.height());
    let degenerate = width < 2 || height < 2;
    let outside = PointTap {
        index: OUTSIDE,
        wx: 0.0,
        wy: 0.0,
    };
    destination
        .unit_rays()
        .iter()
        .zip(destination.valid())
        .map(|(ray, &valid)| {
            if !valid || degenerate {
                return outside;
            }
            let ray = DVec3::new(f64::from(ray[0]), f64::from(ray[1]), f64::from(ray[2]));
            match source.project(ray) {
                Some(pixel) if source.is_valid_pixel(pixel) => {
                    let (x0, wx) = neighbour(pixel.x, width);
                    let (y0, wy) = neighbour(pixel.y, height);
                    PointTap {
                        index: y0 * width + x0,
                        wx,
                        wy,
                    }
                }
                _ => outside,
            }
        })
        .collect()
}

/// The first of the two neighbours of `position` in `0..size` and the weight of the second. In
/// the half pixel beyond the first or the last pixel centre the weight leaves 0..=1: the two
/// border pixels are extrapolated linearly rather than clamped, so a smooth depth stays right up
/// to the image's edge.
fn neighbour(position: f64, size: u32) -> (u32, f32) {
    let last = f64::from(size.saturating_sub(1));
    let first = position.floor().clamp(0.0, (last - 1.0).max(0.0));
    (first as u32, (position - first).clamp(-0.5, 1.5) as f32)
}

/// Bilinear sample of `source` (row-major, `width` wide) at `tap`, which must come from
/// [`point_taps`] for this source and not be `OUTSIDE` (its four pixels are then inside).
#[inline(always)]
pub fn sample(source: &[f32], width: usize, tap: PointTap) -> f32 {
    let i = tap.index as usize;
    let (top, bottom) = (&source[i..i + 2], &source[i + width..i + width + 2]);
    blend([top[0], top[1], bottom[0], bottom[1]], tap.wx, tap.wy)
}

/// The bilinear blend of a tap's four pixels (top left, top right, bottom left, bottom right)
/// at its weights: every sampler here uses this one arithmetic, so batched and per-pixel
/// samplers agree bit for bit.
#[inline(always)]
pub fn blend([a, b, c, d]: [f32; 4], wx: f32, wy: f32) -> f32 {
    let upper = a + wx * (b - a);
    let lower = c + wx * (d - c);
    upper + wy * (lower - upper)
}

/// Bilinear sample of an 8-bit `source` at `tap` (as [`sample`]), kept in 0..=255.
#[inline]
pub fn sample_u8(source: &[u8], width: usize, tap: PointTap) -> f32 {
    let i = tap.index as usize;
    let (top, bottom) = (&source[i..i + 2], &source[i + width..i + width + 2]);
    let corners = [top[0], top[1], bottom[0], bottom[1]].map(f32::from);
    blend(corners, tap.wx, tap.wy).clamp(0.0, 255.0)
}

/// The training camera of a model file, from its `training_camera` metadata: `None` when the
/// file records none, an error when what it records is not a valid camera.
pub fn training_camera_of(
    signature: &ModelSignature,
    path: &std::path::Path,
) -> Result<Option<KannalaBrandt>, ModelError> {
    let Some(text) = &signature.training_camera else {
        return Ok(None);
    };
    let problem = |problem: String| ModelError::Contract {
        path: path.to_owned(),
        problem: format!("its `{TRAINING_CAMERA_KEY}` metadata is not a camera: {problem}"),
        found: text.chars().take(200).collect(),
        expected:
            "JSON with model \"kannala-brandt\", fx, fy, cx, cy, k (4 values), width and height"
                .to_owned(),
    };
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| problem(e.to_string()))?;
    match value.get("model").and_then(serde_json::Value::as_str) {
        Some("kannala-brandt") => {}
        other => return Err(problem(format!("model is {other:?}"))),
    }
    let params: KannalaBrandtParams =
        serde_json::from_value(value).map_err(|e| problem(e.to_string()))?;
    KannalaBrandt::new(params)
        .map(Some)
        .map_err(|e| problem(e.to_string()))
}

/// Whether two cameras have the same image size and intrinsics (within rounding).
pub fn same_camera(a: &KannalaBrandt, b: &KannalaBrandt) -> bool {
    let (a, b) = (a.params(), b.params());
    let close =
        |x: f64, y: f64| (x - y).abs() <= SAME_CAMERA_TOLERANCE * x.abs().max(y.abs()).max(1.0);
    a.width == b.width
        && a.height == b.height
        && close(a.fx, b.fx)
        && close(a.fy, b.fy)
        && close(a.cx, b.cx)
        && close(a.cy, b.cy)
        && a.k.iter().zip(&b.k).all(|(&x, &y)| close(x, y))
}

/// Why a camera runs through its own lens or the student's (the start-up log line says it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LensChoice {
    /// The camera is the one the student was trained on.
    Same,
    /// The camera differs and is resampled into the training camera.
    Resampled,
    /// The camera differs, but `model.lens-resampling = false`.
    Disabled,
    /// The model records no training camera.
    Unknown,
}

/// The training camera `camera`'s frames are resampled into, or `None` when they run as they
/// are, with the reason; logs which.
pub fn choose_lens(
    camera: &KannalaBrandt,
    settings: &ModelSettings,
) -> Result<(Option<KannalaBrandt>, LensChoice), ModelError> {
    let signature = ModelSignature::read(&settings.path)?;
    let Some(training) = training_camera_of(&signature, &settings.path)? else {
        tracing::warn!(
            model = %settings.path.display(),
            "the model records no training camera (`{TRAINING_CAMERA_KEY}` metadata): frames run \
             through this camera's own lens, and depth is worse where the lens differs from the \
             student's"
        );
        return Ok((None, LensChoice::Unknown));
    };
    let p = training.params();
    let training_text = format!(
        "{}x{} fx {:.1} fy {:.1} cx {:.1} cy {:.1}",
        p.width, p.height, p.fx, p.fy, p.cx, p.cy
    );
    if same_camera(camera, &training) {
        tracing::info!(training = %training_text, "lens resampling off: the camera is the student's training camera");
        return Ok((None, LensChoice::Same));
    }
    let c = camera.params();
    let camera_text = format!(
        "{}x{} fx {:.1} fy {:.1} cx {:.1} cy {:.1}",
        c.width, c.height, c.fx, c.fy, c.cx, c.cy
    );
    if !settings.lens_resampling {
        tracing::warn!(
            camera = %camera_text,
            training = %training_text,
            "lens resampling off (model.lens-resampling = false): the camera differs from the \
             student's training camera, and depth is worse for it"
        );
        return Ok((None, LensChoice::Disabled));
    }
    tracing::info!(
        camera = %camera_text,
        training = %training_text,
        "lens resampling on: frames are resampled into the student's training camera and its depth back"
    );
    Ok((Some(training), LensChoice::Resampled))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::synthetic_camera_params;

    fn default_lens() -> KannalaBrandt {
        KannalaBrandt::new(synthetic_camera_params()).expect("valid")
    }

    fn wide_lens() -> KannalaBrandt {
        // The TUM VI lens (configs/tum-vi-512.toml).
        KannalaBrandt::new(KannalaBrandtParams {
            fx: 190.978,
            fy: 190.973,
            cx: 254.932,
            cy: 256.897,
            k: [0.003_482, 0.000_715, -0.002_053, 0.000_203],
            width: 512,
            height: 512,
        })
        .expect("valid")
    }

    #[test]
    fn the_same_camera_maps_every_pixel_onto_itself() {
        let camera = default_lens();
        let taps = point_taps(&RayTable::new(&camera), &camera);
        let width = camera.width() as usize;
        for (i, tap) in taps.iter().enumerate() {
            assert_ne!(tap.index, OUTSIDE, "pixel {i}");
            let (x, y) = (tap.index as usize % width, tap.index as usize / width);
            assert!((-0.5..=1.5).contains(&tap.wx) && (-0.5..=1.5).contains(&tap.wy));
            let got = (x as f32 + tap.wx, y as f32 + tap.wy);
            let expected = ((i % width) as f32, (i / width) as f32);
            assert!(
                (got.0 - expected.0).abs() < 2e-3 && (got.1 - expected.1).abs() < 2e-3,
                "pixel {i}: {got:?} vs {expected:?}"
            );
        }
    }

    #[test]
    fn a_narrower_lens_leaves_the_wide_lens_border_outside() {
        let (wide, narrow) = (wide_lens(), default_lens());
        let taps = point_taps(&RayTable::new(&wide), &narrow);
        // The wide lens's centre is seen by the narrow one, its corners (past 90 degrees) are not.
        let centre = 256 * 512 + 255;
        assert_ne!(taps[centre].index, OUTSIDE);
        assert_eq!(taps[0].index, OUTSIDE);
        let seen = taps.iter().filter(|t| t.index != OUTSIDE).count();
        assert!(seen > 20_000 && seen < 512 * 512 / 2, "{seen}");
    }

    #[test]
    fn metadata_reads_back_and_bad_metadata_is_a_contract_error() {
        let mut signature = empty_signature();
        let p = synthetic_camera_params();
        signature.training_camera = Some(format!(
            r#"{{"model": "kannala-brandt", "fx": {}, "fy": {}, "cx": {}, "cy": {}, "k": [{}, {}, {}, {}], "width": {}, "height": {}}}"#,
            p.fx, p.fy, p.cx, p.cy, p.k[0], p.k[1], p.k[2], p.k[3], p.width, p.height
        ));
        let path = std::path::Path::new("m.onnx");
        let camera = training_camera_of(&signature, path)
            .expect("valid")
            .expect("some");
        assert!(same_camera(&camera, &default_lens()));
        for bad in [
            "not json",
            r#"{"model": "pinhole", "fx": 1}"#,
            r#"{"model": "kannala-brandt", "fx": 294.0}"#,
            r#"{"model": "kannala-brandt", "fx": -1, "fy": 1, "cx": 1, "cy": 1, "k": [0,0,0,0], "width": 64, "height": 64}"#,
        ] {
            signature.training_camera = Some(bad.to_owned());
            let error = training_camera_of(&signature, path).expect_err(bad);
            let text = error.to_string();
            assert!(
                text.contains("m.onnx") && text.contains(TRAINING_CAMERA_KEY),
                "{text}"
            );
        }
        signature.training_camera = None;
        assert!(training_camera_of(&signature, path)
            .expect("none")
            .is_none());
    }

    fn empty_signature() -> ModelSignature {
        ModelSignature {
            opset: None,
            doc: String::new(),
            inputs: Vec::new(),
            outputs: Vec::new(),
            trained_size: None,
            source_sha256: None,
            training_camera: None,
        }
    }

    #[test]
    fn sampling_is_bilinear() {
        let source: Vec<f32> = (0..12).map(|v| v as f32).collect(); // 4 wide, 3 high
        let tap = PointTap {
            index: 5,
            wx: 0.25,
            wy: 0.5,
        };
        // (1.25, 1.5): 5 + 0.25 + 0.5 * 4.
        assert!((sample(&source, 4, tap) - 7.25).abs() < 1e-6);
        let bytes: Vec<u8> = (0..12).map(|v| v * 10).collect();
        assert!((sample_u8(&bytes, 4, tap) - 72.5).abs() < 1e-4);
    }
}
