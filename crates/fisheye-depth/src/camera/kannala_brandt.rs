//! The Kannala-Brandt fisheye model (the paper's Eq. 1), identical to OpenCV's `cv::fisheye`,
//! Kalibr's `pinhole-equi`, ROS's `equidistant` and Basalt's `kb4`.
//!
//! Conventions: the camera frame has x right, y down, z forward; pixel (0, 0) is the centre of the
//! top-left pixel (OpenCV's convention).

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use super::CameraError;

/// The raw numbers of a Kannala-Brandt camera, as calibration files hold them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct KannalaBrandtParams {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Distortion coefficients k1..k4 of theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8).
    pub k: [f64; 4],
    pub width: u32,
    pub height: u32,
}

/// A validated Kannala-Brandt camera with its valid incidence-angle range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KannalaBrandt {
    params: KannalaBrandtParams,
    theta_max: f64,
    theta_d_max: f64,
}

/// Incidence angles are limited to a half-turn: beyond it a direction would wrap around.
const THETA_LIMIT: f64 = PI;
/// Grid used to find where the distortion polynomial stops increasing; its derivative is a
/// degree-8 polynomial, smooth on this scale.
const FOLD_SCAN_STEPS: usize = 1 << 14;
/// Newton stops once a step is below this many radians (relative to 1 + theta).
const NEWTON_TOLERANCE: f64 = 1e-15;
const NEWTON_MAX_ITERATIONS: usize = 100;
/// The largest image side a camera may have (pixels): 16384 is above any headset or machine-vision
/// sensor, and bounds the per-pixel work (ray tables, reports) before it starts.
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// An image size is non-empty and at most [`MAX_IMAGE_SIDE`] on each side.
fn check_image_size(width: u32, height: u32) -> Result<(), CameraError> {
    if width == 0 || height == 0 {
        return Err(CameraError::EmptyImage { width, height });
    }
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(CameraError::ImageTooLarge {
            width,
            height,
            max: MAX_IMAGE_SIDE,
        });
    }
    Ok(())
}

impl KannalaBrandt {
    /// Validates the parameters and computes the valid range.
    pub fn new(params: KannalaBrandtParams) -> Result<Self, CameraError> {
        let KannalaBrandtParams {
            fx,
            fy,
            cx,
            cy,
            k,
            width,
            height,
        } = params;
        let named = [
            ("fx", fx),
            ("fy", fy),
            ("cx", cx),
            ("cy", cy),
            ("k1", k[0]),
            ("k2", k[1]),
            ("k3", k[2]),
            ("k4", k[3]),
        ];
        for (field, value) in named {
            if !value.is_finite() {
                return Err(CameraError::NotFinite { field, value });
            }
        }
        for (field, value) in [("fx", fx), ("fy", fy)] {
            if value <= 0.0 {
                return Err(CameraError::NonPositiveFocalLength { field, value });
            }
        }
        check_image_size(width, height)?;
        if !(0.0..=f64::from(width)).contains(&cx) || !(0.0..=f64::from(height)).contains(&cy) {
            return Err(CameraError::PrincipalPointOutsideImage {
                cx,
                cy,
                width,
                height,
            });
        }
        let theta_max = first_fold(&k).unwrap_or(THETA_LIMIT);
        let theta_d_max = distort_with(&k, theta_max);
        let camera = Self {
            params,
            theta_max,
            theta_d_max,
        };
        // Beyond the fold the mapping is not invertible. In the image corners of a circular
        // fisheye that is normal (no light reaches them and the fit is extrapolated there), but a
        // fold inside the inscribed circle means a calibration that is wrong where it was fitted.
        let inscribed = camera.inscribed_normalized_radius();
        if theta_d_max < inscribed {
            return Err(CameraError::FoldsInsideImage {
                theta_deg: theta_max.to_degrees(),
                fold_radius: theta_d_max,
                inscribed_radius: inscribed,
            });
        }
        Ok(camera)
    }

    pub fn params(&self) -> &KannalaBrandtParams {
        &self.params
    }
    pub fn width(&self) -> u32 {
        self.params.width
    }
    pub fn height(&self) -> u32 {
        self.params.height
    }

    /// The largest incidence angle (rad) up to which theta_d(theta) still increases (or pi).
    pub fn theta_max(&self) -> f64 {
        self.theta_max
    }

    /// theta_d at `theta_max`: the largest normalised image radius that unprojects.
    pub fn theta_d_max(&self) -> f64 {
        self.theta_d_max
    }

    /// theta_d(theta), the distortion polynomial.
    pub fn distort(&self, theta: f64) -> f64 {
        distort_with(&self.params.k, theta)
    }

    /// Inverts the distortion polynomial on the valid range: the incidence angle whose theta_d is
    /// `theta_d`, or `None` beyond `theta_d_max`.
    ///
    /// Newton's method with a convergence tolerance, kept inside a bracket that always holds the
    /// root and falling back to bisection whenever a step would leave it.
    pub fn undistort_theta(&self, theta_d: f64) -> Option<f64> {
        if theta_d.is_nan() || theta_d < 0.0 {
            return None;
        }
        if theta_d == 0.0 {
            return Some(0.0);
        }
        if theta_d > self.theta_d_max {
            return None;
        }
        let k = &self.params.k;
        let (mut lo, mut hi) = (0.0, self.theta_max);
        let mut theta = theta_d.min(self.theta_max);
        let mut previous_residual = f64::INFINITY;
        for _ in 0..NEWTON_MAX_ITERATIONS {
            let residual = distort_with(k, theta) - theta_d;
            if residual == 0.0 {
                return Some(theta);
            }
            if residual > 0.0 {
                hi = theta;
            } else {
                lo = theta;
            }
            // Near a fold Newton can bounce between the bracket's ends without shrinking it:
            // whenever a step did not at least halve the residual, bisect instead.
            let converging = residual.abs() <= 0.5 * previous_residual;
            previous_residual = residual.abs();
            let slope = distort_derivative_with(k, theta);
            let newton = theta - residual / slope;
            let next = if converging && slope > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if (next - theta).abs() <= NEWTON_TOLERANCE * (1.0 + theta) {
                return Some(next);
            }
            theta = next;
        }
        Some(theta)
    }

    /// Projects a point in the camera frame to a pixel. The incidence angle is atan2(r, z), so
    /// points at or behind 90 degrees project as long as they are inside the valid range; `None`
    /// for the origin and for points beyond `theta_max`.
    pub fn project(&self, point_in_camera: DVec3) -> Option<DVec2> {
        let DVec3 { x, y, z } = point_in_camera;
        let r = x.hypot(y);
        if r == 0.0 && z <= 0.0 {
            return None;
        }
        let theta = r.atan2(z);
        if theta > self.theta_max {
            return None;
        }
        let theta_d = self.distort(theta);
        let (dir_x, dir_y) = if r > 0.0 { (x / r, y / r) } else { (0.0, 0.0) };
        let p = &self.params;
        Some(DVec2::new(
            p.fx * theta_d * dir_x + p.cx,
            p.fy * theta_d * dir_y + p.cy,
        ))
    }

    /// Unprojects a pixel to a unit ray in the camera frame; `None` outside the valid range.
    pub fn unproject(&self, pixel: DVec2) -> Option<DVec3> {
        let p = &self.params;
        let xd = (pixel.x - p.cx) / p.fx;
        let yd = (pixel.y - p.cy) / p.fy;
        let theta_d = xd.hypot(yd);
        let theta = self.undistort_theta(theta_d)?;
        if theta_d == 0.0 {
            return Some(DVec3::Z);
        }
        let scale = theta.sin() / theta_d;
        Some(DVec3::new(xd * scale, yd * scale, theta.cos()))
    }

    /// Whether a pixel lies inside the image and the calibration's valid range.
    pub fn is_valid_pixel(&self, pixel: DVec2) -> bool {
        let p = &self.params;
        let inside = pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x <= f64::from(p.width) - 0.5
            && pixel.y <= f64::from(p.height) - 0.5;
        inside && self.normalized_radius(pixel) <= self.theta_d_max
    }

    fn normalized_radius(&self, pixel: DVec2) -> f64 {
        let p = &self.params;
        ((pixel.x - p.cx) / p.fx).hypot((pixel.y - p.cy) / p.fy)
    }

    /// Normalised radius of the largest circle around the principal point that touches no image
    /// edge (pixel centres 0..w-1, 0..h-1).
    fn inscribed_normalized_radius(&self) -> f64 {
        let p = &self.params;
        let right = f64::from(p.width) - 1.0 - p.cx;
        let bottom = f64::from(p.height) - 1.0 - p.cy;
        (p.cx.min(right) / p.fx)
            .min(p.cy.min(bottom) / p.fy)
            .max(0.0)
    }

    /// Field of view in degrees: horizontal and vertical through the principal point and diagonal
    /// through the corners, measured at the outer pixel edges as the sum of the incidence angles on
    /// either side. An edge beyond the valid range counts as `theta_max`.
    pub fn field_of_view_deg(&self) -> FieldOfView {
        let p = &self.params;
        let (left, top) = (-0.5, -0.5);
        let (right, bottom) = (f64::from(p.width) - 0.5, f64::from(p.height) - 0.5);
        let theta_at = |u: f64, v: f64| {
            self.undistort_theta(self.normalized_radius(DVec2::new(u, v)))
                .unwrap_or(self.theta_max)
        };
        FieldOfView {
            horizontal_deg: (theta_at(left, p.cy) + theta_at(right, p.cy)).to_degrees(),
            vertical_deg: (theta_at(p.cx, top) + theta_at(p.cx, bottom)).to_degrees(),
            diagonal_deg: (theta_at(left, top) + theta_at(right, bottom)).to_degrees(),
        }
    }

    /// The same lens seen through an image resized to `width` x `height` (as bilinear resizing
    /// does it: pixel centres map as u' = (u + 0.5) s - 0.5).
    pub fn resized(&self, width: u32, height: u32) -> Result<Self, CameraError> {
        check_image_size(width, height)?;
        let p = &self.params;
        let sx = f64::from(width) / f64::from(p.width);
        let sy = f64::from(height) / f64::from(p.height);
        Self::new(KannalaBrandtParams {
            fx: p.fx * sx,
            fy: p.fy * sy,
            cx: (p.cx + 0.5) * sx - 0.5,
            cy: (p.cy + 0.5) * sy - 0.5,
            k: p.k,
            width,
            height,
        })
    }

    /// The same lens seen through a `width` x `height` crop whose top-left pixel is
    /// (`left`, `top`) of this image.
    pub fn cropped(
        &self,
        left: u32,
        top: u32,
        width: u32,
        height: u32,
    ) -> Result<Self, CameraError> {
        let p = &self.params;
        let fits = u64::from(left) + u64::from(width) <= u64::from(p.width)
            && u64::from(top) + u64::from(height) <= u64::from(p.height);
        if !fits {
            return Err(CameraError::CropOutsideImage {
                left,
                top,
                width,
                height,
                image_width: p.width,
                image_height: p.height,
            });
        }
        Self::new(KannalaBrandtParams {
            cx: p.cx - f64::from(left),
            cy: p.cy - f64::from(top),
            width,
            height,
            ..*p
        })
    }
}

/// Field of view of a camera, in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldOfView {
    pub horizontal_deg: f64,
    pub vertical_deg: f64,
    pub diagonal_deg: f64,
}

fn distort_with(k: &[f64; 4], theta: f64) -> f64 {
    let t2 = theta * theta;
    theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
}

fn distort_derivative_with(k: &[f64; 4], theta: f64) -> f64 {
    let t2 = theta * theta;
    1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))
}

/// The first incidence angle in (0, pi] where d theta_d / d theta reaches zero, if any.
fn first_fold(k: &[f64; 4]) -> Option<f64> {
    let step = THETA_LIMIT / FOLD_SCAN_STEPS as f64;
    let mut previous = 0.0;
    for i in 1..=FOLD_SCAN_STEPS {
        let theta = step * i as f64;
        if distort_derivative_with(k, theta) <= 0.0 {
            // Bisect between the last increasing sample and this one.
            let (mut lo, mut hi) = (previous, theta);
            while hi - lo > 1e-15 {
                let mid = 0.5 * (lo + hi);
                if distort_derivative_with(k, mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            return Some(lo);
        }
        previous = theta;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strong_lens() -> KannalaBrandt {
        // A strong 640x400 lens with a fold just past the corners.
        KannalaBrandt::new(KannalaBrandtParams {
            fx: 260.0,
            fy: 260.0,
            cx: 319.5,
            cy: 199.5,
            k: [0.08, -0.06, 0.01, -0.001],
            width: 640,
            height: 400,
        })
        .expect("valid lens")
    }

    #[test]
    fn an_image_beyond_the_size_limit_is_refused_before_any_work() {
        let params = KannalaBrandtParams {
            width: 4_000_000_000,
            cx: 2e9,
            ..*strong_lens().params()
        };
        let error = KannalaBrandt::new(params).expect_err("too large");
        assert!(
            matches!(
                error,
                CameraError::ImageTooLarge {
                    width: 4_000_000_000,
                    ..
                }
            ),
            "{error}"
        );
        assert!(error.to_string().contains("16384"), "{error}");
        let at_limit = KannalaBrandtParams {
            width: MAX_IMAGE_SIDE,
            cx: f64::from(MAX_IMAGE_SIDE) / 2.0,
            ..*strong_lens().params()
        };
        assert!(KannalaBrandt::new(at_limit).is_ok());
        assert!(strong_lens().resized(MAX_IMAGE_SIDE + 1, 400).is_err());
    }

    #[test]
    fn principal_point_unprojects_to_optical_axis() {
        let camera = strong_lens();
        let ray = camera.unproject(DVec2::new(319.5, 199.5)).expect("valid");
        assert_eq!(ray, DVec3::Z);
        assert_eq!(
            camera.project(DVec3::Z * 3.0),
            Some(DVec2::new(319.5, 199.5))
        );
    }

    #[test]
    fn newton_converges_where_three_fixed_steps_do_not() {
        let camera = strong_lens();
        let corner = DVec2::new(0.0, 0.0);
        let ray = camera.unproject(corner).expect("corner is valid");
        let back = camera.project(ray).expect("projects");
        assert!((back - corner).length() < 1e-9, "{back:?}");
    }

    #[test]
    fn points_behind_ninety_degrees_project_when_in_range() {
        let camera = KannalaBrandt::new(KannalaBrandtParams {
            fx: 100.0,
            fy: 100.0,
            cx: 255.5,
            cy: 255.5,
            k: [0.0; 4],
            width: 512,
            height: 512,
        })
        .expect("valid");
        assert!((camera.theta_max() - PI).abs() < 1e-12);
        let behind = DVec3::new(1.0, 0.0, -0.5);
        let pixel = camera.project(behind).expect("in range");
        let theta = 1.0f64.atan2(-0.5);
        assert!((pixel.x - (255.5 + 100.0 * theta)).abs() < 1e-9);
        let ray = camera.unproject(pixel).expect("valid");
        assert!((ray - behind.normalize()).length() < 1e-12);
    }

    #[test]
    fn beyond_fold_is_invalid() {
        let camera = strong_lens();
        let far = camera.theta_d_max() * 1.01;
        assert!(camera.undistort_theta(far).is_none());
        let ray = DVec3::new(camera.theta_max().sin(), 0.0, camera.theta_max().cos());
        assert!(camera
            .project(ray * 1.0001 + DVec3::new(0.01, 0.0, -0.01))
            .is_none());
    }

    #[test]
    fn rejects_bad_parameters() {
        let good = *strong_lens().params();
        let cases = [
            (
                KannalaBrandtParams {
                    fx: f64::NAN,
                    ..good
                },
                "fx",
            ),
            (
                KannalaBrandtParams {
                    k: [0.0, f64::INFINITY, 0.0, 0.0],
                    ..good
                },
                "k2",
            ),
            (KannalaBrandtParams { fy: -1.0, ..good }, "fy"),
            (KannalaBrandtParams { cx: 700.0, ..good }, "principal point"),
            (KannalaBrandtParams { width: 0, ..good }, "empty"),
            (
                KannalaBrandtParams {
                    k: [-0.5, 0.0, 0.0, 0.0],
                    ..good
                },
                "folds",
            ),
        ];
        for (params, expected) in cases {
            let message = KannalaBrandt::new(params)
                .expect_err("must fail")
                .to_string();
            assert!(message.contains(expected), "{message}");
        }
    }

    #[test]
    fn resize_and_crop_move_the_intrinsics() {
        let camera = strong_lens();
        let resized = camera.resized(640, 384).expect("valid");
        let s = 384.0 / 400.0;
        assert!((resized.params().fy - 260.0 * s).abs() < 1e-12);
        assert!((resized.params().cy - ((199.5 + 0.5) * s - 0.5)).abs() < 1e-12);
        assert!((resized.params().cx - 319.5).abs() < 1e-12);
        let cropped = camera.cropped(0, 8, 640, 384).expect("valid");
        assert!((cropped.params().cy - 191.5).abs() < 1e-12);
        // The same ray lands on the same scene point in both images.
        let ray = DVec3::new(0.3, -0.2, 1.0);
        let full = camera.project(ray).expect("projects");
        let crop = cropped.project(ray).expect("projects");
        assert!((full - crop - DVec2::new(0.0, 8.0)).length() < 1e-9);
        assert!(camera.cropped(0, 20, 640, 384).is_err());
    }
}

#[cfg(test)]
mod regression {
    use super::*;

    #[test]
    /// Found by the round-trip proptest: Newton bounced between the ends of its bracket.
    fn proptest_case_near_the_fold() {
        let camera = KannalaBrandt::new(KannalaBrandtParams {
            fx: 486.747_006_263_931_1,
            fy: 234.255_951_338_717_15,
            cx: 241.020_171_122_433,
            cy: 421.645_100_061_533_47,
            k: [
                0.079_313_656_192_700_34,
                0.013_199_080_483_861_35,
                -0.005_185_827_293_993_679,
                -0.001_334_536_372_648_048_2,
            ],
            width: 522,
            height: 870,
        })
        .expect("valid");
        let pixel = DVec2::new(216.180_435_160_767_22, 837.223_835_537_403_5);
        let ray = camera.unproject(pixel).expect("valid");
        let back = camera.project(ray).expect("projects");
        assert!((back - pixel).length() < 1e-6, "{back:?}");
    }
}
