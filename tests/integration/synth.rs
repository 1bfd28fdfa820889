//! The synthetic camera: exact depth, planar labels, determinism, the `synth` dataset command,
//! and the `.npy` files it writes.

use std::path::Path;
use std::process::Command;

use glam::{DAffine3, DMat3, DVec3};

use fisheye_depth::camera::{KannalaBrandt, KannalaBrandtParams, RayTable};
use fisheye_depth::capture::synthetic::SyntheticSource;
use fisheye_depth::config::Config;
use fisheye_depth::npy::{self, NpyError};
use fisheye_depth::synth::scene::{BODY_FIRST_LABEL, ROOM_FIRST_LABEL, STRUCTURE_FIRST_LABEL};
use fisheye_depth::synth::trajectory::look_rotation;
use fisheye_depth::synth::{Condition, FrameOut, Renderer, Room, SceneKind, SynthSettings};

fn default_camera() -> KannalaBrandt {
    Config::synthetic_default().cameras[0].model
}

fn render_truth(
    camera: &KannalaBrandt,
    room: &Room,
    world_from_camera: &DAffine3,
) -> (Vec<u8>, Vec<f32>, Vec<u16>) {
    let pixel_count = camera.width() as usize * camera.height() as usize;
    let mut image = vec![0; pixel_count];
    let mut depth = vec![0.0; pixel_count];
    let mut labels = vec![0; pixel_count];
    Renderer::new(camera, false)
        .render(
            room,
            world_from_camera,
            Condition::Normal,
            (0, 0),
            FrameOut {
                image: &mut image,
                depth_m: Some(&mut depth),
                labels: Some(&mut labels),
            },
        )
        .expect("buffers of the camera's size");
    (image, depth, labels)
}

#[test]
fn a_camera_facing_a_wall_sees_its_distance_on_every_wall_pixel() {
    let camera = default_camera();
    let room = Room::shoebox(DVec3::new(12.0, 9.0, 3.0));
    // The +x wall has label 1 + 2 * axis + side = 2.
    let wall_label = ROOM_FIRST_LABEL + 1;
    for (x, distance_m) in [(10.0, 2.0), (8.5, 3.5), (4.0, 8.0)] {
        let pose =
            DAffine3::from_mat3_translation(look_rotation(0.0, 0.0, 0.0), DVec3::new(x, 4.5, 1.5));
        let (_, depth, labels) = render_truth(&camera, &room, &pose);
        let mut wall_pixels = 0;
        for (&label, &z) in labels.iter().zip(&depth) {
            if label == wall_label {
                wall_pixels += 1;
                let error = (f64::from(z) - distance_m).abs() / distance_m;
                assert!(error < 1e-5, "wall at {distance_m} m: z = {z}");
            }
        }
        assert!(
            wall_pixels > 10_000,
            "only {wall_pixels} wall pixels at {distance_m} m"
        );
    }
}

/// Relative RMS distance of points from their best-fit plane.
fn plane_residual(points: &[DVec3]) -> f64 {
    let centroid = points.iter().copied().sum::<DVec3>() / points.len() as f64;
    let mut covariance = DMat3::ZERO;
    for p in points {
        let d = *p - centroid;
        covariance += DMat3::from_cols(d * d.x, d * d.y, d * d.z);
    }
    covariance /= points.len() as f64;
    // The plane normal is the eigenvector of the smallest eigenvalue: inverse iteration.
    let spread = covariance.x_axis.x + covariance.y_axis.y + covariance.z_axis.z;
    let inverse = (covariance + DMat3::IDENTITY * spread * 1e-12).inverse();
    let mut normal = DVec3::new(0.3, 0.5, 0.8).normalize();
    for _ in 0..50 {
        normal = (inverse * normal).normalize();
    }
    let residual = points
        .iter()
        .map(|p| (*p - centroid).dot(normal).powi(2))
        .sum::<f64>()
        / points.len() as f64;
    (residual / spread).sqrt()
}

#[test]
fn every_label_region_is_planar() {
    let camera = default_camera();
    let table = RayTable::new(&camera);
    let mut source = SyntheticSource::new(
        &camera,
        SynthSettings {
            room: 5,
            seed: 9,
            ..SynthSettings::default()
        },
        None,
    );
    let pixel_count = camera.width() as usize * camera.height() as usize;
    let (mut image, mut depth, mut labels) = (
        vec![0; pixel_count],
        vec![0.0; pixel_count],
        vec![0; pixel_count],
    );
    for _ in 0..2 {
        source
            .next_with_truth(&mut image, Some(&mut depth), Some(&mut labels))
            .expect("frame");
    }
    let max_label = usize::from(*labels.iter().max().expect("pixels"));
    let mut regions: Vec<Vec<DVec3>> = vec![Vec::new(); max_label + 1];
    for index in 0..pixel_count {
        let ray = table.z_plane_rays()[index];
        if labels[index] == 0 {
            assert!(depth[index].is_nan());
            continue;
        }
        let ray = DVec3::new(f64::from(ray[0]), f64::from(ray[1]), f64::from(ray[2]));
        regions[usize::from(labels[index])].push(ray * f64::from(depth[index]));
    }
    let mut checked = 0;
    for (label, points) in regions.iter().enumerate() {
        if points.len() < 50 {
            continue;
        }
        let residual = plane_residual(points);
        assert!(
            residual < 1e-5,
            "label {label}: relative RMS residual {residual:e}"
        );
        checked += 1;
    }
    assert!(checked >= 8, "only {checked} label regions large enough");
}

fn frame_bytes(settings: SynthSettings) -> (Vec<u8>, Vec<f32>) {
    let camera = KannalaBrandt::new(KannalaBrandtParams {
        fx: 90.0,
        fy: 90.0,
        cx: 95.5,
        cy: 59.5,
        k: [-0.01, 0.002, 0.0, 0.0],
        width: 192,
        height: 120,
    })
    .expect("valid camera");
    let mut source = SyntheticSource::new(&camera, settings, None);
    let (mut image, mut depth) = (vec![0; 192 * 120], vec![0.0; 192 * 120]);
    for _ in 0..3 {
        source
            .next_with_truth(&mut image, Some(&mut depth), None)
            .expect("frame");
    }
    (image, depth)
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_differs() {
    for condition in Condition::ALL {
        let settings = SynthSettings {
            seed: 4,
            room: 2,
            condition,
            supersample: condition == Condition::Normal,
            ..SynthSettings::default()
        };
        let (image, depth) = frame_bytes(settings);
        let (again_image, again_depth) = frame_bytes(settings);
        assert_eq!(image, again_image, "{condition:?}");
        let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&depth), bits(&again_depth), "{condition:?}");
        let (other_image, other_depth) = frame_bytes(SynthSettings {
            seed: 5,
            ..settings
        });
        assert_ne!(image, other_image, "{condition:?}");
        assert_ne!(bits(&depth), bits(&other_depth), "{condition:?}");
    }
}

#[test]
fn the_synth_command_writes_a_complete_stereo_sequence() {
    let out = tempfile::tempdir().expect("temp dir");
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/glasses.toml");
    let status = Command::new(env!("CARGO_BIN_EXE_fisheye-depth"))
        .args([
            "synth",
            "--frames",
            "2",
            "--seed",
            "3",
            "--condition",
            "low-light",
            "--stereo",
        ])
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(out.path())
        .status()
        .expect("run the binary");
    assert!(status.success());
    let mav = out.path().join("mav0");
    for cam in ["cam0", "cam1"] {
        let dir = mav.join(cam);
        let csv = std::fs::read_to_string(dir.join("data.csv")).expect("data.csv");
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("#timestamp [ns],filename"));
        let rows: Vec<(u64, String)> = lines
            .map(|line| {
                let (ts, name) = line.split_once(',').expect("two columns");
                (ts.parse().expect("timestamp"), name.to_owned())
            })
            .collect();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1].0 - rows[0].0, 33_333_333);
        for (ts, name) in &rows {
            assert_eq!(name, &format!("{ts}.png"));
            let image = image::open(dir.join("data").join(name)).expect("png");
            assert_eq!((image.width(), image.height()), (640, 400));
            assert!(matches!(image, image::DynamicImage::ImageLuma8(_)));
            let labels = image::open(dir.join("labels").join(name)).expect("label png");
            assert!(matches!(labels, image::DynamicImage::ImageLuma16(_)));
            for sub in ["depth", "teacher"] {
                let array =
                    npy::read_f32_hw(&dir.join(sub).join(format!("{ts}.npy"))).expect("npy");
                assert_eq!((array.height, array.width), (400, 640));
                assert!(array.data.iter().any(|v| v.is_finite()));
            }
        }
        let yaml: yaml_serde::Value =
            yaml_serde::from_str(&std::fs::read_to_string(dir.join("sensor.yaml")).expect("yaml"))
                .expect("valid YAML");
        assert_eq!(yaml["sensor_type"].as_str(), Some("camera"));
        assert_eq!(yaml["distortion_model"].as_str(), Some("equidistant"));
        assert_eq!(yaml["T_BS"]["data"].as_sequence().map(Vec::len), Some(16));
        assert_eq!(yaml["resolution"][0].as_u64(), Some(640));
        assert_eq!(yaml["intrinsics"].as_sequence().map(Vec::len), Some(4));
    }
    // cam1 of glasses.toml sits 3.2 cm right of the body centre.
    let yaml: yaml_serde::Value =
        yaml_serde::from_str(&std::fs::read_to_string(mav.join("cam1/sensor.yaml")).expect("yaml"))
            .expect("valid YAML");
    assert!((yaml["T_BS"]["data"][3].as_f64().expect("tx") - 0.032).abs() < 1e-12);
    let groundtruth =
        std::fs::read_to_string(mav.join("state_groundtruth_estimate0/data.csv")).expect("gt");
    let rows: Vec<Vec<f64>> = groundtruth
        .lines()
        .skip(1)
        .map(|line| {
            line.split(',')
                .map(|v| v.trim().parse().expect("number"))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 2);
    for row in &rows {
        assert_eq!(row.len(), 17);
        let q_norm = (row[4] * row[4] + row[5] * row[5] + row[6] * row[6] + row[7] * row[7]).sqrt();
        assert!((q_norm - 1.0).abs() < 1e-6);
    }
    let dataset: toml::Value =
        toml::from_str(&std::fs::read_to_string(out.path().join("dataset.toml")).expect("toml"))
            .expect("valid TOML");
    assert_eq!(dataset["condition"].as_str(), Some("low-light"));
    assert_eq!(dataset["frames"].as_integer(), Some(2));
    assert_eq!(dataset["room"].as_integer(), Some(3));
}

/// A varied sequence: hands in front of the camera in some frames (exact, positive depth, labels
/// from BODY_FIRST_LABEL), structural boxes somewhere, the camera never close to a surface, and
/// every planar label still planar.
#[test]
fn varied_scenes_show_hands_and_structure_with_exact_depth() {
    let camera = default_camera();
    let table = RayTable::new(&camera);
    let pixel_count = camera.width() as usize * camera.height() as usize;
    let (mut image, mut depth, mut labels) = (
        vec![0; pixel_count],
        vec![0.0; pixel_count],
        vec![0; pixel_count],
    );
    let (mut frames_with_hands, mut hand_pixels_near, mut structure_pixels) = (0, 0, 0);
    let mut frames = 0;
    // Rooms 0..6 hold L-shapes and pillars (the structure's labels); every 10th frame of 20 s.
    for seed in 0..6 {
        let settings = SynthSettings {
            seed,
            room: seed,
            scene: SceneKind::Varied,
            ..SynthSettings::default()
        };
        let mut source = SyntheticSource::new(&camera, settings, Some(600));
        let room = source.rig().room().clone();
        let mut frame = 0;
        while let Some(truth) = source
            .next_with_truth(&mut image, Some(&mut depth), Some(&mut labels))
            .expect("frame")
        {
            frame += 1;
            if frame % 10 != 1 {
                continue;
            }
            frames += 1;
            assert!(
                room.clearance(truth.world_from_camera.translation) >= 0.15,
                "seed {seed} frame {frame}: the camera is too close to a surface"
            );
            let mut hands = false;
            let mut regions: std::collections::HashMap<u16, Vec<DVec3>> =
                std::collections::HashMap::new();
            for index in 0..pixel_count {
                let label = labels[index];
                let z = depth[index];
                if label == 0 {
                    assert!(z.is_nan());
                    continue;
                }
                assert!(z.is_finite() && z > 0.0, "label {label}: depth {z}");
                if label >= BODY_FIRST_LABEL {
                    hands = true;
                    if (0.2..=0.8).contains(&z) {
                        hand_pixels_near += 1;
                    }
                } else {
                    if label >= STRUCTURE_FIRST_LABEL {
                        structure_pixels += 1;
                    }
                    if frame % 100 == 1 {
                        let ray = table.z_plane_rays()[index];
                        let ray =
                            DVec3::new(f64::from(ray[0]), f64::from(ray[1]), f64::from(ray[2]));
                        regions.entry(label).or_default().push(ray * f64::from(z));
                    }
                }
            }
            frames_with_hands += usize::from(hands);
            for (label, points) in &regions {
                if points.len() >= 50 {
                    let residual = plane_residual(points);
                    assert!(residual < 1e-5, "label {label}: residual {residual:e}");
                }
            }
        }
    }
    assert!(
        frames_with_hands * 10 > frames,
        "hands in {frames_with_hands} of {frames} frames"
    );
    assert!(hand_pixels_near > 1000, "{hand_pixels_near}");
    assert!(structure_pixels > 1000, "{structure_pixels}");
}

#[test]
fn npy_round_trips_both_shapes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let hw: Vec<f32> = (0..6)
        .map(|i| i as f32 - 2.5)
        .chain([f32::NAN])
        .take(6)
        .collect();
    let path = dir.path().join("hw.npy");
    npy::write_f32_hw(&path, 2, 3, &hw).expect("write");
    let read = npy::read_f32_hw(&path).expect("read");
    assert_eq!((read.height, read.width), (2, 3));
    assert_eq!(read.data, hw);
    let hw3: Vec<f32> = (0..24).map(|i| i as f32 * 0.25).collect();
    let path = dir.path().join("hw3.npy");
    npy::write_f32_hw3(&path, 2, 4, &hw3).expect("write");
    let read = npy::read_f32_hw3(&path).expect("read");
    assert_eq!((read.height, read.width, read.data), (2, 4, hw3));
    assert!(matches!(
        npy::read_f32_hw(&path),
        Err(NpyError::WrongShape { found, .. }) if found == vec![2, 4, 3]
    ));
}

#[test]
fn npy_bad_inputs_are_refused_with_their_error() {
    let dir = tempfile::tempdir().expect("temp dir");
    let good = npy::encode_f32(&[2, 2], &[1.0, 2.0, 3.0, 4.0]);
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).expect("write fixture");
        path
    };

    let mut bad_magic = good.clone();
    bad_magic[1] = b'X';
    let path = write("magic.npy", &bad_magic);
    let error = npy::read_f32_hw(&path).expect_err("bad magic");
    assert!(matches!(error, NpyError::BadMagic { .. }));
    assert!(error.to_string().contains("magic.npy"), "{error}");

    let mut wrong_dtype = good.clone();
    let at = good
        .windows(3)
        .position(|w| w == b"<f4")
        .expect("descr in header");
    wrong_dtype[at + 2] = b'8';
    let error = npy::read_f32_hw(&write("dtype.npy", &wrong_dtype)).expect_err("f8");
    assert!(
        matches!(&error, NpyError::BadHeader { field: "descr", found, .. } if found.contains("<f8")),
        "{error}"
    );

    let three_d = npy::encode_f32(&[1, 2, 2], &[1.0, 2.0, 3.0, 4.0]);
    let error = npy::read_f32_hw(&write("shape.npy", &three_d)).expect_err("3-D");
    assert!(matches!(error, NpyError::WrongShape { .. }), "{error}");
    let error = npy::read_f32_hw3(&write("shape3.npy", &good)).expect_err("2-D as 3-D");
    assert!(matches!(error, NpyError::WrongShape { .. }), "{error}");

    let error = npy::read_f32_hw(&write("short.npy", &good[..good.len() - 3])).expect_err("short");
    assert!(
        matches!(
            error,
            NpyError::DataLength {
                expected: 16,
                found: 13,
                ..
            }
        ),
        "{error}"
    );

    let mut huge_header = b"\x93NUMPY\x02\x00".to_vec();
    huge_header.extend_from_slice(&u32::MAX.to_le_bytes());
    huge_header.extend_from_slice(b"{'descr': '<f4'");
    let error = npy::read_f32_hw(&write("header.npy", &huge_header)).expect_err("huge header");
    assert!(matches!(error, NpyError::HeaderTooLarge { .. }), "{error}");

    let huge_shape = npy::encode_f32(&[1 << 30, 1 << 30], &[]);
    let error = npy::read_f32_hw(&write("elements.npy", &huge_shape)).expect_err("huge shape");
    assert!(matches!(error, NpyError::TooManyElements { .. }), "{error}");

    let mut version = good.clone();
    version[6] = 9;
    let error = npy::read_f32_hw(&write("version.npy", &version)).expect_err("version");
    assert!(
        matches!(error, NpyError::UnsupportedVersion { major: 9, .. }),
        "{error}"
    );
}
