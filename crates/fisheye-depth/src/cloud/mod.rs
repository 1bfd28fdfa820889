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
/// Returns the number of valid points.
pub fn unproject_depth(
    depth: &[f32],
    rays: &RayTable,
    kind: DepthKind,
    stride: u32,
    points: &mut [f32],
) -> Result<usize, CloudError> {
    let (width, height) = (rays.width(), rays.height());
    let pixels = width as usize * height as usize;
    if depth.len() != pixels {
        return Err(CloudError::DepthSize {
            expected: pixels,
            found: depth.len(),
            width,
            height,
        });
    }
    if stride == 0 {
        return Err(CloudError::ZeroStride);
    }
    let (columns, rows) = cloud_size(width, height, stride);
    let expected = 3 * columns as usize * rows as usize;
    if points.len() != expected {
        return Err(CloudError::CloudSize {
            expected,
            found: points.len(),
            columns,
            rows,
        });
    }
    let table = match kind {
        DepthKind::Z => rays.z_plane_rays(),
        DepthKind::Range => rays.unit_rays(),
    };
    let w = width as usize;
    let step = stride as usize;
    let mut valid = 0;
    let mut out = points.chunks_exact_mut(3);
    for v in (0..height as usize).step_by(step) {
        let depth_row = &depth[v * w..][..w];
        let ray_row = &table[v * w..][..w];
        for (d, ray) in depth_row.iter().zip(ray_row).step_by(step) {
            let Some(point) = out.next() else { break };
            // Invalid rays are NaN, so an invalid pixel gives NaN whatever its depth.
            let x = d * ray[0];
            let y = d * ray[1];
            let z = d * ray[2];
            point[0] = x;
            point[1] = y;
            point[2] = z;
            valid += usize::from(z.is_finite());
        }
    }
    Ok(valid)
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
}
