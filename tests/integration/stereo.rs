//! Metric scale from the stereo partner (crates/fisheye-depth/src/stereo) on rendered pairs of
//! the example rig (configs/glasses.toml: two 640x400 fisheyes 6.4 cm apart, toed out 10 degrees
//! each): the scale of a depth map off by a known factor is found, a wrong extrinsic is unsure
//! rather than wrong, and cameras that do not overlap are refused.

use std::path::Path;

use fisheye_depth::camera::KannalaBrandt;
use fisheye_depth::config::Config;
use fisheye_depth::stereo::{FilterSettings, StereoError, StereoScale, SweepSettings};
use fisheye_depth::synth::{Condition, FrameOut, SceneKind, SynthSettings, SyntheticRig};
use glam::{DAffine3, DQuat, DVec3};

use crate::common::repo_path;

fn min_confidence() -> f64 {
    FilterSettings::default().min_confidence
}

struct Pair {
    image0: Vec<u8>,
    depth0: Vec<f32>,
    image1: Vec<u8>,
}

fn rig() -> (Vec<(KannalaBrandt, DAffine3)>, DAffine3) {
    let config = Config::load(&repo_path("configs/glasses.toml")).expect("loads");
    let cameras: Vec<_> = config
        .cameras
        .iter()
        .map(|c| (c.model, c.body_from_camera.expect("posed")))
        .collect();
    let partner_from_camera = cameras[1].1.inverse() * cameras[0].1;
    (cameras, partner_from_camera)
}

fn render(seed: u64, frames: &[u64], condition: Condition) -> Vec<Pair> {
    let (cameras, _) = rig();
    let settings = SynthSettings {
        seed,
        room: seed,
        condition,
        scene: SceneKind::Standard,
        ..SynthSettings::default()
    };
    let mut synth = SyntheticRig::new(&cameras, settings);
    let n = 640 * 400;
    frames
        .iter()
        .map(|&frame| {
            let (mut image0, mut depth0, mut image1) = (vec![0; n], vec![0.0; n], vec![0; n]);
            synth
                .render(
                    0,
                    frame,
                    FrameOut {
                        image: &mut image0,
                        depth_m: Some(&mut depth0),
                        labels: None,
                    },
                )
                .expect("cam0");
            synth
                .render(
                    1,
                    frame,
                    FrameOut {
                        image: &mut image1,
                        depth_m: None,
                        labels: None,
                    },
                )
                .expect("cam1");
            Pair {
                image0,
                depth0,
                image1,
            }
        })
        .collect()
}

#[test]
fn the_scale_of_a_depth_map_off_by_a_known_factor_is_found() {
    let (cameras, partner_from_camera) = rig();
    let mut stereo = StereoScale::new(
        &cameras[0].0,
        &cameras[1].0,
        partner_from_camera,
        SweepSettings::default(),
    )
    .expect("overlapping rig");
    for (seed, condition) in [
        (3, Condition::Normal),
        (11, Condition::LowLight),
        (20, Condition::Normal),
    ] {
        for pair in render(seed, &[5, 45], condition) {
            for true_scale in [0.37, 2.7] {
                // The student's depth: the truth over the unknown factor, bent by 10 % across
                // the image as a student's shape errors would.
                let student: Vec<f32> = pair
                    .depth0
                    .iter()
                    .enumerate()
                    .map(|(i, &d)| {
                        let u = (i % 640) as f32 / 640.0;
                        d / true_scale * (0.95 + 0.1 * u)
                    })
                    .collect();
                let m = stereo
                    .measure(&student, &pair.image0, &pair.image1)
                    .expect("a measurement");
                let ratio = m.scale / f64::from(true_scale);
                assert!(
                    (ratio - 1.0).abs() < 0.05,
                    "seed {seed} {condition:?}: scale {} for {true_scale} ({m:?})",
                    m.scale
                );
                assert!(m.confidence > min_confidence() && m.points > 200, "{m:?}");
            }
        }
    }
}

#[test]
fn a_wrong_extrinsic_is_unsure_and_no_overlap_is_refused() {
    let (cameras, partner_from_camera) = rig();
    let pairs = render(3, &[5], Condition::Normal);
    let pair = &pairs[0];
    let right = StereoScale::new(
        &cameras[0].0,
        &cameras[1].0,
        partner_from_camera,
        SweepSettings::default(),
    )
    .expect("rig")
    .measure(&pair.depth0, &pair.image0, &pair.image1)
    .expect("measured");
    // The partner put on the other side (baseline sign flipped): the epipolar curves are wrong.
    let mut flipped = partner_from_camera;
    flipped.translation = -flipped.translation;
    let wrong = StereoScale::new(
        &cameras[0].0,
        &cameras[1].0,
        flipped,
        SweepSettings::default(),
    )
    .expect("still overlapping")
    .measure(&pair.depth0, &pair.image0, &pair.image1);
    // Measured: 0.04 against 0.31 (and 0.11..0.15 for the low-light frames above): the filter
    // refuses it, so the scale stays unknown (and flagged) rather than wrong.
    if let Some(wrong) = wrong {
        assert!(
            wrong.confidence < min_confidence() && right.confidence > min_confidence(),
            "wrong {wrong:?} against right {right:?}"
        );
    }
    // A partner looking backwards sees nothing of the camera's view.
    let backwards = DAffine3::from_rotation_translation(
        DQuat::from_rotation_y(std::f64::consts::PI),
        DVec3::new(0.064, 0.0, 0.0),
    );
    let error = StereoScale::new(
        &cameras[0].0,
        &cameras[1].0,
        backwards,
        SweepSettings::default(),
    )
    .err()
    .expect("refused");
    assert!(matches!(error, StereoError::NoOverlap { .. }), "{error}");
    assert!(error.to_string().contains("do not overlap"));
}

/// `infer --partner PARTNER` with the light student on tract, depth saved.
fn infer_with_partner(
    config: &Path,
    data: &Path,
    out: &Path,
    partner: &str,
) -> std::process::Output {
    infer_with_partner_args(config, data, out, partner, &[])
}

/// The `scale.csv` an `infer --partner` run wrote into `out`, once the run succeeded.
fn scale_csv(run: &std::process::Output, out: &Path) -> String {
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    std::fs::read_to_string(out.join("scale.csv")).expect("scale.csv")
}

/// `infer_with_partner` with more arguments for `infer`.
fn infer_with_partner_args(
    config: &Path,
    data: &Path,
    out: &Path,
    partner: &str,
    extra: &[&str],
) -> std::process::Output {
    crate::common::binary()
        .args([
            "infer",
            "--backend",
            "tract",
            "--save",
            "depth",
            "--partner",
            partner,
        ])
        .args(extra)
        .arg("--config")
        .arg(config)
        .arg("--model")
        .arg(repo_path("models/student-r18w50-320x192.onnx"))
        .arg("--source")
        .arg(data)
        .arg("--out")
        .arg(out)
        .output()
        .expect("infer")
}

#[test]
fn infer_with_a_partner_writes_metric_depth_and_its_scales() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("pair");
    let config = repo_path("configs/glasses.toml");
    crate::common::synth(
        &config,
        &data,
        &["--stereo", "--frames", "3", "--seed", "3"],
    );
    let out = dir.path().join("out");
    let infer = |partner: &str| infer_with_partner(&config, &data, &out, partner);
    let run = infer("cam1");
    let csv = scale_csv(&run, &out);
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 3, "{csv}");
    assert!(rows.iter().all(|r| r.contains(",stereo,")), "{csv}");
    // Metric: the truth over the prediction is near 1 (median over the valid pixels).
    let truth_dir = data.join("mav0/cam0/depth");
    for entry in std::fs::read_dir(out.join("depth")).expect("depth/") {
        let path = entry.expect("entry").path();
        let predicted = fisheye_depth::npy::read_f32_hw(&path).expect("npy");
        let truth =
            fisheye_depth::npy::read_f32_hw(&truth_dir.join(path.file_name().expect("name")))
                .expect("truth");
        let mut ratios: Vec<f32> = predicted
            .data
            .iter()
            .zip(&truth.data)
            .filter(|(p, t)| p.is_finite() && t.is_finite() && **t > 0.05)
            .map(|(p, t)| t / p)
            .collect();
        ratios.sort_by(f32::total_cmp);
        let median = ratios[ratios.len() / 2];
        assert!(
            (median - 1.0).abs() < 0.15,
            "{}: truth / prediction {median}",
            path.display()
        );
    }
    let wrong = infer("cam7");
    assert!(!wrong.status.success());
    let text = String::from_utf8_lossy(&wrong.stderr);
    assert!(text.contains("no camera `cam7`"), "{text}");
}

/// An MCAP recording of both cameras of a stereo daemon (`record --camera cam0 --camera cam1`),
/// then `infer --partner cam1` over it: the partner's frames come from the file's other image
/// topic (`/cam1/image`, `--topic` with the camera's name replaced) and pair by timestamp. The
/// recording stamps each frame with its own camera's capture time, so the partner's frame may
/// come a few milliseconds before or after; the config allows 20 ms.
#[test]
fn infer_over_an_mcap_recording_of_both_cameras_finds_the_scale() {
    use std::process::Stdio;

    use crate::common::{binary, signal, spawn_tiny_daemon, unique_prefix};

    let dir = tempfile::tempdir().expect("tempdir");
    let recording = dir.path().join("pair.mcap");
    let config = repo_path("configs/synthetic-stereo.toml");
    let prefix = unique_prefix("stereo-mcap");
    let recorder = binary()
        .args([
            "record", "--prefix", &prefix, "--camera", "cam0", "--camera", "cam1",
        ])
        .args([
            "--stream",
            "frame",
            "--frames",
            "8",
            "--idle-timeout-s",
            "60",
        ])
        .arg("--out")
        .arg(&recording)
        .stderr(Stdio::inherit())
        .spawn()
        .expect("record starts");
    let mut daemon = spawn_tiny_daemon(&prefix, &["--config".as_ref(), config.as_os_str()]);
    let recorded = recorder.wait_with_output().expect("record exits");
    signal(&daemon, "-TERM");
    assert!(daemon.wait().expect("daemon exits").success());
    assert!(recorded.status.success(), "record failed");

    let text = std::fs::read_to_string(&config).expect("config");
    let model = repo_path("models/student-r18-320x192.onnx");
    let text = text
        .replace("max-pair-gap-ms = 5.0", "max-pair-gap-ms = 20.0")
        .replace(
            "\"../models/student-r18-320x192.onnx\"",
            &format!("{model:?}"),
        );
    assert!(text.contains("max-pair-gap-ms = 20.0"), "{text}");
    let loose = dir.path().join("loose.toml");
    std::fs::write(&loose, text).expect("config written");
    let out = dir.path().join("out");
    let run = infer_with_partner_args(
        &loose,
        &recording,
        &out,
        "cam1",
        &["--topic", "/cam0/image"],
    );
    let csv = scale_csv(&run, &out);
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert!(rows.len() >= 8, "every recorded frame: {csv}");
    // The synthetic cameras are metric up to the student's own scale, so the partner finds a
    // scale near 1 for every paired frame.
    let scales: Vec<f64> = rows
        .iter()
        .filter(|r| r.contains(",stereo,"))
        .map(|r| {
            r.split(',')
                .nth(2)
                .and_then(|v| v.parse().ok())
                .expect("scale")
        })
        .collect();
    assert!(scales.len() >= 3, "frames paired and scaled: {csv}");
    assert!(scales.iter().all(|s| (0.7..1.4).contains(s)), "{csv}");
}

#[test]
fn a_missing_partner_frame_keeps_the_last_scale_flagged_stale() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("pair");
    let config = repo_path("configs/synthetic-stereo.toml");
    crate::common::synth(
        &config,
        &data,
        &["--stereo", "--frames", "4", "--seed", "5"],
    );
    // The partner's third frame is lost: its line goes from cam1's data.csv.
    let csv_path = data.join("mav0/cam1/data.csv");
    let csv = std::fs::read_to_string(&csv_path).expect("data.csv");
    let kept: Vec<&str> = csv
        .lines()
        .filter(|l| !l.starts_with("66666666,"))
        .collect();
    assert_eq!(kept.len(), csv.lines().count() - 1, "{csv}");
    std::fs::write(&csv_path, kept.join("\n") + "\n").expect("write");
    let out = dir.path().join("out");
    let run = infer_with_partner(&config, &data, &out, "cam1");
    let scales = scale_csv(&run, &out);
    let rows: Vec<Vec<&str>> = scales
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 4, "{scales}");
    // timestamp_ns, source, scale, log_sigma, confidence, points, stale_frames
    assert_eq!(rows[2][0], "66666666");
    assert_eq!(rows[2][6], "1", "the lost frame is stale: {scales}");
    assert_eq!(rows[2][1], "stereo", "with the last scale: {scales}");
    assert_eq!(rows[2][2], rows[1][2], "the same scale as before: {scales}");
    assert_eq!(rows[3][6], "0", "the next pair measures again: {scales}");
}

#[test]
fn the_daemon_publishes_metric_depth_and_clouds_from_the_partner() {
    use fisheye_depth_client::Client;
    use fisheye_depth_wire::ScaleSource;
    use std::process::Stdio;
    use std::time::{Duration, Instant};

    let prefix = crate::common::unique_prefix("stereo-daemon");
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    let mut cloud = client.cloud("cam1").expect("cloud subscriber");
    let mut daemon = crate::common::binary()
        .args(["run", "--prefix", &prefix])
        .arg("--config")
        .arg(repo_path("configs/synthetic-stereo.toml"))
        .arg("--model")
        .arg(repo_path("models/student-r18w50-320x192.onnx"))
        .stderr(Stdio::inherit())
        .spawn()
        .expect("daemon starts");
    let started = Instant::now();
    let (mut metric, mut relative) = (0, 0);
    while metric < 4 && started.elapsed() < crate::common::DEADLINE {
        let Some(message) = depth.recv(Duration::from_millis(100)).expect("receive") else {
            continue;
        };
        let header = message.header();
        header.validate(message.data().len()).expect("valid");
        match header.scale.source() {
            Some(ScaleSource::Stereo) => {
                metric += 1;
                assert_eq!(
                    header.scale_units_per_m.to_bits(),
                    1.0f32.to_bits(),
                    "{header:?}"
                );
                let s = header.scale;
                // The light student's synthetic rooms are near metric already; the scale is
                // measured, not assumed: a sure one from hundreds of points.
                assert!((0.5..2.0).contains(&s.factor), "{s:?}");
                assert!(s.points >= 40 && s.confidence > 0.08, "{s:?}");
                assert!(s.log_sigma.is_finite() && s.log_sigma > 0.0, "{s:?}");
            }
            Some(ScaleSource::None) => {
                // Only the first frames may lack a scale: once measured, a scale is kept (stale
                // at worst) for every later frame. How many come first depends on how soon the
                // partner's frames pair, which a loaded machine delays.
                assert_eq!(metric, 0, "a relative depth map after a metric one");
                relative += 1;
                assert_eq!(
                    header.scale_units_per_m.to_bits(),
                    0.0f32.to_bits(),
                    "{header:?}"
                );
            }
            None => panic!("unknown scale source {}", header.scale.source),
        }
    }
    assert!(
        metric >= 4,
        "{metric} metric, {relative} relative depth maps"
    );
    // The partner gets its scale from cam0 in turn; its cloud carries it.
    let mut cloud_scale = None;
    while cloud_scale.is_none() && started.elapsed() < crate::common::DEADLINE {
        if let Some(message) = cloud.recv(Duration::from_millis(100)).expect("receive") {
            let header = message.header();
            header.validate(message.data().len()).expect("valid");
            if header.scale.source() == Some(ScaleSource::Stereo) {
                cloud_scale = Some(header.scale);
            }
        }
    }
    let cloud_scale = cloud_scale.expect("a metric cloud of cam1");
    assert!((0.5..2.0).contains(&cloud_scale.factor), "{cloud_scale:?}");
    // The Python mirror of the wire reads the same fields.
    let python = std::process::Command::new(crate::common::venv_python())
        .arg(repo_path(
            "crates/fisheye-depth-client/examples/python/subscribe_depth.py",
        ))
        .args(["--prefix", &prefix, "--camera", "cam0", "--count", "2"])
        .args(["--every", "1", "--timeout-s", "60"])
        .output()
        .expect("python subscriber");
    crate::common::signal(&daemon, "-TERM");
    let status = daemon.wait().expect("daemon exits");
    let text = String::from_utf8_lossy(&python.stdout);
    assert!(python.status.success(), "{text}");
    assert!(text.contains("metric (stereo x"), "{text}");
    assert!(status.success(), "daemon after SIGTERM: {status}");
}

#[test]
fn a_wrong_extrinsic_warns_and_leaves_the_depth_relative() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("pair");
    let right = repo_path("configs/synthetic-stereo.toml");
    crate::common::synth(
        &right,
        &data,
        &["--stereo", "--frames", "32", "--seed", "7"],
    );
    // The same rig with cam1 on the wrong side of cam0.
    let text = std::fs::read_to_string(&right).expect("config");
    let flipped = text
        .replace("translation-m = [0.064,", "translation-m = [-0.064,")
        .replace("../models/", &format!("{}/", repo_path("models").display()));
    assert_ne!(flipped, text);
    let config = dir.path().join("flipped.toml");
    std::fs::write(&config, flipped).expect("write");
    let out = dir.path().join("out");
    let run = infer_with_partner(&config, &data, &out, "cam1");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(
        stderr.contains("no sure metric scale from the stereo partner")
            && stderr.contains("body-from-camera"),
        "{stderr}"
    );
    let scales = std::fs::read_to_string(out.join("scale.csv")).expect("scale.csv");
    let stereo_rows = scales.lines().filter(|l| l.contains(",stereo,")).count();
    assert!(stereo_rows <= 2, "a wrong extrinsic gave a scale: {scales}");
}

#[test]
fn a_blank_wall_before_one_camera_keeps_the_scale() {
    use fisheye_depth::stereo::{PairSettings, ScaleTracker};
    use fisheye_depth_wire::ScaleSource;

    let config = Config::load(&repo_path("configs/glasses.toml")).expect("loads");
    let mut tracker = ScaleTracker::new(
        &config.cameras[0],
        &config.cameras[1],
        &PairSettings::default(),
    )
    .expect("a pair");
    let true_scale = 2.0f32;
    let frames: Vec<u64> = (0..12).map(|k| 5 + 3 * k).collect();
    // A wall at arm's length: one gray level with a little sensor noise, no texture.
    let wall: Vec<u8> = (0..640 * 400u32)
        .map(|i| 120 + u8::try_from(i.wrapping_mul(2_654_435_761) >> 30).expect("0..4"))
        .collect();
    let mut before = None;
    for (k, pair) in render(3, &frames, Condition::Normal)
        .into_iter()
        .enumerate()
    {
        let mut depth: Vec<f32> = pair.depth0.iter().map(|d| d / true_scale).collect();
        let capture_ns = k as u64 * 33_333_333;
        // Frames 4..8: the partner sees the wall; 8..10: the camera itself does.
        let (image, partner) = match k {
            4..8 => (&pair.image0, &wall),
            8..10 => (&wall, &pair.image1),
            _ => (&pair.image0, &pair.image1),
        };
        let (state, info) = tracker.apply(capture_ns, image, Some(partner), &mut depth);
        assert_eq!(state.source, ScaleSource::Stereo, "frame {k}: {state:?}");
        let ratio = state.scale / f64::from(true_scale);
        match k {
            3 => before = Some(state.scale),
            4..10 => {
                let held = state.scale / before.expect("a scale before the wall");
                assert!(
                    (held - 1.0).abs() < 0.05 && info.is_stale(),
                    "frame {k}: the wall moved the scale by {held} ({state:?})"
                );
            }
            _ => {}
        }
        assert!((ratio - 1.0).abs() < 0.05, "frame {k}: {ratio} ({state:?})");
    }
    // Past the wall the pair measures again.
    assert!(tracker.report.accepted >= 6, "{:?}", tracker.report);
}
