//! What `calib check` reports about a camera: its field of view, valid range, valid pixels and
//! how exactly its projection and unprojection invert each other over the whole image.

use glam::DVec2;
use serde::Serialize;

use crate::camera::{FieldOfView, KannalaBrandt};

#[derive(Clone, Debug, Serialize)]
pub struct CameraReport {
    pub width: u32,
    pub height: u32,
    pub horizontal_fov_deg: f64,
    pub vertical_fov_deg: f64,
    pub diagonal_fov_deg: f64,
    /// Largest valid incidence angle.
    pub theta_max_deg: f64,
    /// Whether `theta_max` is where the polynomial folds (else it is the 180-degree limit).
    pub folds: bool,
    pub valid_pixel_fraction: f64,
    /// Worst |project(unproject(p)) - p| over all valid pixels, in pixels.
    pub worst_round_trip_px: f64,
    pub worst_round_trip_pixel: [u32; 2],
}

impl CameraReport {
    pub fn compute(camera: &KannalaBrandt) -> Self {
        let FieldOfView {
            horizontal_deg,
            vertical_deg,
            diagonal_deg,
        } = camera.field_of_view_deg();
        let mut valid = 0usize;
        let mut worst = 0.0f64;
        let mut worst_pixel = [0, 0];
        for v in 0..camera.height() {
            for u in 0..camera.width() {
                let pixel = DVec2::new(f64::from(u), f64::from(v));
                if !camera.is_valid_pixel(pixel) {
                    continue;
                }
                // A valid pixel that fails to round-trip counts as an infinite error.
                let error = camera
                    .unproject(pixel)
                    .and_then(|ray| camera.project(ray))
                    .map_or(f64::INFINITY, |back| (back - pixel).length());
                valid += 1;
                if error > worst {
                    worst = error;
                    worst_pixel = [u, v];
                }
            }
        }
        let pixels = f64::from(camera.width()) * f64::from(camera.height());
        Self {
            width: camera.width(),
            height: camera.height(),
            horizontal_fov_deg: horizontal_deg,
            vertical_fov_deg: vertical_deg,
            diagonal_fov_deg: diagonal_deg,
            theta_max_deg: camera.theta_max().to_degrees(),
            folds: camera.theta_max() < std::f64::consts::PI,
            valid_pixel_fraction: valid as f64 / pixels,
            worst_round_trip_px: worst,
            worst_round_trip_pixel: worst_pixel,
        }
    }
}
