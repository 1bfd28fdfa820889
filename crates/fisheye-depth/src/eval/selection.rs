//! Which quantity is scored and where (docs/eval.md, "Wide lenses"): ground truth and
//! predictions are z-depth maps; `range` scores the distance along each pixel's ray instead,
//! which stays an ordinary distance up to and past 90 degrees of incidence, where z-depth goes to
//! 0 and turns negative. Pixels past `max_angle_deg`, and ground truth under the floor, are left
//! out, so no relative error divides by a depth near 0.

use crate::camera::RayTable;
use crate::infer::DepthKind;

/// Below this |cos(theta)| a z-depth is not turned into a range (the ray is within 0.06 degrees
/// of perpendicular to the axis, where z carries no distance).
const MIN_COS_THETA: f64 = 1e-3;

/// What an evaluation scores.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Selection {
    pub depth_kind: DepthKind,
    /// Pixels whose ray is further than this from the optical axis are not scored.
    pub max_angle_deg: f64,
    /// Ground truth (of the scored kind) at or under this is not scored.
    pub min_depth_m: f64,
}

impl Selection {
    /// Turns a ground-truth and a predicted z-depth map (row-major at the ray table's size) into
    /// the scored kind in place; pixels that are not scored get a NaN ground truth.
    pub fn apply(&self, ground_truth: &mut [f32], prediction: &mut [f32], rays: &RayTable) {
        let min_cos = self.max_angle_deg.to_radians().cos();
        for ((gt, pred), (ray, &valid)) in ground_truth
            .iter_mut()
            .zip(prediction.iter_mut())
            .zip(rays.unit_rays().iter().zip(rays.valid()))
        {
            let cos = f64::from(ray[2]);
            // cos(theta) falls with theta on 0..180 degrees: theta <= max iff cos >= cos(max).
            if !valid || cos < min_cos - 1e-12 {
                *gt = f32::NAN;
                continue;
            }
            if self.depth_kind == DepthKind::Range {
                if cos.abs() < MIN_COS_THETA {
                    *gt = f32::NAN;
                    continue;
                }
                *gt = (f64::from(*gt) / cos) as f32;
                *pred = (f64::from(*pred) / cos) as f32;
            }
            // NaN ground truth stays unscored too.
            if f64::from(*gt).is_nan() || f64::from(*gt) <= self.min_depth_m {
                *gt = f32::NAN;
            }
        }
    }

    /// The rays that turn a scored depth into a point: unit rays for range, z = 1 rays for z.
    pub fn point_rays<'a>(&self, rays: &'a RayTable) -> &'a [[f32; 3]] {
        match self.depth_kind {
            DepthKind::Range => rays.unit_rays(),
            DepthKind::Z => rays.z_plane_rays(),
        }
    }
}

impl Default for Selection {
    /// Range over the whole lens, above 5 cm: sane for lenses up to and past 180 degrees.
    fn default() -> Self {
        Self {
            depth_kind: DepthKind::Range,
            max_angle_deg: 180.0,
            min_depth_m: 0.05,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{KannalaBrandt, KannalaBrandtParams};

    /// A 195-degree equidistant lens on a 64x64 image.
    fn wide_rays() -> RayTable {
        RayTable::new(
            &KannalaBrandt::new(KannalaBrandtParams {
                fx: 19.0,
                fy: 19.0,
                cx: 31.5,
                cy: 31.5,
                k: [0.0; 4],
                width: 64,
                height: 64,
            })
            .expect("valid"),
        )
    }

    #[test]
    fn range_is_z_over_cos_and_the_angle_cut_holds() {
        let rays = wide_rays();
        let n = 64 * 64;
        // A sphere of radius 2 around the camera: range 2 everywhere, z = 2 cos(theta).
        let z: Vec<f32> = rays.unit_rays().iter().map(|r| 2.0 * r[2]).collect();
        let (mut gt, mut pred) = (z.clone(), z.clone());
        let selection = Selection {
            max_angle_deg: 80.0,
            ..Selection::default()
        };
        selection.apply(&mut gt, &mut pred, &rays);
        let mut scored = 0;
        for i in 0..n {
            let theta = f64::from(rays.unit_rays()[i][2]).acos().to_degrees();
            if !rays.valid()[i] || theta > 80.0 {
                assert!(gt[i].is_nan(), "pixel {i} at {theta} degrees");
            } else {
                assert!((gt[i] - 2.0).abs() < 1e-5 && (pred[i] - 2.0).abs() < 1e-5);
                scored += 1;
            }
        }
        assert!(scored > 1000, "{scored}");
        // z over the whole lens: past 90 degrees z is negative and under the floor.
        let (mut gt, mut pred) = (z.clone(), z);
        Selection {
            depth_kind: DepthKind::Z,
            ..Selection::default()
        }
        .apply(&mut gt, &mut pred, &rays);
        for ((g, ray), &valid) in gt.iter().zip(rays.unit_rays()).zip(rays.valid()) {
            if valid && ray[2] < 0.0 {
                assert!(g.is_nan());
            }
        }
    }

    #[test]
    fn the_floor_drops_ground_truth_near_zero() {
        let rays = wide_rays();
        let mut gt = vec![0.01; 64 * 64];
        let mut pred = vec![1.0; 64 * 64];
        Selection {
            depth_kind: DepthKind::Z,
            ..Selection::default()
        }
        .apply(&mut gt, &mut pred, &rays);
        assert!(gt.iter().all(|g| g.is_nan()));
    }
}
