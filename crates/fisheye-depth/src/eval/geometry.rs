//! Planar-surface geometry of a depth map: flatness of each labelled plane and the wall-floor
//! angle, the properties the paper argues a fisheye student must keep.
//!
//! Points are `depth * ray`: the rays of `RayTable::z_plane_rays`, (x/z, y/z, 1), for z-depth,
//! the unit rays for range (`Selection::point_rays`). A plane is fitted by least squares: through the centroid, normal along the
//! eigenvector of the smallest eigenvalue of the points' covariance, all in f64.

use std::collections::BTreeMap;
use std::ops::RangeInclusive;

use glam::DVec3;

/// The synthetic room's wall labels (docs/dataset.md: `1 + 2 * axis + side` for x and y).
pub const WALL_LABELS: RangeInclusive<u16> = 1..=4;
/// The synthetic room's floor label (axis z, side 0).
pub const FLOOR_LABEL: u16 = 5;
/// Jacobi sweeps are stopped after this many; 3x3 matrices converge in well under ten.
const MAX_JACOBI_SWEEPS: usize = 50;

/// A least-squares plane through a set of points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneFit {
    pub centroid: DVec3,
    /// Unit normal (its sign is arbitrary).
    pub normal: DVec3,
    /// Root mean square of the point-to-plane distances, metres.
    pub rms_distance_m: f64,
    pub point_count: usize,
}

/// Eigenvalues in ascending order and the matching unit eigenvectors of a symmetric 3x3 matrix
/// (cyclic Jacobi rotations, f64).
pub fn symmetric_eigen(matrix: [[f64; 3]; 3]) -> ([f64; 3], [DVec3; 3]) {
    let mut a = matrix;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..MAX_JACOBI_SWEEPS {
        let off_diagonal = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        let diagonal = a[0][0].abs() + a[1][1].abs() + a[2][2].abs();
        if off_diagonal <= f64::EPSILON * f64::EPSILON * diagonal || off_diagonal == 0.0 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            // The rotation that zeroes a[p][q] (Numerical Recipes' `jacobi`).
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + theta.mul_add(theta, 1.0).sqrt());
            let c = 1.0 / t.mul_add(t, 1.0).sqrt();
            let s = t * c;
            for row in &mut a {
                let (kp, kq) = (row[p], row[q]);
                row[p] = c * kp - s * kq;
                row[q] = s * kp + c * kq;
            }
            let (row_p, row_q) = (a[p], a[q]);
            a[p] = std::array::from_fn(|k| c * row_p[k] - s * row_q[k]);
            a[q] = std::array::from_fn(|k| s * row_p[k] + c * row_q[k]);
            for row in &mut v {
                let (kp, kq) = (row[p], row[q]);
                row[p] = c * kp - s * kq;
                row[q] = s * kp + c * kq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let values = order.map(|i| a[i][i]);
    let vectors = order.map(|i| DVec3::new(v[0][i], v[1][i], v[2][i]).normalize());
    (values, vectors)
}

/// Least-squares plane of `points`; `None` for fewer than three points or points that do not
/// span a plane (all on a line).
pub fn fit_plane(points: &[DVec3]) -> Option<PlaneFit> {
    if points.len() < 3 {
        return None;
    }
    let count = points.len() as f64;
    let centroid = points.iter().copied().sum::<DVec3>() / count;
    let mut covariance = [[0.0f64; 3]; 3];
    for point in points {
        let d = (*point - centroid).to_array();
        for (row, &di) in covariance.iter_mut().zip(&d) {
            for (cell, &dj) in row.iter_mut().zip(&d) {
                *cell += di * dj;
            }
        }
    }
    for row in &mut covariance {
        for cell in row {
            *cell /= count;
        }
    }
    let (values, vectors) = symmetric_eigen(covariance);
    // A line (or a point) has a second eigenvalue of zero: no unique plane.
    let spans_plane = values[1] > f64::EPSILON * values[2];
    if !spans_plane || !vectors[0].is_finite() {
        return None;
    }
    let normal = vectors[0];
    let squared_sum: f64 = points
        .iter()
        .map(|point| (*point - centroid).dot(normal).powi(2))
        .sum();
    Some(PlaneFit {
        centroid,
        normal,
        rms_distance_m: (squared_sum / count).sqrt(),
        point_count: points.len(),
    })
}

/// Angle between two planes' normals in degrees, 0..=90 (normal signs are arbitrary).
pub fn plane_angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.dot(b).abs().min(1.0).acos().to_degrees()
}

/// The geometry scores of one image; `None` where the image has no surface that qualifies.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImageGeometry {
    /// Mean over labelled surfaces of RMS point-to-plane distance / mean depth of the points.
    pub flatness_rel: Option<f64>,
    /// Mean over visible walls of |angle(wall, floor) predicted - angle(wall, floor) true|, where
    /// the true angle comes from planes fitted to the ground-truth depth.
    pub wall_floor_angle_error_deg: Option<f64>,
    /// Surfaces with at least the minimum pixel count.
    pub surfaces: usize,
    /// Walls that entered the angle error (the floor fitted too).
    pub walls: usize,
}

/// Points of one label in the prediction and in the ground truth.
#[derive(Default)]
struct SurfacePoints {
    predicted: Vec<DVec3>,
    truth: Vec<DVec3>,
    predicted_depth_sum_m: f64,
}

/// Scores the planar surfaces of one image. `scaled_prediction_m` is the median-scaled
/// prediction (NaN where not evaluated), `ground_truth_m` the true depth, `labels` the surface
/// labels (0: none), `point_rays` the rays that make a depth a point; all row-major at the ray
/// table's size. Surfaces with fewer than
/// `min_surface_pixels` evaluated pixels are left out.
pub fn image_geometry(
    scaled_prediction_m: &[f64],
    ground_truth_m: &[f32],
    labels: &[u16],
    point_rays: &[[f32; 3]],
    min_surface_pixels: usize,
) -> ImageGeometry {
    let mut surfaces: BTreeMap<u16, SurfacePoints> = BTreeMap::new();
    for (((&predicted, &truth), &label), ray) in scaled_prediction_m
        .iter()
        .zip(ground_truth_m)
        .zip(labels)
        .zip(point_rays)
    {
        let ray = DVec3::new(f64::from(ray[0]), f64::from(ray[1]), f64::from(ray[2]));
        // Body parts (labels from BODY_FIRST_LABEL) are not planar: no plane is fitted to them.
        if !super::content::SurfaceClass::is_planar(label)
            || !predicted.is_finite()
            || !ray.is_finite()
        {
            continue;
        }
        let surface = surfaces.entry(label).or_default();
        surface.predicted.push(ray * predicted);
        surface.truth.push(ray * f64::from(truth));
        surface.predicted_depth_sum_m += predicted;
    }
    let min_points = min_surface_pixels.max(3);
    let mut flatness = Vec::new();
    let mut fits: BTreeMap<u16, (PlaneFit, PlaneFit)> = BTreeMap::new();
    for (&label, surface) in &surfaces {
        if surface.predicted.len() < min_points {
            continue;
        }
        let (Some(predicted), Some(truth)) =
            (fit_plane(&surface.predicted), fit_plane(&surface.truth))
        else {
            continue;
        };
        let mean_depth_m = surface.predicted_depth_sum_m / surface.predicted.len() as f64;
        flatness.push(predicted.rms_distance_m / mean_depth_m);
        fits.insert(label, (predicted, truth));
    }
    let mut angle_errors = Vec::new();
    if let Some((floor_predicted, floor_truth)) = fits.get(&FLOOR_LABEL) {
        for label in WALL_LABELS {
            if let Some((wall_predicted, wall_truth)) = fits.get(&label) {
                let predicted = plane_angle_deg(wall_predicted.normal, floor_predicted.normal);
                let truth = plane_angle_deg(wall_truth.normal, floor_truth.normal);
                angle_errors.push((predicted - truth).abs());
            }
        }
    }
    let mean = |values: &[f64]| {
        (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
    };
    ImageGeometry {
        flatness_rel: mean(&flatness),
        wall_floor_angle_error_deg: mean(&angle_errors),
        surfaces: flatness.len(),
        walls: angle_errors.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_decomposition_reconstructs_the_matrix() {
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, -0.25], [0.5, -0.25, 1.0]];
        let (values, vectors) = symmetric_eigen(m);
        assert!(values[0] <= values[1] && values[1] <= values[2]);
        for (value, vector) in values.iter().zip(vectors) {
            let row = |r: [f64; 3]| DVec3::from_array(r).dot(vector);
            let product = DVec3::new(row(m[0]), row(m[1]), row(m[2]));
            assert!((product - vector * *value).length() < 1e-12);
        }
    }

    #[test]
    fn points_on_a_tilted_plane_fit_exactly() {
        let normal = DVec3::new(0.2, -0.5, 1.0).normalize();
        let (u, v) = (
            normal.any_orthonormal_pair().0,
            normal.any_orthonormal_pair().1,
        );
        let points: Vec<DVec3> = (0..50)
            .map(|i| {
                let (a, b) = (f64::from(i % 7) - 3.0, f64::from(i / 7) * 0.5);
                DVec3::new(1.0, 2.0, 3.0) + u * a + v * b
            })
            .collect();
        let fit = fit_plane(&points).expect("a plane");
        assert!(fit.rms_distance_m < 1e-12);
        assert!(plane_angle_deg(fit.normal, normal) < 1e-9);
    }

    #[test]
    fn a_symmetric_roof_has_the_hand_computed_residual() {
        // z = c + a |x| on a grid symmetric in x: the covariance is diagonal, the fit is the
        // plane z = mean(z), and the RMS distance is a * std(|x|).
        let (c, a) = (2.0, 0.1);
        let xs = [-2.0, -1.0, 1.0, 2.0];
        let mut points = Vec::new();
        for &x in &xs {
            for y in [-1.0, 0.0, 1.0] {
                points.push(DVec3::new(x, y, c + a * f64::abs(x)));
            }
        }
        // |x| is 1 or 2 in equal shares: std(|x|) = 0.5.
        let fit = fit_plane(&points).expect("a plane");
        assert!((fit.rms_distance_m - a * 0.5).abs() < 1e-12);
        assert!(plane_angle_deg(fit.normal, DVec3::Z) < 1e-9);
    }

    #[test]
    fn collinear_points_have_no_plane() {
        let points: Vec<DVec3> = (0..10).map(|i| DVec3::X * f64::from(i)).collect();
        assert!(fit_plane(&points).is_none());
        assert!(fit_plane(&points[..2]).is_none());
    }
}
