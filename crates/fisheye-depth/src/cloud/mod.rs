//! Point clouds: depth and the camera's `RayTable` to organised xyz points in the camera frame
//! (x right, y down, z forward), NaN where a pixel is invalid.

use crate::camera::RayTable;
use fisheye_depth_wire::DepthKind;

/// Why a cloud could not be made from the given buffers.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum CloudError {
    #[error("depth map holds {found} values, expected {expected} ({width}x{height})")]
    DepthSize {
        expected: usize,
        found: usize,
        width: u32,
        height: u32,
    },
    #[error(
        "cloud buffer holds {found} floats, expected {expected} ({columns}x{rows} points x 3)"
    )]
    CloudSize {
        expected: usize,
        found: usize,
        columns: u32,
        rows: u32,
    },
    #[error("decimation stride must be at least 1, found 0")]
    ZeroStride,
}

/// Columns and rows of the organised cloud for a stride (every `stride`-th pixel from 0).
pub fn cloud_size(width: u32, height: u32, stride: u32) -> (u32, u32) {
    let stride = stride.max(1);
    (width.div_ceil(stride), height.div_ceil(stride))
}

/// Writes the organised cloud of `depth` into `points` (x, y, z per point, row-major, of the
/// pixels (u, v) with u, v multiples of `stride`). z-depth: P = D (x/z, y/z, 1); range: P = D ray.
/// Returns the number of valid points. For a stream of depth maps, build an [`Unprojector`]
/// once instead.
pub fn unproject_depth(
    depth: &[f32],
    rays: &RayTable,
    kind: DepthKind,
    stride: u32,
    points: &mut [f32],
) -> Result<usize, CloudError> {
    Unprojector::new(rays, kind, stride)?.run(depth, points)
}

/// One camera's unprojection at one decimation: the rays of the cloud's grid, taken from the
/// ray table once (z-plane rays for z-depth, unit rays for range), so that each frame reads
/// them in order: at stride 2, 768 KB instead of every other ray of every other row of the
/// 3 MB table.
#[derive(Clone, Debug)]
pub struct Unprojector {
    width: u32,
    height: u32,
    stride: u32,
    kind: DepthKind,
    /// Row-major, `cloud_size` columns by rows.
    rays: Vec<[f32; 3]>,
    /// The depths of the grid's pixels kept by `keep_grid`, in the order of `rays`.
    kept: Vec<f32>,
}

impl Unprojector {
    pub fn new(rays: &RayTable, kind: DepthKind, stride: u32) -> Result<Self, CloudError> {
        if stride == 0 {
            return Err(CloudError::ZeroStride);
        }
        let table = match kind {
            DepthKind::Z => rays.z_plane_rays(),
            DepthKind::Range => rays.unit_rays(),
        };
        let (width, height) = (rays.width(), rays.height());
        let (w, step) = (width as usize, stride as usize);
        let grid: Vec<[f32; 3]> = (0..height as usize)
            .step_by(step)
            .flat_map(|v| table[v * w..][..w].iter().step_by(step).copied())
            .collect();
        let kept = vec![f32::NAN; grid.len()];
        Ok(Self {
            width,
            height,
            stride,
            kind,
            rays: grid,
            kept,
        })
    }

    /// What the depth maps it unprojects must hold.
    pub fn kind(&self) -> DepthKind {
        self.kind
    }

    /// Columns and rows of the clouds it makes.
    pub fn cloud_size(&self) -> (u32, u32) {
        cloud_size(self.width, self.height, self.stride)
    }

    /// Keeps the depths of the grid's pixels of `depth` (the camera's size), so that the depth
    /// map can be published before its cloud is made (`run_kept`): a quarter of the map at
    /// stride 2.
    pub fn keep_grid(&mut self, depth: &[f32]) -> Result<(), CloudError> {
        self.check_depth(depth)?;
        let (w, step) = (self.width as usize, self.stride as usize);
        keep_rows(depth, w, step, &mut self.kept);
        Ok(())
    }

    /// Writes the organised cloud of the depths `keep_grid` kept into `points` (as `run`); the
    /// number of valid points. The same points as `run` on the depth map, bit for bit.
    pub fn run_kept(&self, points: &mut [f32]) -> Result<usize, CloudError> {
        self.check_points(points)?;
        let mut valid = 0;
        for ((d, ray), point) in self
            .kept
            .iter()
            .zip(&self.rays)
            .zip(points.chunks_exact_mut(3))
        {
            valid += unproject_point(*d, ray, point);
        }
        Ok(valid)
    }

    fn check_depth(&self, depth: &[f32]) -> Result<(), CloudError> {
        let pixels = self.width as usize * self.height as usize;
        if depth.len() != pixels {
            return Err(CloudError::DepthSize {
                expected: pixels,
                found: depth.len(),
                width: self.width,
                height: self.height,
            });
        }
        Ok(())
    }

    fn check_points(&self, points: &[f32]) -> Result<(), CloudError> {
        let (columns, rows) = self.cloud_size();
        let expected = 3 * columns as usize * rows as usize;
        if points.len() != expected {
            return Err(CloudError::CloudSize {
                expected,
                found: points.len(),
                columns,
                rows,
            });
        }
        Ok(())
    }

    /// Writes the organised cloud of `depth` (the camera's size) into `points` (3 floats per
    /// point of `cloud_size`); the number of valid points. `keep_grid` then `run_kept`.
    pub fn run(&mut self, depth: &[f32], points: &mut [f32]) -> Result<usize, CloudError> {
        self.keep_grid(depth)?;
        self.run_kept(points)
    }
}

/// The point `d ray` into `point` (x, y, z); 1 when it is valid. Invalid rays are NaN, so an
/// invalid pixel gives NaN whatever its depth.
#[inline(always)]
fn unproject_point(d: f32, ray: &[f32; 3], point: &mut [f32]) -> usize {
    let z = d * ray[2];
    point[0] = d * ray[0];
    point[1] = d * ray[1];
    point[2] = z;
    usize::from(z.is_finite())
}

crate::simd::kernel! {
    /// Every `step`-th pixel of every `step`-th row of `depth` (`w` wide) into `kept`.
    fn keep_rows(depth: &[f32], w: usize, step: usize, kept: &mut [f32]) {
        let columns = w.div_ceil(step);
        let rows = depth.chunks_exact(w).step_by(step);
        for (depth_row, kept_row) in rows.zip(kept.chunks_exact_mut(columns)) {
            if step == 2 {
                // By pairs: a loop the compiler vectorizes, where `step_by` is not.
                for (kept, pair) in kept_row.iter_mut().zip(depth_row.chunks_exact(2)) {
                    *kept = pair[0];
                }
                if w % 2 == 1 {
                    kept_row[columns - 1] = depth_row[w - 1];
                }
            } else {
                for (kept, &d) in kept_row.iter_mut().zip(depth_row.iter().step_by(step)) {
                    *kept = d;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::KannalaBrandt;
    use crate::config::synthetic_camera_params;

    #[test]
    fn z_depth_and_range_give_the_same_points() {
        let rays = RayTable::new(&KannalaBrandt::new(synthetic_camera_params()).expect("ok"));
        let pixels = 640 * 400;
        let z_depth = vec![2.0f32; pixels];
        // The range of the same points: z / cos(theta) = z / ray.z.
        let range: Vec<f32> = rays.unit_rays().iter().map(|r| 2.0 / r[2]).collect();
        let mut from_z = vec![0.0; 3 * pixels];
        let mut from_range = vec![0.0; 3 * pixels];
        unproject_depth(&z_depth, &rays, DepthKind::Z, 1, &mut from_z).expect("ok");
        unproject_depth(&range, &rays, DepthKind::Range, 1, &mut from_range).expect("ok");
        for (a, b) in from_z.iter().zip(&from_range) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
        assert!(from_z.chunks(3).all(|p| (p[2] - 2.0).abs() < 1e-6));
    }

    #[test]
    fn stride_decimates_and_sizes_are_checked() {
        let rays = RayTable::new(&KannalaBrandt::new(synthetic_camera_params()).expect("ok"));
        let depth = vec![1.0f32; 640 * 400];
        let (columns, rows) = cloud_size(640, 400, 3);
        assert_eq!((columns, rows), (214, 134));
        let mut points = vec![0.0; 3 * 214 * 134];
        let valid = unproject_depth(&depth, &rays, DepthKind::Z, 3, &mut points).expect("ok");
        assert_eq!(valid, 214 * 134);
        // Point (1, 1) of the decimated cloud is pixel (3, 3).
        let ray = rays.z_plane_rays()[3 * 640 + 3];
        assert_eq!(&points[3 * 215..3 * 215 + 3], &ray[..]);
        let error = unproject_depth(&depth, &rays, DepthKind::Z, 1, &mut points).expect_err("size");
        assert!(matches!(error, CloudError::CloudSize { .. }));
    }

    #[test]
    fn the_cloud_of_the_kept_grid_is_each_grid_pixel_s_depth_times_its_ray_bit_for_bit() {
        let rays = RayTable::new(&KannalaBrandt::new(synthetic_camera_params()).expect("ok"));
        let pattern = || {
            let mut depth: Vec<f32> = (0..640 * 400)
                .map(|i| 0.5 + (i % 113) as f32 / 20.0)
                .collect();
            depth[2 * 640 + 4] = f32::NAN;
            depth
        };
        for (kind, stride) in [(DepthKind::Z, 1), (DepthKind::Z, 2), (DepthKind::Range, 3)] {
            let mut depth = pattern();
            let table = match kind {
                DepthKind::Z => rays.z_plane_rays(),
                DepthKind::Range => rays.unit_rays(),
            };
            // The plain reference: every stride-th pixel of every stride-th row, D ray.
            let step = stride as usize;
            let expected: Vec<f32> = (0..400)
                .step_by(step)
                .flat_map(|v| (0..640).step_by(step).map(move |u| v * 640 + u))
                .flat_map(|i| table[i].map(|r| depth[i] * r))
                .collect();
            let mut unprojector = Unprojector::new(&rays, kind, stride).expect("ok");
            unprojector.keep_grid(&depth).expect("the camera's size");
            // The map may change once kept: the cloud is the kept one's.
            depth.fill(7.0);
            let mut kept = vec![0.0; expected.len()];
            let valid = unprojector.run_kept(&mut kept).expect("sized");
            assert_eq!(
                valid,
                expected
                    .chunks_exact(3)
                    .filter(|p| p[2].is_finite())
                    .count()
            );
            assert!(expected
                .iter()
                .zip(&kept)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
        let depth = pattern();
        let mut unprojector = Unprojector::new(&rays, DepthKind::Z, 2).expect("ok");
        assert!(matches!(
            unprojector.keep_grid(&depth[1..]),
            Err(CloudError::DepthSize { .. })
        ));
        assert!(matches!(
            unprojector.run_kept(&mut [0.0; 5]),
            Err(CloudError::CloudSize { .. })
        ));
    }

    #[test]
    fn a_decimated_cloud_is_the_full_cloud_s_grid_points() {
        let rays = RayTable::new(&KannalaBrandt::new(synthetic_camera_params()).expect("ok"));
        let depth: Vec<f32> = (0..640 * 400)
            .map(|i| 0.5 + (i % 113) as f32 / 20.0)
            .collect();
        let mut full = vec![0.0; 3 * 640 * 400];
        let full_valid = Unprojector::new(&rays, DepthKind::Range, 1)
            .expect("ok")
            .run(&depth, &mut full)
            .expect("runs");
        let mut half = Unprojector::new(&rays, DepthKind::Range, 2).expect("ok");
        assert_eq!(half.cloud_size(), (320, 200));
        let mut points = vec![0.0; 3 * 320 * 200];
        let valid = half.run(&depth, &mut points).expect("runs");
        assert!(valid > 0 && valid < full_valid);
        for (k, point) in points.chunks_exact(3).enumerate() {
            let (u, v) = (2 * (k % 320), 2 * (k / 320));
            let expected = &full[3 * (v * 640 + u)..][..3];
            let same = point
                .iter()
                .zip(expected)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "point {k}: {point:?} against {expected:?}");
        }
        assert_eq!(
            half.run(&depth[1..], &mut points),
            Err(CloudError::DepthSize {
                expected: 640 * 400,
                found: 640 * 400 - 1,
                width: 640,
                height: 400
            })
        );
        assert_eq!(
            Unprojector::new(&rays, DepthKind::Z, 0).err(),
            Some(CloudError::ZeroStride)
        );
    }
}
