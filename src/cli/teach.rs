//! `fisheye-depth teach`: a teacher ONNX (MiDaS / DPT) over any source the service reads, written
//! as a training dataset in the layout `synth` writes (docs/dataset.md): `data.csv`,
//! `data/<ts>.png`, `sensor.yaml` from the source's calibration, `teacher/<ts>.npy` (the
//! teacher's relative inverse depth at the frame's size, NaN outside the lens) and the poses
//! where the source has them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context as _};
use glam::{DAffine3, DQuat, DVec3};

use fisheye_depth::calibration::{self, RigCamera};
use fisheye_depth::camera::RayTable;
use fisheye_depth::capture::replay::{open_replay_detailed, ReplayFormat};
use fisheye_depth::capture::v4l2::is_device_path;
use fisheye_depth::capture::{FrameSource, Next};
use fisheye_depth::infer::teacher::{TeacherAspect, TeacherEstimator, TeacherResize, TeacherStats};
use fisheye_depth::npy;

use super::common::{load_config, BackendFlag};
use super::dataset_files::{
    create_dir, write_gray_png, write_text, GROUNDTRUTH_CSV_HEADER, IMAGES_CSV_HEADER,
};
use super::source;

#[derive(Debug, clap::Args)]
pub struct TeachArgs {
    /// The teacher ONNX (MiDaS v2.1 / v3, DPT; default: the config's `teacher.path`).
    #[arg(long)]
    pub teacher: Option<PathBuf>,
    /// `synthetic[:<condition>]`, a V4L2 device (`/dev/video2`) or a recording: an ASL / EuRoC /
    /// TUM VI folder, an image folder, a raw Y8 file or an MCAP file.
    #[arg(long)]
    pub source: String,
    /// Output folder (created); the dataset goes to OUT/mav0/cam0.
    #[arg(long)]
    pub out: PathBuf,
    /// Stop after writing this many frames (a live camera and the synthetic source are endless).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Keep every K-th frame of the source (1: all).
    #[arg(long, default_value_t = 1)]
    pub every: u64,
    /// Config: its first camera (or `--camera`) where the source has no calibration, `[teacher]`,
    /// and `[model]`'s runtime libraries and threads.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The calibration of the source's camera (any supported format), instead of the one beside
    /// the recording or the config's camera.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Which camera of the config or of `--calib` (default: the first, or the replayed `camN`).
    #[arg(long)]
    pub camera: Option<String>,
    #[command(flatten)]
    pub runtime: BackendFlag,
    /// How the frame's aspect ratio meets the teacher's input (overrides `teacher.aspect`).
    #[arg(long, value_enum)]
    pub aspect: Option<TeacherAspect>,
    /// How the frame is resampled to the input (overrides `teacher.resize`).
    #[arg(long, value_enum)]
    pub resize: Option<TeacherResize>,
    /// Also write each frame's exact teacher input and raw output (OUT/tensors/<ts>.*.npy).
    #[arg(long)]
    pub dump_tensors: bool,
    /// Seed of the synthetic source.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub replay: source::ReplayFlags,
}

/// Where the camera's calibration came from, for the log and `teach.toml`.
struct Camera {
    rig: RigCamera,
    origin: String,
}

// One straight sequence: set up, then the per-frame loop and the files at the end.
#[allow(clippy::too_many_lines)]
pub fn run(args: &TeachArgs) -> anyhow::Result<ExitCode> {
    if args.every == 0 {
        bail!("--every must be at least 1");
    }
    let mut config = load_config(args.config.as_deref(), None, None)?;
    if let Some(backend) = args.runtime.backend {
        config.teacher.backend = backend;
    }
    if let Some(aspect) = args.aspect {
        config.teacher.aspect = aspect;
    }
    if let Some(resize) = args.resize {
        config.teacher.resize = resize;
    }
    let teacher_path = args
        .teacher
        .clone()
        .or_else(|| config.teacher.path.clone())
        .context("no teacher: pass --teacher T.onnx or set the config's `teacher.path`")?;

    // The source and the calibration of its camera: --calib, else the recording's own, else the
    // config's camera.
    let spec = args.source.as_str();
    let is_recording = !is_device_path(spec) && !spec.starts_with("synthetic");
    let explicit = match &args.calib {
        Some(file) => Some(camera_from_calibration(file, args.camera.as_deref())?),
        None => None,
    };
    let (camera, mut frames_source, format, root) = if is_recording {
        let mut options = args.replay.options((0, 0));
        options.frame_size = explicit
            .as_ref()
            .map(|c| (c.rig.model.width(), c.rig.model.height()));
        let opened = open_replay_detailed(Path::new(spec), &options)
            .with_context(|| format!("cannot open the recording `{spec}`"))?;
        let recorded = opened.calibration.as_ref().and_then(|rig| {
            let name = format!("cam{}", options.camera_index);
            rig.cameras
                .iter()
                .find(|c| c.name == name)
                .or_else(|| rig.cameras.get(options.camera_index))
                .map(|c| Camera {
                    rig: c.clone(),
                    origin: format!("{} ({})", rig.path.display(), rig.format.name()),
                })
        });
        let camera = match (explicit, recorded) {
            (Some(camera), _) | (None, Some(camera)) => camera,
            (None, None) => {
                let camera = config_camera(&config, args.camera.as_deref())?;
                if args.config.is_none() {
                    tracing::warn!(
                        calibration = %camera.origin,
                        "the recording carries no calibration: the built-in camera is assumed \
                         (give the glasses' calibration with --calib FILE or --config C)"
                    );
                }
                camera
            }
        };
        (
            camera,
            opened.source,
            Some(opened.format),
            Some(PathBuf::from(spec)),
        )
    } else {
        let camera = match explicit {
            Some(camera) => camera,
            None => config_camera(&config, args.camera.as_deref())?,
        };
        let index = config
            .cameras
            .iter()
            .position(|c| c.name == camera.rig.name)
            .unwrap_or(0);
        let configured = config
            .sources
            .get(index)
            .and_then(Option::as_ref)
            .and_then(fisheye_depth::config::CameraSource::device);
        let limit = args.frames.map(|n| n.saturating_mul(args.every));
        let opened = source::open(
            spec,
            &camera.rig.model,
            &args.replay,
            configured,
            config.source_retry,
            limit,
            source::SyntheticView::seed(args.seed),
        )?;
        (camera, opened, None, None)
    };
    let model = camera.rig.model;
    let (width, height) = (model.width(), model.height());
    if (frames_source.width(), frames_source.height()) != (width, height) {
        bail!(
            "source `{spec}` gives {}x{} frames but the calibration ({}) is {width}x{height}",
            frames_source.width(),
            frames_source.height(),
            camera.origin
        );
    }
    tracing::info!(camera = %camera.rig.name, calibration = %camera.origin, "camera");
    let rays = RayTable::new(&model);
    let mut teacher =
        TeacherEstimator::new(&model, &rays, &teacher_path, &config.teacher, &config.model)
            .context("cannot load the teacher")?;
    let accepted = teacher.accepted().clone();
    tracing::info!(
        teacher = %teacher_path.display(),
        backend = teacher.runner().backend(),
        input = format!("{}x{}", accepted.width, accepted.height),
        aspect = ?config.teacher.aspect,
        resize = ?config.teacher.resize,
        "teacher loaded"
    );

    let cam_dir = args.out.join("mav0").join("cam0");
    for sub in ["data", "teacher"] {
        create_dir(&cam_dir.join(sub))?;
    }
    let tensors = args.out.join("tensors");
    if args.dump_tensors {
        create_dir(&tensors)?;
    }
    let pixels = width as usize * height as usize;
    let mut frame = vec![0u8; pixels];
    let mut map = vec![0.0f32; pixels];
    let mut csv = String::from(IMAGES_CSV_HEADER);
    let mut timestamps = Vec::new();
    let mut teacher_ms = Vec::new();
    let mut read = 0u64;
    let mut bad = BadFrames::default();
    let started = Instant::now();
    loop {
        if args.frames.is_some_and(|n| timestamps.len() as u64 >= n) {
            break;
        }
        let meta = match frames_source.next_frame(&mut frame) {
            Ok(Next::Frame(meta)) => meta,
            Ok(Next::EndOfStream) => break,
            // A lost device: the source logs it and paces its reconnection tries.
            Err(error) if error.is_reconnecting() => continue,
            Err(error) => return Err(error.into()),
        };
        read += 1;
        if !(read - 1).is_multiple_of(args.every) {
            continue;
        }
        let timestamp = meta.timestamp_ns;
        if timestamps.last().is_some_and(|&last| timestamp <= last) {
            tracing::warn!(
                timestamp,
                "timestamp not after the previous frame's: skipped"
            );
            continue;
        }
        let inferred = Instant::now();
        let stats = teacher.estimate(&frame, &mut map)?;
        teacher_ms.push(inferred.elapsed().as_secs_f64() * 1e3);
        if stats.is_unusable() {
            bad.count(timestamp, &stats);
            bad.check_so_far(timestamps.len())?;
            continue;
        }
        let png = cam_dir.join("data").join(format!("{timestamp}.png"));
        write_gray_png(&png, width, height, &frame)?;
        npy::write_f32_hw(
            &cam_dir.join("teacher").join(format!("{timestamp}.npy")),
            height as usize,
            width as usize,
            &map,
        )?;
        if args.dump_tensors {
            npy::write_f32(
                &tensors.join(format!("{timestamp}.input.npy")),
                &[1, 3, accepted.height as usize, accepted.width as usize],
                teacher.last_input(),
            )?;
            npy::write_f32(
                &tensors.join(format!("{timestamp}.output.npy")),
                &accepted.output_shape,
                teacher.last_output(),
            )?;
        }
        writeln!(csv, "{timestamp},{timestamp}.png")?;
        timestamps.push(timestamp);
        if timestamps.len().is_multiple_of(50) {
            tracing::info!(frames = timestamps.len(), "teach progress");
        }
    }
    bad.check_total(timestamps.len())?;
    if timestamps.is_empty() {
        bail!("source `{spec}` gave no frame");
    }
    write_text(&cam_dir.join("data.csv"), &csv)?;
    let rate_hz = rate_of(&timestamps);
    write_text(
        &cam_dir.join("sensor.yaml"),
        &calibration::euroc_sensor_yaml(
            &model,
            &camera.rig.body_from_camera.unwrap_or(DAffine3::IDENTITY),
            rate_hz,
            &format!(
                "camera {} of `{spec}` (fisheye-depth teach; calibration {})",
                camera.rig.name, camera.origin
            ),
        ),
    )?;
    let poses = match (format, &root) {
        (Some(ReplayFormat::Asl), Some(root)) => write_poses(root, &args.out, &timestamps)?,
        _ => None,
    };
    teacher_ms.sort_by(f64::total_cmp);
    let median = teacher_ms[teacher_ms.len() / 2];
    write_text(
        &args.out.join("teach.toml"),
        &format!(
            "# Written by `fisheye-depth teach` (training/README.md). teacher/<ts>.npy holds the\n\
             # teacher's raw output: relative inverse depth (larger is nearer), affine-invariant\n\
             # (unknown scale and shift per image), NaN outside the lens.\n\
             source = {:?}\nteacher = {:?}\nteacher-input = \"{}x{}\"\naspect = \"{}\"\n\
             resize = \"{}\"\nmean = {:?}\nstd = {:?}\nframes = {}\nevery = {}\ncalibration = {:?}\n\
             poses = {}\n# Frames whose teacher output was NaN, infinite or constant: not written.\n\
             skipped-teacher-frames = {}\n",
            spec,
            teacher_path.display().to_string(),
            accepted.width,
            accepted.height,
            value_name(&config.teacher.aspect),
            value_name(&config.teacher.resize),
            config.teacher.mean,
            config.teacher.std,
            timestamps.len(),
            args.every,
            camera.origin,
            poses.is_some(),
            bad.frames,
        ),
    )?;
    let elapsed = started.elapsed().as_secs_f64();
    tracing::info!(
        frames = timestamps.len(),
        poses = poses.unwrap_or(0),
        backend = teacher.runner().backend(),
        teacher_median_ms = format!("{median:.1}"),
        out = %args.out.display(),
        "teach finished"
    );
    println!(
        "{} frames -> {} ({:.1} s; teacher median {median:.1} ms on {}; poses: {})",
        timestamps.len(),
        args.out.display(),
        elapsed,
        teacher.runner().backend(),
        poses.map_or_else(|| "none".to_owned(), |n| format!("{n} frames")),
    );
    Ok(ExitCode::SUCCESS)
}

/// Frames whose teacher output is no training target (NaN, infinite or constant), skipped.
#[derive(Debug, Default)]
struct BadFrames {
    frames: u64,
}

/// `teach` stops once this many frames were looked at and most of them were bad.
const BAD_FRAMES_CHECKED_AFTER: u64 = 8;

impl BadFrames {
    /// Counts a skipped frame and warns at the 1st, 2nd, 4th, 8th, ... (not per frame).
    fn count(&mut self, timestamp: u64, stats: &TeacherStats) {
        self.frames += 1;
        if self.frames.is_power_of_two() {
            tracing::warn!(
                timestamp,
                non_finite = stats.non_finite_outputs,
                constant = stats.constant_output,
                skipped_so_far = self.frames,
                "the teacher's output is NaN, infinite or constant: frame skipped"
            );
        }
    }

    /// The error once most of `self.frames + kept` frames were bad: the teacher itself is
    /// broken (wrong export, wrong normalisation), and its maps would train nothing.
    fn check_total(&self, kept: usize) -> anyhow::Result<()> {
        let seen = self.frames + kept as u64;
        if self.frames > 0 && self.frames * 2 > seen {
            bail!(
                "the teacher's output was NaN, infinite or constant on {} of {seen} frames: \
                 is the teacher exported right, and its [teacher] mean / std those it was \
                 trained with?",
                self.frames
            );
        }
        Ok(())
    }

    /// Stops early: after [`BAD_FRAMES_CHECKED_AFTER`] frames, most of them bad.
    fn check_so_far(&self, kept: usize) -> anyhow::Result<()> {
        if self.frames + kept as u64 >= BAD_FRAMES_CHECKED_AFTER {
            self.check_total(kept)?;
        }
        Ok(())
    }
}

/// The name a setting has in configs and on the command line.
fn value_name(value: &impl clap::ValueEnum) -> String {
    value
        .to_possible_value()
        .map_or_else(String::new, |v| v.get_name().to_owned())
}

fn config_camera(
    config: &fisheye_depth::config::Config,
    name: Option<&str>,
) -> anyhow::Result<Camera> {
    let camera = match name {
        Some(name) => config
            .cameras
            .iter()
            .find(|c| c.name == name)
            .with_context(|| format!("the config has no camera `{name}`"))?,
        None => &config.cameras[0],
    };
    Ok(Camera {
        rig: camera.clone(),
        origin: config.path.as_ref().map_or_else(
            || "the built-in synthetic camera".to_owned(),
            |p| format!("{} (fisheye-depth config)", p.display()),
        ),
    })
}

fn camera_from_calibration(file: &Path, name: Option<&str>) -> anyhow::Result<Camera> {
    let (cameras, format) = super::common::cameras_of(file)?;
    let camera = match name {
        Some(name) => cameras
            .iter()
            .find(|c| c.name == name)
            .with_context(|| format!("{}: no camera `{name}`", file.display()))?,
        None => cameras
            .first()
            .with_context(|| format!("{}: no camera", file.display()))?,
    };
    Ok(Camera {
        rig: camera.clone(),
        origin: format!("{} ({format})", file.display()),
    })
}

/// The frame rate of the kept frames (the median interval), rounded; 30 for a single frame.
fn rate_of(timestamps: &[u64]) -> u64 {
    let mut intervals: Vec<u64> = timestamps.windows(2).map(|w| w[1] - w[0]).collect();
    intervals.sort_unstable();
    match intervals.get(intervals.len() / 2) {
        Some(&interval) if interval > 0 => ((1e9 / interval as f64).round() as u64).max(1),
        _ => 30,
    }
}

/// The ground-truth poses of an ASL recording (`state_groundtruth_estimate0`, else TUM VI's
/// `mocap0`), interpolated at the kept frames' timestamps and written as
/// `OUT/mav0/state_groundtruth_estimate0/data.csv`; the number of frames with a pose, `None`
/// where the recording has none.
/// A ground-truth pose file longer than this is refused (TUM VI's 200 Hz poses of an hour take
/// about 80 MB).
const MAX_POSES_BYTES: u64 = 512 << 20;

fn write_poses(root: &Path, out: &Path, timestamps: &[u64]) -> anyhow::Result<Option<usize>> {
    let candidates = [root.to_owned(), root.join("mav0")]
        .into_iter()
        .chain(root.parent().map(Path::to_owned))
        .flat_map(|dir| {
            ["state_groundtruth_estimate0", "mocap0"].map(|name| dir.join(name).join("data.csv"))
        });
    let Some(file) = candidates.into_iter().find(|p| p.is_file()) else {
        return Ok(None);
    };
    let text = fisheye_depth::files::read_regular_to_string(&file, MAX_POSES_BYTES)
        .with_context(|| format!("{}: cannot read", file.display()))?;
    let track = PoseTrack::parse(&text).with_context(|| format!("{}", file.display()))?;
    let mut csv = String::from(GROUNDTRUTH_CSV_HEADER);
    let mut count = 0;
    for &timestamp in timestamps {
        let Some((p, q)) = track.at(timestamp) else {
            continue;
        };
        writeln!(
            csv,
            "{timestamp},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},0,0,0,0,0,0,0,0,0",
            p.x, p.y, p.z, q.w, q.x, q.y, q.z
        )?;
        count += 1;
    }
    if count < timestamps.len() {
        tracing::warn!(
            file = %file.display(),
            without = timestamps.len() - count,
            "frames outside the ground truth's time range (or a gap over {} ms) have no pose",
            MAX_POSE_GAP_NS / 1_000_000
        );
    }
    let dir = out.join("mav0").join("state_groundtruth_estimate0");
    create_dir(&dir)?;
    write_text(&dir.join("data.csv"), &csv)?;
    tracing::info!(file = %file.display(), frames = count, "poses interpolated at the frames");
    Ok(Some(count))
}

/// The longest gap between ground-truth samples that a pose is interpolated across.
const MAX_POSE_GAP_NS: u64 = 100_000_000;

/// `world_from_body` samples (timestamp, position, Hamilton quaternion), sorted by time.
struct PoseTrack(Vec<(u64, DVec3, DQuat)>);

impl PoseTrack {
    fn parse(text: &str) -> anyhow::Result<Self> {
        let mut samples = Vec::new();
        for (index, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            let number = |i: usize| -> anyhow::Result<f64> {
                fields
                    .get(i)
                    .and_then(|f| f.parse::<f64>().ok())
                    .filter(|v| v.is_finite())
                    .with_context(|| {
                        format!(
                            "line {}: expected timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z",
                            index + 1
                        )
                    })
            };
            let timestamp: u64 = fields[0]
                .parse()
                .with_context(|| format!("line {}: timestamp in ns", index + 1))?;
            let p = DVec3::new(number(1)?, number(2)?, number(3)?);
            let q = DQuat::from_xyzw(number(5)?, number(6)?, number(7)?, number(4)?);
            if q.length() < 1e-6 {
                bail!("line {}: a zero quaternion", index + 1);
            }
            samples.push((timestamp, p, q.normalize()));
        }
        samples.sort_by_key(|s| s.0);
        Ok(Self(samples))
    }

    /// The pose at `timestamp`: exact, or interpolated (linear, slerp) between the neighbours
    /// when they are at most `MAX_POSE_GAP_NS` apart.
    fn at(&self, timestamp: u64) -> Option<(DVec3, DQuat)> {
        let after = self.0.partition_point(|s| s.0 < timestamp);
        let &(t1, p1, q1) = self.0.get(after)?;
        if t1 == timestamp {
            return Some((p1, q1));
        }
        let &(t0, p0, q0) = self.0.get(after.checked_sub(1)?)?;
        if t1 - t0 > MAX_POSE_GAP_NS {
            return None;
        }
        let s = (timestamp - t0) as f64 / (t1 - t0) as f64;
        Some((p0.lerp(p1, s), q0.slerp(q1, s).normalize()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_are_interpolated_between_samples_and_not_across_gaps() {
        let text = "#timestamp,...\n0,0,0,0,1,0,0,0\n10000000,1,2,3,0,0,0,1\n\
                    500000000,1,2,3,1,0,0,0\n";
        let track = PoseTrack::parse(text).expect("parses");
        let (p, q) = track.at(5_000_000).expect("between");
        assert!((p - DVec3::new(0.5, 1.0, 1.5)).length() < 1e-12);
        let half = DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2);
        assert!(q.dot(half).abs() > 1.0 - 1e-9, "{q:?}");
        assert_eq!(track.at(10_000_000).map(|(p, _)| p.x), Some(1.0));
        assert!(track.at(200_000_000).is_none(), "a gap over 100 ms");
        assert!(track.at(600_000_000).is_none(), "after the last sample");
        assert!(PoseTrack::parse("0,1,2\n").is_err());
    }

    #[test]
    fn a_run_stops_once_most_frames_have_an_unusable_teacher_output() {
        let stats = TeacherStats {
            non_finite_outputs: 3,
            ..TeacherStats::default()
        };
        assert!(stats.is_unusable());
        let mut bad = BadFrames::default();
        for _ in 0..3 {
            bad.count(0, &stats);
        }
        // 3 bad of 8: go on, and report them.
        assert!(bad.check_so_far(5).is_ok());
        assert!(bad.check_total(5).is_ok());
        // Too early to judge, but at the end most were bad.
        assert!(bad.check_so_far(2).is_ok());
        assert!(bad.check_total(2).is_err());
        bad.count(0, &stats);
        bad.count(0, &stats);
        let error = bad.check_so_far(3).expect_err("most were bad").to_string();
        assert!(error.contains("5 of 8 frames"), "{error}");
    }

    #[test]
    fn the_rate_is_the_median_interval() {
        assert_eq!(rate_of(&[0, 33_333_333, 66_666_666, 200_000_000]), 30);
        assert_eq!(rate_of(&[5]), 30);
    }
}
