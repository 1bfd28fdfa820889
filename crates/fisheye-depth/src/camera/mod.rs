//! The fisheye camera model: projection, unprojection, the calibration's valid range, per-pixel
//! ray tables and the intrinsics under resize and crop. Depends on nothing else in the crate.

mod kannala_brandt;
mod ray_table;

pub use kannala_brandt::{FieldOfView, KannalaBrandt, KannalaBrandtParams, MAX_IMAGE_SIDE};
pub use ray_table::RayTable;

/// Why a set of camera parameters is not a usable camera.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    #[error("{field} must be a finite number, found {value}")]
    NotFinite { field: &'static str, value: f64 },
    #[error("focal length {field} must be positive, found {value}")]
    NonPositiveFocalLength { field: &'static str, value: f64 },
    #[error("image size must be non-empty, found {width}x{height}")]
    EmptyImage { width: u32, height: u32 },
    #[error(
        "image size {width}x{height} is beyond the limit of {max}x{max} pixels (expected a camera image)"
    )]
    ImageTooLarge { width: u32, height: u32, max: u32 },
    #[error(
        "principal point ({cx}, {cy}) lies outside the {width}x{height} image (expected cx in 0..={width}, cy in 0..={height})"
    )]
    PrincipalPointOutsideImage {
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    },
    #[error(
        "distortion polynomial folds back inside the image: theta_d(theta) stops increasing at theta = {theta_deg:.2} deg \
         (normalised radius {fold_radius:.4}), inside the image's inscribed circle (radius {inscribed_radius:.4}); \
         expected k1..k4 whose polynomial increases over the image"
    )]
    FoldsInsideImage {
        theta_deg: f64,
        fold_radius: f64,
        inscribed_radius: f64,
    },
    #[error(
        "crop {width}x{height} at ({left}, {top}) does not fit the {image_width}x{image_height} image"
    )]
    CropOutsideImage {
        left: u32,
        top: u32,
        width: u32,
        height: u32,
        image_width: u32,
        image_height: u32,
    },
}
