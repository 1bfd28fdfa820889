//! Per-pixel rays of one camera, computed once in f64 and stored in f32, so that per-frame
//! unprojection is a multiply per pixel.

use glam::DVec2;

use super::KannalaBrandt;

/// Below this z a ray is treated as perpendicular to the optical axis: z-depth is undefined there.
const MIN_RAY_Z: f64 = 1e-6;
const INVALID: [f32; 3] = [f32::NAN; 3];

/// Unit rays and validity of every pixel of one camera, row-major.
#[derive(Clone, Debug)]
pub struct RayTable {
    width: u32,
    height: u32,
    /// Unit ray per pixel; NaN where the pixel is invalid.
    unit_rays: Vec<[f32; 3]>,
    /// The ray scaled to z = 1, (x/z, y/z, 1), for z-depth; NaN where invalid or z <= 0.
    z_plane_rays: Vec<[f32; 3]>,
    valid: Vec<bool>,
    valid_count: usize,
}

impl RayTable {
    pub fn new(camera: &KannalaBrandt) -> Self {
        let (width, height) = (camera.width(), camera.height());
        let pixel_count = width as usize * height as usize;
        let mut unit_rays = Vec::with_capacity(pixel_count);
        let mut z_plane_rays = Vec::with_capacity(pixel_count);
        let mut valid = Vec::with_capacity(pixel_count);
        for v in 0..height {
            for u in 0..width {
                let pixel = DVec2::new(f64::from(u), f64::from(v));
                let ray = if camera.is_valid_pixel(pixel) {
                    camera.unproject(pixel)
                } else {
                    None
                };
                if let Some(ray) = ray {
                    unit_rays.push([ray.x as f32, ray.y as f32, ray.z as f32]);
                    z_plane_rays.push(if ray.z > MIN_RAY_Z {
                        [(ray.x / ray.z) as f32, (ray.y / ray.z) as f32, 1.0]
                    } else {
                        INVALID
                    });
                    valid.push(true);
                } else {
                    unit_rays.push(INVALID);
                    z_plane_rays.push(INVALID);
                    valid.push(false);
                }
            }
        }
        let valid_count = valid.iter().filter(|&&v| v).count();
        Self {
            width,
            height,
            unit_rays,
            z_plane_rays,
            valid,
            valid_count,
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Unit rays, row-major; NaN for invalid pixels.
    pub fn unit_rays(&self) -> &[[f32; 3]] {
        &self.unit_rays
    }

    /// Rays on the z = 1 plane, row-major; NaN for invalid pixels and rays at or past 90 degrees.
    pub fn z_plane_rays(&self) -> &[[f32; 3]] {
        &self.z_plane_rays
    }

    /// Validity mask, row-major: the pixel is inside the calibration's valid range.
    pub fn valid(&self) -> &[bool] {
        &self.valid
    }

    /// Share of pixels that are valid, 0..=1.
    pub fn valid_fraction(&self) -> f64 {
        self.valid_count as f64 / self.valid.len().max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::KannalaBrandtParams;

    #[test]
    fn corners_past_the_fold_are_invalid() {
        // A circular fisheye: the image circle (the fold) ends before the corners.
        let camera = KannalaBrandt::new(KannalaBrandtParams {
            fx: 120.0,
            fy: 120.0,
            cx: 99.5,
            cy: 99.5,
            k: [-0.12, 0.0, 0.0, 0.0],
            width: 200,
            height: 200,
        })
        .expect("valid");
        let table = RayTable::new(&camera);
        assert!(!table.valid()[0], "corner must be invalid");
        assert!(table.unit_rays()[0][0].is_nan());
        let centre = 100 * 200 + 100;
        assert!(table.valid()[centre]);
        let ray = table.unit_rays()[centre];
        let norm = (ray[0] * ray[0] + ray[1] * ray[1] + ray[2] * ray[2]).sqrt();
        assert!((norm - 1.0).abs() < 1e-6);
        assert!(table.valid_fraction() > 0.7 && table.valid_fraction() < 1.0);
        assert!((table.z_plane_rays()[centre][2] - 1.0).abs() < f32::EPSILON);
    }
}
