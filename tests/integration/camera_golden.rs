//! The Kannala-Brandt model against OpenCV's `cv::fisheye` (projectPoints, undistortPoints) on
//! every camera of the example configs. The reference numbers come from
//! tests/golden/make_camera_golden.py, which is committed next to them.

use fisheye_depth::camera::KannalaBrandtParams;
use glam::{DVec2, DVec3};
use serde::Deserialize;

use crate::common::{example_cameras, repo_path, EXAMPLE_CONFIGS};

/// Projection must land within this many pixels of OpenCV's.
const PROJECT_TOLERANCE_PX: f64 = 1e-6;
/// Unprojected normalised coordinates (x/z, y/z) must match OpenCV's within this.
const UNPROJECT_TOLERANCE_NORMALIZED: f64 = 1e-8;
const GOLDEN_PATH: &str = "tests/golden/camera_opencv.json";

#[derive(Deserialize)]
struct Golden {
    header: GoldenHeader,
    cameras: Vec<GoldenCamera>,
}

#[derive(Deserialize)]
struct GoldenHeader {
    generator: String,
    opencv_version: String,
}

#[derive(Deserialize)]
struct GoldenCamera {
    config: String,
    name: String,
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    k: [f64; 4],
    /// Rows [X, Y, Z, u_px, v_px].
    project: Vec<[f64; 5]>,
    /// Rows [u_px, v_px, x/z, y/z].
    unproject: Vec<[f64; 4]>,
}

impl GoldenCamera {
    fn params(&self) -> KannalaBrandtParams {
        KannalaBrandtParams {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            k: self.k,
            width: self.width,
            height: self.height,
        }
    }
}

fn load_golden() -> Golden {
    let text = std::fs::read_to_string(repo_path(GOLDEN_PATH))
        .unwrap_or_else(|error| panic!("{GOLDEN_PATH}: {error}"));
    let golden: Golden =
        serde_json::from_str(&text).unwrap_or_else(|error| panic!("{GOLDEN_PATH}: {error}"));
    assert_eq!(
        golden.header.generator,
        "tests/golden/make_camera_golden.py"
    );
    assert!(!golden.header.opencv_version.is_empty());
    golden
}

/// The golden file covers exactly the example configs' cameras, with their current intrinsics.
#[test]
fn golden_file_matches_the_configs() {
    let golden = load_golden();
    let cameras = example_cameras();
    assert_eq!(
        golden.cameras.len(),
        cameras.len(),
        "regenerate {GOLDEN_PATH}"
    );
    for (reference, (config_path, camera)) in golden.cameras.iter().zip(&cameras) {
        assert_eq!(reference.config, *config_path);
        assert_eq!(reference.name, camera.name);
        assert_eq!(
            reference.params(),
            *camera.model.params(),
            "{config_path} {}: intrinsics changed, regenerate {GOLDEN_PATH}",
            camera.name
        );
        assert!(reference.project.len() >= 400 && reference.unproject.len() >= 400);
    }
    for config_path in EXAMPLE_CONFIGS {
        assert!(golden.cameras.iter().any(|c| c.config == config_path));
    }
}

#[test]
fn projection_matches_opencv() {
    let golden = load_golden();
    let mut worst_px = 0.0_f64;
    for (reference, (config_path, camera)) in golden.cameras.iter().zip(example_cameras()) {
        for &[x, y, z, u, v] in &reference.project {
            let point = DVec3::new(x, y, z);
            let expected = DVec2::new(u, v);
            let pixel = camera.model.project(point).unwrap_or_else(|| {
                panic!("{config_path} {}: {point} did not project", camera.name)
            });
            let error_px = (pixel - expected).abs().max_element();
            worst_px = worst_px.max(error_px);
            assert!(
                error_px <= PROJECT_TOLERANCE_PX,
                "{config_path} {}: {point} projects to {pixel}, OpenCV {expected} (error {error_px:e} px)",
                camera.name
            );
        }
    }
    println!("worst projection error vs OpenCV: {worst_px:e} px");
}

#[test]
fn unprojection_matches_opencv() {
    let golden = load_golden();
    let mut worst = 0.0_f64;
    for (reference, (config_path, camera)) in golden.cameras.iter().zip(example_cameras()) {
        for &[u, v, x_over_z, y_over_z] in &reference.unproject {
            let pixel = DVec2::new(u, v);
            let expected = DVec2::new(x_over_z, y_over_z);
            let ray = camera.model.unproject(pixel).unwrap_or_else(|| {
                panic!("{config_path} {}: {pixel} did not unproject", camera.name)
            });
            assert!(ray.z > 0.0, "{pixel}: OpenCV sees it in front, ray {ray}");
            let normalized = DVec2::new(ray.x / ray.z, ray.y / ray.z);
            let error = (normalized - expected).abs().max_element();
            worst = worst.max(error);
            assert!(
                error <= UNPROJECT_TOLERANCE_NORMALIZED,
                "{config_path} {}: {pixel} unprojects to {normalized}, OpenCV {expected} (error {error:e})",
                camera.name
            );
        }
    }
    println!("worst unprojection error vs OpenCV: {worst:e} (normalised)");
}
