//! `fisheye-depth synth`: writes a synthetic sequence with exact ground truth in the ASL / EuRoC
//! layout (see docs/dataset.md).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context as _};
use glam::{DAffine3, DQuat, DVec3};

use fisheye_depth::calibration;
use fisheye_depth::camera::KannalaBrandt;
use fisheye_depth::config::Config;
use fisheye_depth::npy;
use fisheye_depth::synth::{
    timestamp_ns, Condition, FrameOut, SceneKind, SynthSettings, SyntheticRig, Teacher,
    TeacherDistortion, FRAME_RATE_HZ,
};

use super::dataset_files::{
    create_dir, write_gray_png, write_text, GROUNDTRUTH_CSV_HEADER, IMAGES_CSV_HEADER,
};

/// Baseline of the stereo pair when the config has a single camera (metres).
const DEFAULT_BASELINE_M: f64 = 0.064;

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    /// Config whose first camera (and second, for --stereo) is rendered; default: the built-in
    /// synthetic camera.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder (created); the sequence goes to OUT/mav0.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of frames (30 Hz).
    #[arg(long, default_value_t = 300)]
    pub frames: u64,
    /// Seeds the trajectory, the noise and the teacher stand-in.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_enum, default_value_t = Condition::Normal)]
    pub condition: Condition,
    /// `standard` rooms, or `varied` ones: L-shaped rooms, corridors, pillars, clutter, walks
    /// close to things, looking down, and arms and hands in front of the cameras.
    #[arg(long, value_enum, default_value_t = SceneKind::Standard)]
    pub scene: SceneKind,
    /// Seeds the room layout (default: the seed).
    #[arg(long)]
    pub room: Option<u64>,
    /// Also render cam1, the right camera of a stereo pair.
    #[arg(long)]
    pub stereo: bool,
    /// Anti-alias the images with 2x2 jittered rays per pixel (depth and labels stay exact at
    /// the pixel centre).
    #[arg(long)]
    pub supersample: bool,
}

struct OutputCamera {
    name: String,
    model: KannalaBrandt,
    body_from_camera: DAffine3,
    dir: PathBuf,
    csv: String,
}

pub fn run(args: &SynthArgs) -> anyhow::Result<ExitCode> {
    let config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::synthetic_default(),
    };
    let cameras = select_cameras(&config, args.stereo)?;
    let settings = SynthSettings {
        seed: args.seed,
        room: args.room.unwrap_or(args.seed),
        condition: args.condition,
        supersample: args.supersample,
        scene: args.scene,
    };
    let mav = args.out.join("mav0");
    let mut outputs = Vec::new();
    for (index, (name, model, body_from_camera)) in cameras.iter().enumerate() {
        let dir = mav.join(format!("cam{index}"));
        for sub in ["data", "depth", "labels", "teacher"] {
            create_dir(&dir.join(sub))?;
        }
        write_text(
            &dir.join("sensor.yaml"),
            &calibration::euroc_sensor_yaml(
                model,
                body_from_camera,
                FRAME_RATE_HZ,
                &format!(
                    "synthetic fisheye camera {name} (fisheye-depth synth, room {}, seed {}, condition {}{})",
                    settings.room,
                    settings.seed,
                    settings.condition.name(),
                    match settings.scene {
                        SceneKind::Standard => String::new(),
                        scene @ SceneKind::Varied => format!(", scene {}", scene.name()),
                    }
                ),
            ),
        )?;
        outputs.push(OutputCamera {
            name: name.clone(),
            model: *model,
            body_from_camera: *body_from_camera,
            dir,
            csv: IMAGES_CSV_HEADER.to_owned(),
        });
    }
    let rig_cameras: Vec<(KannalaBrandt, DAffine3)> = outputs
        .iter()
        .map(|camera| (camera.model, camera.body_from_camera))
        .collect();
    let mut rig = SyntheticRig::new(&rig_cameras, settings);
    let mut teacher = Teacher::default();
    let mut buffers = Buffers::default();
    let mut groundtruth = String::from(GROUNDTRUTH_CSV_HEADER);
    for frame in 0..args.frames {
        let timestamp = timestamp_ns(frame);
        for (index, camera) in outputs.iter_mut().enumerate() {
            write_frame(&mut rig, &mut teacher, &mut buffers, camera, index, frame)?;
            writeln!(camera.csv, "{timestamp},{timestamp}.png")?;
        }
        let pose = rig.world_from_body(frame);
        let time_s = timestamp as f64 * 1e-9;
        let step_s = 1e-3;
        let velocity = (rig
            .trajectory()
            .world_from_body(time_s + step_s)
            .translation
            - rig
                .trajectory()
                .world_from_body(time_s - step_s)
                .translation)
            / (2.0 * step_s);
        let q = DQuat::from_mat3(&pose.matrix3).normalize();
        let p = pose.translation;
        writeln!(
            groundtruth,
            "{timestamp},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},0,0,0,0,0,0",
            p.x, p.y, p.z, q.w, q.x, q.y, q.z, velocity.x, velocity.y, velocity.z
        )?;
        if (frame + 1) % 50 == 0 {
            tracing::info!(frame = frame + 1, total = args.frames, "synth progress");
        }
    }
    for camera in &outputs {
        write_text(&camera.dir.join("data.csv"), &camera.csv)?;
    }
    let groundtruth_dir = mav.join("state_groundtruth_estimate0");
    create_dir(&groundtruth_dir)?;
    write_text(&groundtruth_dir.join("data.csv"), &groundtruth)?;
    write_text(
        &args.out.join("dataset.toml"),
        &dataset_toml(&settings, args, &outputs),
    )?;
    tracing::info!(out = %args.out.display(), frames = args.frames, "synthetic sequence written");
    Ok(ExitCode::SUCCESS)
}

/// The cameras to render: the config's first, and for stereo its second (or the first shifted
/// right by the default baseline), each with its pose in the body frame.
fn select_cameras(
    config: &Config,
    stereo: bool,
) -> anyhow::Result<Vec<(String, KannalaBrandt, DAffine3)>> {
    let Some(first) = config.cameras.first() else {
        bail!("the config has no camera");
    };
    let first_pose = first.body_from_camera.unwrap_or(DAffine3::IDENTITY);
    let mut cameras = vec![(first.name.clone(), first.model, first_pose)];
    if stereo {
        cameras.push(match config.cameras.get(1) {
            Some(second) => (
                second.name.clone(),
                second.model,
                second.body_from_camera.unwrap_or_else(|| {
                    first_pose * DAffine3::from_translation(DVec3::X * DEFAULT_BASELINE_M)
                }),
            ),
            None => (
                "cam1".to_owned(),
                first.model,
                first_pose * DAffine3::from_translation(DVec3::X * DEFAULT_BASELINE_M),
            ),
        });
    }
    Ok(cameras)
}

/// Reusable per-frame buffers.
#[derive(Default)]
struct Buffers {
    image: Vec<u8>,
    depth: Vec<f32>,
    labels: Vec<u16>,
    teacher: Vec<f32>,
}

/// Renders frame `frame` of camera `index` and writes its image, labels, depth and teacher files.
fn write_frame(
    rig: &mut SyntheticRig,
    teacher: &mut Teacher,
    buffers: &mut Buffers,
    camera: &OutputCamera,
    index: usize,
    frame: u64,
) -> anyhow::Result<()> {
    let timestamp = timestamp_ns(frame);
    let settings = rig.settings();
    let (width, height) = (camera.model.width(), camera.model.height());
    let pixel_count = width as usize * height as usize;
    buffers.image.resize(pixel_count, 0);
    buffers.depth.resize(pixel_count, 0.0);
    buffers.labels.resize(pixel_count, 0);
    buffers.teacher.resize(pixel_count, 0.0);
    rig.render(
        index,
        frame,
        FrameOut {
            image: &mut buffers.image,
            depth_m: Some(&mut buffers.depth),
            labels: Some(&mut buffers.labels),
        },
    )?;
    let image_index = frame * 2 + index as u64;
    teacher.run(
        &buffers.depth,
        width as usize,
        height as usize,
        TeacherDistortion::for_frame(settings.seed, image_index),
        settings.seed ^ image_index,
        &mut buffers.teacher,
    );
    let png = camera.dir.join("data").join(format!("{timestamp}.png"));
    write_gray_png(&png, width, height, &buffers.image)?;
    let label_png = camera.dir.join("labels").join(format!("{timestamp}.png"));
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
        width,
        height,
        buffers.labels.clone(),
    )
    .context("label buffer size")?
    .save(&label_png)
    .with_context(|| format!("{}: cannot write", label_png.display()))?;
    npy::write_f32_hw(
        &camera.dir.join("depth").join(format!("{timestamp}.npy")),
        height as usize,
        width as usize,
        &buffers.depth,
    )?;
    npy::write_f32_hw(
        &camera.dir.join("teacher").join(format!("{timestamp}.npy")),
        height as usize,
        width as usize,
        &buffers.teacher,
    )?;
    Ok(())
}

fn dataset_toml(settings: &SynthSettings, args: &SynthArgs, outputs: &[OutputCamera]) -> String {
    let names: Vec<String> = outputs.iter().map(|c| format!("\"{}\"", c.name)).collect();
    // Standard datasets stay as they always were (no `scene` key).
    let scene = match settings.scene {
        SceneKind::Standard => String::new(),
        scene @ SceneKind::Varied => format!("scene = \"{}\"\n", scene.name()),
    };
    format!(
            "# Synthetic sequence written by `fisheye-depth synth` (see docs/dataset.md).\n\
             condition = \"{}\"\n{scene}seed = {}\nroom = {}\nframes = {}\nframe-rate-hz = {FRAME_RATE_HZ}\n\
             stereo = {}\nsupersample = {}\ncameras = [{}]\n\
             # teacher/ holds a stand-in teacher (relative inverse depth with per-image scale, shift\n\
             # and gamma, blurred and noisy), not a network's output.\n",
            settings.condition.name(),
            settings.seed,
            settings.room,
            args.frames,
            args.stereo,
            settings.supersample,
            names.join(", ")
        )
}
