//! `infer`: a replay or the synthetic camera through the depth runner, written to files.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use fisheye_depth::camera::RayTable;
use fisheye_depth::capture::Next;
use fisheye_depth::cloud::Unprojector;
use fisheye_depth::infer::DepthEstimator;
use fisheye_depth::{npy, output};

use super::common::{load_config, warn_about_model, BackendFlag, PrecisionFlag};
use super::infer_stereo::Partner;
use super::source;

#[derive(Debug, Args)]
pub struct InferArgs {
    /// Config file (default: the built-in synthetic camera and the default student).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// `synthetic`, `synthetic:<condition>`, a V4L2 device (`/dev/video2`) or a recording path
    /// (default: the camera's `[camera.source]` device, else `synthetic`).
    #[arg(long)]
    pub source: Option<String>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Model file (overrides the config's `model.path`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[command(flatten)]
    pub runtime: BackendFlag,
    #[command(flatten)]
    pub precision: PrecisionFlag,
    /// What to write, comma-separated: depth (.npy), depth-mm (16-bit PNG), png (turbo),
    /// side-by-side (image | depth PNG), cloud (.ply).
    #[arg(long, value_delimiter = ',', default_value = "depth,png,cloud")]
    pub save: Vec<SaveKind>,
    /// Also write the exact network input and raw output of each frame (tensors/<ts>.*.npy).
    #[arg(long)]
    pub dump_tensors: bool,
    /// Stop after this many frames (the synthetic source is endless).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Which camera of the config (default: the first).
    #[arg(long)]
    pub camera: Option<String>,
    /// Point cloud decimation stride.
    #[arg(long, default_value_t = 1)]
    pub stride: u32,
    /// Seed of the synthetic source.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The stereo partner (a camera of the config, e.g. `cam1`; default: the camera's
    /// `stereo-partner`): its frames, from the same recording, give each depth map its metric
    /// scale (docs/stereo.md); the depth is written in metres and the scales to OUT/scale.csv.
    #[arg(long)]
    pub partner: Option<String>,
    /// MCAP recordings: the partner's image topic (default: `--topic` with the camera's name
    /// replaced by the partner's, e.g. /cam0/image -> /cam1/image).
    #[arg(long)]
    pub partner_topic: Option<String>,
    #[command(flatten)]
    pub replay: source::ReplayFlags,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SaveKind {
    Depth,
    DepthMm,
    Png,
    SideBySide,
    Cloud,
}

// One straight sequence: set up, then the per-frame loop and its outputs.
#[allow(clippy::too_many_lines)]
pub fn run(args: &InferArgs) -> anyhow::Result<ExitCode> {
    let mut config = load_config(
        args.config.as_deref(),
        args.model.as_deref(),
        args.runtime.backend,
    )?;
    args.precision.apply(&mut config);
    let camera = match &args.camera {
        Some(name) => config
            .cameras
            .iter()
            .find(|c| &c.name == name)
            .with_context(|| format!("the config has no camera `{name}`"))?,
        None => &config.cameras[0],
    };
    if args.stride == 0 {
        bail!("--stride must be at least 1");
    }
    let rays = RayTable::new(&camera.model);
    warn_about_model(&config.model);
    let mut estimator = DepthEstimator::new(&camera.model, &rays, &config.model)
        .context("cannot load the depth model")?;
    let index = config
        .cameras
        .iter()
        .position(|c| c.name == camera.name)
        .unwrap_or(0);
    let (spec, mut source) = source::open_for_camera(
        args.source.as_deref(),
        config.sources.get(index).and_then(Option::as_ref),
        camera,
        &args.replay,
        config.source_retry,
        args.frames,
        source::SyntheticView::seed(args.seed),
    )?;
    let (width, height) = (camera.model.width(), camera.model.height());
    if (source.width(), source.height()) != (width, height) {
        bail!(
            "source `{}` gives {}x{} frames but camera `{}` is {width}x{height}",
            spec,
            source.width(),
            source.height(),
            camera.name
        );
    }
    let configured_partner = config
        .stereo_partners
        .get(index)
        .copied()
        .flatten()
        .map(|p| config.cameras[p].name.as_str());
    let mut partner = args
        .partner
        .as_deref()
        .or(configured_partner)
        .map(|name| Partner::open(args, &config, camera, name))
        .transpose()?;
    let dirs = OutputDirs::create(&args.out, &args.save, args.dump_tensors)?;
    let pixels = width as usize * height as usize;
    let mut frame = vec![0u8; pixels];
    let mut depth = vec![0.0f32; pixels];
    let mut unprojector = Unprojector::new(&rays, config.model.depth_kind, args.stride)?;
    let (columns, rows) = unprojector.cloud_size();
    let mut points = vec![0.0f32; 3 * columns as usize * rows as usize];
    let mut rgb = vec![0u8; 3 * pixels];
    let mut intensity = Vec::with_capacity(points.len() / 3);
    let progress = indicatif::ProgressBar::new(args.frames.unwrap_or(0));
    let mut inference_ms = Vec::new();
    let mut written = 0u64;
    loop {
        if args.frames.is_some_and(|n| written >= n) {
            break;
        }
        let meta = match source.next_frame(&mut frame) {
            Ok(Next::Frame(meta)) => meta,
            Ok(Next::EndOfStream) => break,
            // A lost device: the source logs it and paces its reconnection tries.
            Err(error) if error.is_reconnecting() => continue,
            Err(error) => return Err(error.into()),
        };
        let (timings, stats) = estimator.estimate(&frame, &mut depth)?;
        if stats.non_finite_outputs > 0 {
            tracing::warn!(
                frame = meta.sequence,
                count = stats.non_finite_outputs,
                "the network output holds NaN or infinite values; their pixels are invalid"
            );
        }
        inference_ms.push(timings.inference.as_secs_f64() * 1e3);
        if let Some(partner) = &mut partner {
            partner.scale(&meta, &frame, &mut depth)?;
        }
        let stem = meta.timestamp_ns.to_string();
        dirs.write_frame(
            &stem,
            FrameOutputs {
                width,
                height,
                frame: &frame,
                depth: &depth,
                rgb: &mut rgb,
            },
        )?;
        if let Some(dir) = &dirs.cloud {
            unprojector.run(&depth, &mut points)?;
            intensity.clear();
            intensity.extend(
                frame
                    .chunks_exact(width as usize)
                    .step_by(args.stride as usize)
                    .flat_map(|row| row.iter().step_by(args.stride as usize).copied()),
            );
            output::write_ply(&dir.join(format!("{stem}.ply")), &points, Some(&intensity))?;
        }
        if let Some(dir) = &dirs.tensors {
            let (channels, nh, nw) = (
                estimator.runner().channels().count(),
                config.model.network_height as usize,
                config.model.network_width as usize,
            );
            npy::write_f32(
                &dir.join(format!("{stem}.output.npy")),
                &[1, 1, nh, nw],
                estimator.last_output(),
            )?;
            npy::write_f32(
                &dir.join(format!("{stem}.input.npy")),
                &[1, channels, nh, nw],
                estimator.last_input(),
            )?;
        }
        written += 1;
        progress.inc(1);
    }
    progress.finish_and_clear();
    if let Some(partner) = partner {
        partner.finish(&args.out)?;
    }
    inference_ms.sort_by(f64::total_cmp);
    let median = inference_ms
        .get(inference_ms.len() / 2)
        .copied()
        .unwrap_or(0.0);
    tracing::info!(
        frames = written,
        backend = estimator.runner().backend(),
        model = estimator.runner().model_id(),
        inference_median_ms = format!("{median:.1}"),
        out = %args.out.display(),
        "infer finished"
    );
    println!(
        "{written} frames -> {} (inference median {median:.1} ms on {})",
        args.out.display(),
        estimator.runner().backend()
    );
    Ok(ExitCode::SUCCESS)
}

struct FrameOutputs<'a> {
    width: u32,
    height: u32,
    frame: &'a [u8],
    depth: &'a [f32],
    rgb: &'a mut [u8],
}

/// The output folders that were asked for.
struct OutputDirs {
    depth: Option<PathBuf>,
    depth_mm: Option<PathBuf>,
    png: Option<PathBuf>,
    side_by_side: Option<PathBuf>,
    cloud: Option<PathBuf>,
    tensors: Option<PathBuf>,
}

impl OutputDirs {
    fn create(out: &Path, save: &[SaveKind], dump_tensors: bool) -> anyhow::Result<Self> {
        let make = |wanted: bool, name: &str| -> anyhow::Result<Option<PathBuf>> {
            if !wanted {
                return Ok(None);
            }
            let dir = out.join(name);
            std::fs::create_dir_all(&dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            Ok(Some(dir))
        };
        Ok(Self {
            depth: make(save.contains(&SaveKind::Depth), "depth")?,
            depth_mm: make(save.contains(&SaveKind::DepthMm), "depth_mm")?,
            png: make(save.contains(&SaveKind::Png), "png")?,
            side_by_side: make(save.contains(&SaveKind::SideBySide), "side_by_side")?,
            cloud: make(save.contains(&SaveKind::Cloud), "cloud")?,
            tensors: make(dump_tensors, "tensors")?,
        })
    }

    fn write_frame(&self, stem: &str, outputs: FrameOutputs<'_>) -> anyhow::Result<()> {
        let FrameOutputs {
            width,
            height,
            frame,
            depth,
            rgb,
        } = outputs;
        if let Some(dir) = &self.depth {
            npy::write_f32_hw(
                &dir.join(format!("{stem}.npy")),
                height as usize,
                width as usize,
                depth,
            )?;
        }
        if let Some(dir) = &self.depth_mm {
            output::write_depth_png_mm(&dir.join(format!("{stem}.png")), depth, width, height)?;
        }
        if self.png.is_some() || self.side_by_side.is_some() {
            output::colorize_depth(depth, rgb);
        }
        if let Some(dir) = &self.png {
            output::write_rgb_png(&dir.join(format!("{stem}.png")), rgb, width, height)?;
        }
        if let Some(dir) = &self.side_by_side {
            let picture = output::side_by_side(frame, rgb, width, height);
            output::write_rgb_png(
                &dir.join(format!("{stem}.png")),
                &picture,
                2 * width,
                height,
            )?;
        }
        Ok(())
    }
}
