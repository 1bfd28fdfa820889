//! Canonical-lens resampling (crates/fisheye-depth/src/infer/lens.rs): its tables against OpenCV's
//! `cv::fisheye` (tests/golden/make_lens_golden.py), a depth map and a frame carried between two
//! lenses and back, and `infer` on a camera of another lens than the student's.

use std::path::Path;

use fisheye_depth::camera::{KannalaBrandt, KannalaBrandtParams, RayTable};
use fisheye_depth::config::synthetic_camera_params;
use fisheye_depth::infer::lens::{self, OUTSIDE};
use fisheye_depth::infer::{DepthBounds, FrameFit, InputChannels, Postprocessor, Preprocessor};
use glam::DVec3;
use serde::Deserialize;

use crate::common::{binary, repo_path};

/// The f32 rays move a projected pixel by about 1e-7 rad * fx; 1e-3 px is far above that.
const GOLDEN_TOLERANCE_PX: f64 = 1e-3;

#[derive(Deserialize)]
struct Golden {
    pairs: Vec<GoldenPair>,
}

#[derive(Deserialize)]
struct GoldenPair {
    destination: GoldenCamera,
    source: GoldenCamera,
    /// Rows [u_dst, v_dst, u_src, v_src].
    rows: Vec<[f64; 4]>,
}

#[derive(Deserialize)]
struct GoldenCamera {
    config: String,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    k: [f64; 4],
    width: u32,
    height: u32,
}

impl GoldenCamera {
    fn model(&self) -> KannalaBrandt {
        KannalaBrandt::new(KannalaBrandtParams {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            k: self.k,
            width: self.width,
            height: self.height,
        })
        .expect("valid golden camera")
    }
}

fn tum_vi() -> KannalaBrandt {
    let config =
        fisheye_depth::config::Config::load(&repo_path("configs/tum-vi-512.toml")).expect("loads");
    config.cameras[0].model
}

#[test]
fn the_tables_match_opencv() {
    let text = std::fs::read_to_string(repo_path("tests/golden/lens_opencv.json")).expect("golden");
    let golden: Golden = serde_json::from_str(&text).expect("JSON");
    assert_eq!(golden.pairs.len(), 3);
    for pair in &golden.pairs {
        let (destination, source) = (pair.destination.model(), pair.source.model());
        let taps = lens::point_taps(&RayTable::new(&destination), &source);
        let (width, height) = (f64::from(source.width()), f64::from(source.height()));
        let (mut inside, mut outside) = (0, 0);
        for row in &pair.rows {
            let index = row[1] as usize * destination.width() as usize + row[0] as usize;
            let tap = taps[index];
            let context = format!(
                "{} -> {}: pixel ({}, {})",
                pair.destination.config, pair.source.config, row[0], row[1]
            );
            let beyond = |v: f64, size: f64| v < -0.5 || v > size - 0.5;
            if beyond(row[2], width) || beyond(row[3], height) {
                assert_eq!(tap.index, OUTSIDE, "{context}: OpenCV puts it outside");
                outside += 1;
                continue;
            }
            assert_ne!(tap.index, OUTSIDE, "{context}");
            let x = f64::from(tap.index % source.width()) + f64::from(tap.wx);
            let y = f64::from(tap.index / source.width()) + f64::from(tap.wy);
            assert!(
                (x - row[2]).abs() < GOLDEN_TOLERANCE_PX
                    && (y - row[3]).abs() < GOLDEN_TOLERANCE_PX,
                "{context}: ({x}, {y}) against OpenCV's ({}, {})",
                row[2],
                row[3]
            );
            inside += 1;
        }
        assert!(
            inside > 100,
            "{}: {inside} rows inside",
            pair.destination.config
        );
        let _ = outside;
    }
}

/// A scene given per direction: the distance along the ray and the brightness.
fn range_m(ray: DVec3) -> f64 {
    2.0 + 0.8 * ray.x - 0.5 * ray.y
}

fn brightness(ray: DVec3) -> f64 {
    128.0 + 90.0 * ray.x + 30.0 * ray.y
}

fn ray_of(rays: &RayTable, i: usize) -> DVec3 {
    let r = rays.unit_rays()[i];
    DVec3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2]))
}

#[test]
fn a_depth_map_keeps_its_range_between_two_lenses_and_is_nan_outside_the_overlap() {
    let training = KannalaBrandt::new(synthetic_camera_params()).expect("valid");
    let sensor = tum_vi();
    let sensor_rays = RayTable::new(&sensor);
    let mut pre = Preprocessor::resampled(
        &sensor,
        &training,
        320,
        192,
        FrameFit::Resize,
        InputChannels::Gray1,
    )
    .expect("fits");
    let network_rays = RayTable::new(pre.network_camera());
    // Forward: a frame rendered through the TUM VI lens, seen through the training lens.
    let frame: Vec<u8> = (0..sensor_rays.valid().len())
        .map(|i| {
            if sensor_rays.valid()[i] {
                brightness(ray_of(&sensor_rays, i)).round() as u8
            } else {
                0
            }
        })
        .collect();
    let mut input = vec![0.0; pre.input_len()];
    pre.run(&frame, &mut input).expect("runs");
    let mut worst = 0.0f64;
    for (i, value) in input.iter().enumerate() {
        let expected = brightness(ray_of(&network_rays, i)) / 255.0;
        worst = worst.max((f64::from(*value) - expected).abs());
    }
    // Rounding to 8 bits (0.5 / 255) and the bilinear interpolation of a smooth image.
    assert!(worst < 1.5 / 255.0, "frame off by {worst}");

    // Back: the network's z-depth of the scene, as disparity, onto the TUM VI pixels.
    let bounds = DepthBounds::from_range(0.1, 100.0);
    let disparity: Vec<f32> = (0..network_rays.valid().len())
        .map(|i| {
            let ray = ray_of(&network_rays, i);
            let z = range_m(ray) * ray.z;
            ((1.0 / z - f64::from(bounds.offset)) / f64::from(bounds.scale)) as f32
        })
        .collect();
    let mut post = Postprocessor::resampled(&sensor_rays, pre.network_camera(), bounds);
    let mut depth = vec![0.0; sensor_rays.valid().len()];
    let stats = post.run(&disparity, &mut depth).expect("runs");
    let taps = lens::point_taps(&sensor_rays, pre.network_camera());
    let mut worst = 0.0f64;
    for (i, &z) in depth.iter().enumerate() {
        if taps[i].index == OUTSIDE || !sensor_rays.valid()[i] {
            assert!(z.is_nan(), "pixel {i} is outside the overlap");
            continue;
        }
        let ray = ray_of(&sensor_rays, i);
        let range = f64::from(z) / ray.z;
        worst = worst.max((range - range_m(ray)).abs() / range_m(ray));
    }
    // Bilinear interpolation of the disparity between network pixels 1/147 rad apart.
    assert!(worst < 1e-3, "range off by {worst} (relative)");
    let seen = taps.iter().filter(|t| t.index != OUTSIDE).count();
    assert_eq!(stats.valid_pixels, seen);
    assert!(
        seen > 40_000 && seen < sensor_rays.valid().len() / 2,
        "{seen}"
    );
}

#[test]
fn infer_resamples_another_lens_into_the_students_and_says_so() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("tum");
    let config = repo_path("configs/tum-vi-512.toml");
    crate::common::synth(&config, &data, &["--frames", "2", "--seed", "3"]);
    let run = |model: &Path, extra: &[&str]| {
        let out = dir.path().join(format!("out-{}", extra.len()));
        let output = binary()
            .env("RUST_LOG", "info")
            .args(["infer", "--backend", "tract", "--save", "depth", "--config"])
            .arg(&config)
            .arg("--model")
            .arg(model)
            .arg("--source")
            .arg(&data)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .expect("infer");
        let log = String::from_utf8_lossy(&output.stderr).into_owned();
        assert!(output.status.success(), "{log}");
        (out, log)
    };
    let light = repo_path("models/student-r18w50-320x192.onnx");
    let (out, log) = run(&light, &[]);
    assert!(log.contains("lens resampling on"), "{log}");
    let depth_dir = out.join("depth");
    let first = std::fs::read_dir(&depth_dir)
        .expect("depth/")
        .next()
        .expect("a map")
        .expect("entry")
        .path();
    let map = fisheye_depth::npy::read_f32_hw(&first).expect("npy");
    assert_eq!((map.width, map.height), (512, 512));
    // The centre is seen through the student's lens; the corners (past 90 degrees) are not.
    assert!(map.data[256 * 512 + 255].is_finite());
    assert!(map.data[0].is_nan() && map.data[512 * 512 - 1].is_nan());
    // A model that records no training camera runs the frame through its own lens, with a warning.
    let (_, log) = run(&crate::common::tiny_model(), &["--frames", "1"]);
    assert!(log.contains("records no training camera"), "{log}");
}

#[test]
fn the_choice_follows_the_camera_and_the_switch() {
    use fisheye_depth::config::Config;
    use fisheye_depth::infer::lens::LensChoice;
    let choice = |config: &str, resampling: bool| {
        let mut config = Config::load(&repo_path(config)).expect("loads");
        config.model.lens_resampling = resampling;
        lens::choose_lens(&config.cameras[0].model, &config.model)
            .expect("reads")
            .1
    };
    assert_eq!(choice("configs/synthetic.toml", true), LensChoice::Same);
    assert_eq!(
        choice("configs/tum-vi-512.toml", true),
        LensChoice::Resampled
    );
    assert_eq!(
        choice("configs/tum-vi-512.toml", false),
        LensChoice::Disabled
    );
    assert_eq!(
        choice("configs/fisheye-150-640x480.toml", true),
        LensChoice::Resampled
    );
}
