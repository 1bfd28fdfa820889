//! `run`: the daemon. Per camera a capture thread and an inference worker, publishing frames,
//! depth, clouds and calibration over iceoryx2 until SIGINT or SIGTERM.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context};
use clap::Args;
use fisheye_depth::camera::RayTable;
use fisheye_depth::infer::DepthEstimator;
use fisheye_depth::pipeline::{calibration_message, CaptureLoop, InferenceWorker, Pacing};
use fisheye_depth::publish::{CameraStreamSpec, StreamNode, StreamSettings};

use super::infer::{load_config, warn_if_untrained, BackendFlag};
use super::source;

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Config file (default: the built-in synthetic camera and the default student).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Source of a single-camera config: `synthetic`, `synthetic:<condition>` or a recording.
    /// Every camera of the config uses the synthetic camera when absent.
    #[arg(long)]
    pub source: Option<String>,
    /// Model file (overrides the config's `model.path`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[command(flatten)]
    pub runtime: BackendFlag,
    /// Stop each camera after this many frames (default: run until SIGINT / SIGTERM).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Deliver frames as fast as the source gives them instead of at their timestamps.
    #[arg(long)]
    pub max_rate: bool,
    /// Start a recording again at its end.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Service-name prefix (default `fisheye-depth`); tests use their own.
    #[arg(long, default_value = fisheye_depth_wire::SERVICE_PREFIX)]
    pub prefix: String,
    /// Point cloud decimation stride.
    #[arg(long, default_value_t = 1)]
    pub cloud_stride: u32,
    /// Seed of the synthetic source.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

// One straight sequence: signals, node, then per camera its services and two threads.
#[allow(clippy::too_many_lines)]
pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let config = load_config(
        args.config.as_deref(),
        args.model.as_deref(),
        args.runtime.backend,
    )?;
    if args.source.is_some() && config.cameras.len() > 1 {
        bail!(
            "--source names one source but the config has {} cameras; give each camera its source in the config",
            config.cameras.len()
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handlers")?;
    }
    warn_if_untrained(&config.model);
    let mut settings = StreamSettings::with_prefix(&args.prefix);
    settings.node_name = format!("fisheye-depth-{}", std::process::id());
    let node = Arc::new(StreamNode::new(settings).context("cannot start the iceoryx2 node")?);
    let mut threads = Vec::new();
    for (index, camera) in config.cameras.iter().enumerate() {
        let spec = CameraStreamSpec {
            camera: camera.name.clone(),
            width: camera.model.width(),
            height: camera.model.height(),
            depth_kind: config.model.depth_kind,
            cloud_stride: args.cloud_stride,
        };
        let publishers = node
            .camera(&spec)
            .with_context(|| format!("camera `{}`", camera.name))?;
        tracing::info!(
            camera = %camera.name,
            shared_memory_mb = format!("{:.1}", publishers.budget.total_bytes() as f64 / 1e6),
            "services created"
        );
        let rays = RayTable::new(&camera.model);
        let estimator = DepthEstimator::new(&camera.model, &rays, &config.model)
            .with_context(|| format!("camera `{}`: cannot load the depth model", camera.name))?;
        let source_spec = args
            .source
            .clone()
            .unwrap_or_else(|| "synthetic".to_owned());
        let source = source::open(&source_spec, &camera.model, None, args.seed + index as u64)?;
        let capture = CaptureLoop {
            camera: camera.name.clone(),
            source,
            frames: publishers.frame,
            calibration: publishers.calibration,
            calibration_message: calibration_message(camera),
            pacing: if args.max_rate {
                Pacing::Max
            } else {
                Pacing::Realtime
            },
            repeat: args.repeat,
            max_frames: args.frames,
        };
        let worker = InferenceWorker {
            camera: camera.name.clone(),
            node: Arc::clone(&node),
            estimator,
            rays,
            depth: publishers.depth,
            cloud: publishers.cloud,
            cloud_stride: args.cloud_stride,
        };
        let capture_done = Arc::new(AtomicBool::new(false));
        let (stop_capture, done) = (Arc::clone(&stop), Arc::clone(&capture_done));
        let name = camera.name.clone();
        threads.push(
            std::thread::Builder::new()
                .name(format!("capture-{name}"))
                .spawn(move || {
                    let report = capture.run(&stop_capture);
                    done.store(true, Ordering::Release);
                    tracing::info!(camera = %name, frames = report.frames, errors = report.source_errors, "capture stopped");
                })?,
        );
        let (stop_worker, name) = (Arc::clone(&stop), camera.name.clone());
        threads.push(
            std::thread::Builder::new()
                .name(format!("infer-{name}"))
                .spawn(move || {
                    let report = worker.run(&stop_worker, &capture_done);
                    tracing::info!(
                        camera = %name,
                        frames_in = report.frames_in,
                        frames_out = report.frames_out,
                        skipped = report.skipped,
                        errors = report.errors,
                        "inference stopped"
                    );
                })?,
        );
    }
    tracing::info!(
        cameras = config.cameras.len(),
        prefix = %args.prefix,
        "fisheye-depth daemon running; SIGINT or SIGTERM stops it"
    );
    for thread in threads {
        if thread.join().is_err() {
            tracing::error!("a pipeline thread panicked");
        }
    }
    if stop.load(Ordering::Relaxed) {
        tracing::info!("stopped by signal");
    }
    // Give subscribers a moment to take the last samples before the services go.
    std::thread::sleep(Duration::from_millis(50));
    Ok(ExitCode::SUCCESS)
}
