//! Round trips of the Kannala-Brandt model (pixel -> ray -> pixel, ray -> pixel -> ray) on every
//! pixel of the example cameras and on random calibrations, and the ray table against the model.

use fisheye_depth::camera::{KannalaBrandt, KannalaBrandtParams, RayTable};
use glam::{DVec2, DVec3};
use proptest::prelude::*;

use crate::common::{example_cameras, SeededRng};

/// project(unproject(pixel)) must return within this many pixels.
const PIXEL_ROUND_TRIP_TOLERANCE_PX: f64 = 1e-6;
/// unproject(project(ray)) must return within this angle.
const RAY_ROUND_TRIP_TOLERANCE_RAD: f64 = 1e-9;
/// The ray table stores f32: a few f32 epsilons on unit-length components.
const RAY_TABLE_TOLERANCE: f64 = 4.0 * f32::EPSILON as f64;
const RANDOM_DIRECTION_COUNT: usize = 20_000;
/// At a fold theta_d(theta) is flat, so an f64 theta_d resolves theta only to about
/// sqrt(ulp(theta_d) / theta_d''(theta)) (1.3e-8 rad for the lens below). Random rays keep this far
/// from a fold, where the inverse is well conditioned again (< 1e-11 rad measured)...
const FOLD_BAND_RAD: f64 = 1e-4;
/// ...and rays inside the band are held to the f64 resolution there instead.
const FOLD_ROUND_TRIP_TOLERANCE_RAD: f64 = 1e-7;

/// Largest incidence angle the ray round trips sample: `theta_max`, less `FOLD_BAND_RAD` where the
/// polynomial folds there.
fn sampling_limit_rad(camera: &KannalaBrandt) -> f64 {
    if camera.theta_max() < std::f64::consts::PI {
        camera.theta_max() - FOLD_BAND_RAD
    } else {
        camera.theta_max()
    }
}

/// Angle between two directions, accurate for tiny angles too.
fn angle_between_rad(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

/// A direction with incidence angle uniform in solid angle up to `theta_max_rad`.
fn random_direction(rng: &mut SeededRng, theta_max_rad: f64) -> DVec3 {
    let theta = rng.uniform(theta_max_rad.cos(), 1.0).acos();
    let phi = rng.uniform(0.0, std::f64::consts::TAU);
    DVec3::new(
        theta.sin() * phi.cos(),
        theta.sin() * phi.sin(),
        theta.cos(),
    )
}

/// The pixel round-trip error, or why it is out of tolerance.
fn check_pixel_round_trip(camera: &KannalaBrandt, pixel: DVec2) -> Result<f64, String> {
    let ray = camera
        .unproject(pixel)
        .ok_or_else(|| format!("valid pixel {pixel} did not unproject"))?;
    if (ray.length() - 1.0).abs() > 1e-12 {
        return Err(format!("{pixel}: ray {ray} is not unit length"));
    }
    let back = camera
        .project(ray)
        .ok_or_else(|| format!("{pixel}: ray {ray} did not project"))?;
    let error_px = (back - pixel).length();
    if error_px > PIXEL_ROUND_TRIP_TOLERANCE_PX {
        return Err(format!("{pixel} -> {ray} -> {back}: error {error_px:e} px"));
    }
    Ok(error_px)
}

/// The ray round-trip error (rad), or why it is out of tolerance.
fn check_ray_round_trip(camera: &KannalaBrandt, point: DVec3) -> Result<f64, String> {
    let pixel = camera
        .project(point)
        .ok_or_else(|| format!("{point} within theta_max did not project"))?;
    let ray = camera
        .unproject(pixel)
        .ok_or_else(|| format!("{point} -> {pixel} did not unproject"))?;
    let error_rad = angle_between_rad(ray, point);
    if error_rad > RAY_ROUND_TRIP_TOLERANCE_RAD {
        return Err(format!(
            "{point} -> {pixel} -> {ray}: error {error_rad:e} rad (theta {:.6} rad, theta_max {:.6} rad)",
            point.truncate().length().atan2(point.z),
            camera.theta_max()
        ));
    }
    Ok(error_rad)
}

#[test]
fn every_pixel_round_trips() {
    for (config_path, camera) in example_cameras() {
        let model = &camera.model;
        let mut worst_px = 0.0_f64;
        let mut valid_count = 0_usize;
        for v in 0..model.height() {
            for u in 0..model.width() {
                let pixel = DVec2::new(f64::from(u), f64::from(v));
                if !model.is_valid_pixel(pixel) {
                    assert!(
                        model.unproject(pixel).is_none(),
                        "{config_path} {}: invalid pixel {pixel} unprojects",
                        camera.name
                    );
                    continue;
                }
                valid_count += 1;
                let error_px = check_pixel_round_trip(model, pixel)
                    .unwrap_or_else(|message| panic!("{config_path} {}: {message}", camera.name));
                worst_px = worst_px.max(error_px);
            }
        }
        assert!(valid_count > 0);
        println!(
            "{config_path} {}: {valid_count} valid pixels, worst pixel round trip {worst_px:e} px",
            camera.name
        );
    }
}

#[test]
fn random_directions_round_trip() {
    let mut rng = SeededRng::new(0x5EED_CA3E);
    for (config_path, camera) in example_cameras() {
        let model = &camera.model;
        let mut worst_rad = 0.0_f64;
        for _ in 0..RANDOM_DIRECTION_COUNT {
            let point =
                random_direction(&mut rng, sampling_limit_rad(model)) * rng.uniform(0.01, 100.0);
            let error_rad = check_ray_round_trip(model, point)
                .unwrap_or_else(|message| panic!("{config_path} {}: {message}", camera.name));
            worst_rad = worst_rad.max(error_rad);
        }
        println!(
            "{config_path} {}: theta_max {:.3} deg, worst ray round trip {worst_rad:e} rad",
            camera.name,
            model.theta_max().to_degrees()
        );
    }
}

#[test]
fn ray_table_agrees_with_unproject() {
    for (config_path, camera) in example_cameras() {
        let model = &camera.model;
        let table = RayTable::new(model);
        assert_eq!(
            (table.width(), table.height()),
            (model.width(), model.height())
        );
        let mut worst = 0.0_f64;
        for v in 0..model.height() {
            for u in 0..model.width() {
                let index = (v * model.width() + u) as usize;
                let pixel = DVec2::new(f64::from(u), f64::from(v));
                let context = format!("{config_path} {} pixel {pixel}", camera.name);
                assert_eq!(
                    table.valid()[index],
                    model.is_valid_pixel(pixel),
                    "{context}"
                );
                let stored = table.unit_rays()[index].map(f64::from);
                let z_plane = table.z_plane_rays()[index].map(f64::from);
                let Some(ray) = model.unproject(pixel).filter(|_| table.valid()[index]) else {
                    assert!(stored.iter().all(|c| c.is_nan()), "{context}: {stored:?}");
                    assert!(z_plane.iter().all(|c| c.is_nan()), "{context}: {z_plane:?}");
                    continue;
                };
                let error = (DVec3::from_array(stored) - ray).abs().max_element();
                worst = worst.max(error);
                assert!(
                    error <= RAY_TABLE_TOLERANCE,
                    "{context}: {stored:?} vs {ray}"
                );
                if ray.z > 1e-3 {
                    // z-plane coordinates grow like tan(theta): compare relative to their size.
                    let expected = DVec3::new(ray.x / ray.z, ray.y / ray.z, 1.0);
                    let relative = (DVec3::from_array(z_plane) - expected).abs().max_element()
                        / expected.abs().max_element();
                    assert!(
                        relative <= RAY_TABLE_TOLERANCE,
                        "{context}: {z_plane:?} vs {expected}"
                    );
                }
            }
        }
        println!(
            "{config_path} {}: worst ray table error {worst:e}",
            camera.name
        );
    }
}

#[test]
fn round_trips_up_to_a_fold() {
    // A strong lens whose polynomial folds at 103.5 deg, past the image corners.
    let camera = KannalaBrandt::new(KannalaBrandtParams {
        fx: 260.0,
        fy: 260.0,
        cx: 319.5,
        cy: 199.5,
        k: [0.08, -0.06, 0.01, -0.001],
        width: 640,
        height: 400,
    })
    .unwrap_or_else(|error| panic!("{error}"));
    let theta_max = camera.theta_max();
    assert!(theta_max < std::f64::consts::PI);
    for distance_rad in [0.0, 1e-12, 1e-9, 1e-7, 1e-5, FOLD_BAND_RAD, 1e-3, 1e-1] {
        let theta = theta_max - distance_rad;
        let point = DVec3::new(theta.sin() * 0.6, theta.sin() * 0.8, theta.cos());
        let pixel = camera
            .project(point)
            .unwrap_or_else(|| panic!("theta_max - {distance_rad:e}: did not project"));
        let ray = camera
            .unproject(pixel)
            .unwrap_or_else(|| panic!("theta_max - {distance_rad:e}: {pixel} did not unproject"));
        let error_rad = angle_between_rad(ray, point);
        let tolerance_rad = if distance_rad < FOLD_BAND_RAD {
            FOLD_ROUND_TRIP_TOLERANCE_RAD
        } else {
            RAY_ROUND_TRIP_TOLERANCE_RAD
        };
        assert!(
            error_rad <= tolerance_rad,
            "theta_max - {distance_rad:e}: error {error_rad:e} rad"
        );
        // The pixel side stays well conditioned: the flat polynomial hides the theta error.
        check_pixel_round_trip(&camera, pixel).unwrap_or_else(|message| panic!("{message}"));
    }
    let beyond = theta_max + 1e-3;
    assert!(camera
        .project(DVec3::new(beyond.sin(), 0.0, beyond.cos()))
        .is_none());
}

/// Calibrations in the range headset fisheyes use; those `KannalaBrandt::new` rejects (a fold
/// inside the image) are skipped by the tests.
fn calibration() -> impl Strategy<Value = KannalaBrandtParams> {
    (
        (100.0..500.0_f64, 100.0..500.0_f64),
        (64_u32..=1280, 64_u32..=1280),
        (-0.05..0.05_f64, -0.05..0.05_f64),
        (
            -0.1..0.1_f64,
            -0.03..0.03_f64,
            -0.01..0.01_f64,
            -0.002..0.002_f64,
        ),
    )
        .prop_map(
            |((fx, fy), (width, height), (cx_offset, cy_offset), (k1, k2, k3, k4))| {
                let (w, h) = (f64::from(width), f64::from(height));
                KannalaBrandtParams {
                    fx,
                    fy,
                    cx: (w - 1.0) / 2.0 + cx_offset * w,
                    cy: (h - 1.0) / 2.0 + cy_offset * h,
                    k: [k1, k2, k3, k4],
                    width,
                    height,
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 256,
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_calibrations_round_trip(
        params in calibration(),
        pixel_fractions in prop::collection::vec((0.0..=1.0_f64, 0.0..=1.0_f64), 32),
        directions in prop::collection::vec((0.0..=1.0_f64, 0.0..std::f64::consts::TAU, 0.01..100.0_f64), 32),
    ) {
        let camera = KannalaBrandt::new(params);
        prop_assume!(camera.is_ok());
        let Ok(camera) = camera else { unreachable!() };
        for (fu, fv) in pixel_fractions {
            let pixel = DVec2::new(
                -0.5 + fu * f64::from(params.width),
                -0.5 + fv * f64::from(params.height),
            );
            if camera.is_valid_pixel(pixel) {
                check_pixel_round_trip(&camera, pixel).map_err(TestCaseError::fail)?;
            } else {
                // Inside the image but past the fold.
                prop_assert!(camera.unproject(pixel).is_none(), "invalid pixel {} unprojects", pixel);
            }
        }
        for (cos_fraction, phi, depth_m) in directions {
            // Uniform in solid angle up to theta_max, short of a fold.
            let theta_limit = sampling_limit_rad(&camera);
            let cos_theta = 1.0 - cos_fraction * (1.0 - theta_limit.cos());
            let theta = cos_theta.clamp(-1.0, 1.0).acos().min(theta_limit);
            let point = DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()) * depth_m;
            check_ray_round_trip(&camera, point).map_err(TestCaseError::fail)?;
        }
    }
}
