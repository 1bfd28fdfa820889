//! `run`, `capture` and `infer-worker`: the daemon. Per camera a capture thread (source -> frame
//! service) and an inference worker (frame service -> depth and cloud services), in one process
//! (`run`) or split over two (`capture`, `infer-worker`), until SIGINT or SIGTERM.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context};
use clap::Args;
use fisheye_depth::calibration::RigCamera;
use fisheye_depth::camera::RayTable;
use fisheye_depth::capture::memory::MemoryLoop;
use fisheye_depth::capture::pacing::{Paced, Pacing, PacingSpeed, SharedAnchor};
use fisheye_depth::capture::retry::RetrySettings;
use fisheye_depth::cloud::Unprojector;
use fisheye_depth::config::{CameraSource, Config};
use fisheye_depth::infer::DepthEstimator;
use fisheye_depth::pipeline::{
    calibration_message, lock_step, threads_per_worker, CaptureGate, CaptureLoop, InferenceWorker,
    Progress, WorkerGate,
};
use fisheye_depth::publish::{CameraStreamSpec, StreamNode};

use super::common::{load_config, stereo_stage, warn_about_model, BackendFlag, PrecisionFlag};
use super::source::{self, SyntheticView};
use super::systemd::{Notifier, Watchdog};

/// What every process of the daemon shares.
#[derive(Debug, Args)]
pub struct ServiceArgs {
    /// Config file (default: the built-in synthetic camera and the default student).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Service-name prefix (overrides the config's `streams.prefix`, default `fisheye-depth`).
    #[arg(long)]
    pub prefix: Option<String>,
}

/// Where frames come from and how fast.
#[derive(Debug, Args)]
pub struct SourceArgs {
    /// Source of a single-camera config: `synthetic`, `synthetic:<condition>`, a V4L2 device
    /// (`/dev/video2`) or a recording; it replaces the camera's `[camera.source]`. When absent,
    /// each camera reads its `[camera.source]` device, or the synthetic camera without one.
    #[arg(long)]
    pub source: Option<String>,
    /// Stop each camera after this many frames (default: run until SIGINT / SIGTERM).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Deliver frames as fast as the source gives them instead of at their timestamps.
    #[arg(long)]
    pub max_rate: bool,
    /// Start a recording again at its end.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Seed of the synthetic source.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub replay: source::ReplayFlags,
}

/// The depth model and what is published from it.
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// Model file (overrides the config's `model.path`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[command(flatten)]
    pub runtime: BackendFlag,
    #[command(flatten)]
    pub precision: PrecisionFlag,
    /// Point cloud decimation stride (overrides the config's `streams.cloud-stride`).
    #[arg(long)]
    pub cloud_stride: Option<u32>,
}

/// The synthetic camera renders this many frames (about 2 s at its 30 fps) once and then loops
/// them from memory: rendering a frame costs more than its period, and the model needs the cores.
const SYNTHETIC_LOOP_FRAMES: usize = 64;

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub service: ServiceArgs,
    #[command(flatten)]
    pub source: SourceArgs,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Turn every frame into depth: each camera's source waits for its worker (lock-step)
    /// instead of the worker taking the newest frame and skipping the rest. For recordings and
    /// the synthetic camera; a live camera does not wait and is refused.
    #[arg(long)]
    pub every_frame: bool,
}

#[derive(Debug, Args)]
pub struct CaptureArgs {
    #[command(flatten)]
    pub service: ServiceArgs,
    #[command(flatten)]
    pub source: SourceArgs,
}

#[derive(Debug, Args)]
pub struct InferWorkerArgs {
    #[command(flatten)]
    pub service: ServiceArgs,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Stop each camera's worker after this many depth maps (default: until SIGINT / SIGTERM).
    #[arg(long)]
    pub frames: Option<u64>,
}

pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    serve(
        &args.service,
        Some(&args.source),
        Some((&args.model, None)),
        args.every_frame,
    )
}

pub fn capture(args: &CaptureArgs) -> anyhow::Result<ExitCode> {
    serve(&args.service, Some(&args.source), None, false)
}

pub fn infer_worker(args: &InferWorkerArgs) -> anyhow::Result<ExitCode> {
    serve(&args.service, None, Some((&args.model, args.frames)), false)
}

/// The threads of one daemon process: capture threads when `source` is given, inference workers
/// when `model` is (with a limit on their outputs); `every_frame` lock-steps each camera's two
/// (both must be in this process).
// One straight sequence: config, signals, node, then per camera its threads.
#[allow(clippy::too_many_lines)]
fn serve(
    service: &ServiceArgs,
    source: Option<&SourceArgs>,
    model: Option<(&ModelArgs, Option<u64>)>,
    every_frame: bool,
) -> anyhow::Result<ExitCode> {
    let model_args = model.map(|(args, _)| args);
    let mut config = load_config(
        service.config.as_deref(),
        model_args.and_then(|m| m.model.as_deref()),
        model_args.and_then(|m| m.runtime.backend),
    )?;
    if let Some(model_args) = model_args {
        model_args.precision.apply(&mut config);
    }
    if let Some(prefix) = &service.prefix {
        prefix.clone_into(&mut config.streams.service_prefix);
    }
    if let Some(stride) = model_args.and_then(|m| m.cloud_stride) {
        if stride == 0 {
            bail!("--cloud-stride must be at least 1");
        }
        config.cloud_stride = stride;
    }
    if source.is_some_and(|s| s.source.is_some()) && config.cameras.len() > 1 {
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
    if model.is_some() {
        warn_about_model(&config.model);
    }
    let role = match (source.is_some(), model.is_some()) {
        (true, true) => "daemon",
        (true, false) => "capture",
        _ => "infer-worker",
    };
    let mut settings = config.streams.clone();
    settings.node_name = format!("fisheye-depth-{role}-{}", std::process::id());
    let node = Arc::new(StreamNode::new(settings).context("cannot start the iceoryx2 node")?);
    // The cameras' workers run side by side; `threads_per_worker` says how many runtime threads
    // each gets (a share of the budget).
    let worker_threads = threads_per_worker(config.model.threads, config.cameras.len());
    if model.is_some() && config.cameras.len() > 1 {
        tracing::info!(
            cameras = config.cameras.len(),
            threads = config.model.threads,
            threads_per_worker = worker_threads,
            "the cameras' workers run side by side"
        );
    }
    config.model.threads = worker_threads;
    // Every camera's source is opened and every model loaded before any thread starts: a
    // capture running while the models load would only produce frames to skip, and a later
    // camera would start late.
    let mut pending: Vec<(String, Box<dyn FnOnce() + Send>)> = Vec::new();
    let mut watched = Vec::new();
    // The cameras of a stereo pair play their (replayed or synthetic) frames in step.
    let anchors: Vec<SharedAnchor> = config
        .cameras
        .iter()
        .map(|_| SharedAnchor::default())
        .collect();
    let mut workers_to_make = Vec::with_capacity(config.cameras.len());
    for (index, camera) in config.cameras.iter().enumerate() {
        let spec = CameraStreamSpec {
            camera: camera.name.clone(),
            width: camera.model.width(),
            height: camera.model.height(),
            depth_kind: config.model.depth_kind,
            cloud_stride: config.cloud_stride,
        };
        // Without a capture thread here, the worker must not wait for one to finish.
        let capture_done = Arc::new(AtomicBool::new(false));
        let (capture_gate, worker_gate) = if every_frame {
            let (capture, worker) = lock_step();
            (Some(capture), Some(worker))
        } else {
            (None, None)
        };
        // The watchdog watches what this process makes: depth where it runs the model, else frames.
        let capture_progress = Progress::default();
        if model.is_none() {
            watched.push(capture_progress.clone());
        }
        if let Some(source_args) = source {
            let configured = config.sources.get(index).and_then(Option::as_ref);
            let capture = capture_loop(
                &node,
                &spec,
                camera,
                configured,
                config.source_retry,
                source_args,
                SyntheticView::of(&config, index, source_args.seed),
                config
                    .stereo_group(index)
                    .map(|group| anchors[group].clone()),
                capture_gate,
                capture_progress.clone(),
            )?;
            let (stop, done, name) = (
                Arc::clone(&stop),
                Arc::clone(&capture_done),
                spec.camera.clone(),
            );
            pending.push((
                format!("capture-{name}"),
                Box::new(move || {
                    let report = capture.run(&stop);
                    done.store(true, Ordering::Release);
                    tracing::info!(camera = %name, frames = report.frames, errors = report.source_errors, "capture stopped");
                }),
            ));
        }
        workers_to_make.push((spec, capture_done, worker_gate));
    }
    // The workers once every camera's streams exist: a stereo stage subscribes to its partner's
    // frames from the start.
    for (index, (spec, capture_done, worker_gate)) in workers_to_make.into_iter().enumerate() {
        if let Some((_, max_frames)) = model {
            let progress = Progress::default();
            watched.push(progress.clone());
            let worker = inference_worker(
                &node,
                &spec,
                index,
                &config,
                max_frames,
                worker_gate,
                progress,
            )?;
            let (stop, name) = (Arc::clone(&stop), spec.camera.clone());
            pending.push((
                format!("infer-{name}"),
                Box::new(move || {
                    let report = worker.run(&stop, &capture_done);
                    tracing::info!(
                        camera = %name,
                        frames_in = report.frames_in,
                        frames_out = report.frames_out,
                        skipped = report.skipped,
                        errors = report.errors,
                        non_finite_outputs = report.non_finite_outputs,
                        stereo_paired = report.stereo.paired,
                        stereo_unpaired = report.stereo.unpaired,
                        stereo_accepted = report.stereo.accepted,
                        "inference stopped"
                    );
                }),
            ));
        }
    }
    let mut threads = Vec::new();
    for (name, body) in pending {
        threads.push(std::thread::Builder::new().name(name).spawn(body)?);
    }
    tracing::info!(
        role,
        cameras = config.cameras.len(),
        prefix = %config.streams.service_prefix,
        "fisheye-depth running; SIGINT or SIGTERM stops it"
    );
    // Under systemd (Type=notify): ready now, and the watchdog is fed only while every camera's
    // output moves on.
    let notifier = Notifier::from_env();
    let mut watchdog = Watchdog::from_env(watched);
    if let Some(notifier) = &notifier {
        notifier.notify("READY=1");
    }
    let panicked = supervise(threads, &stop, || {
        if let (Some(notifier), Some(watchdog)) = (&notifier, &mut watchdog) {
            if watchdog.due() {
                notifier.notify("WATCHDOG=1");
            }
        }
    });
    if let Some(notifier) = &notifier {
        notifier.notify("STOPPING=1");
    }
    if !panicked.is_empty() {
        // A non-zero exit, so that a supervisor (systemd's Restart=on-failure) acts.
        anyhow::bail!("pipeline thread(s) panicked: {}", panicked.join(", "));
    }
    if stop.load(Ordering::Relaxed) {
        tracing::info!("stopped by signal");
    }
    // Give subscribers a moment to take the last samples before the services go.
    std::thread::sleep(Duration::from_millis(50));
    Ok(ExitCode::SUCCESS)
}

/// Joins the pipeline threads as they finish (not in order), calling `tick` about every 50 ms
/// meanwhile. A panic in any of them sets `stop`, so the rest end at once: a daemon missing a
/// camera or its depth must not go on looking healthy. Returns the names of those that panicked.
fn supervise(
    threads: Vec<std::thread::JoinHandle<()>>,
    stop: &AtomicBool,
    mut tick: impl FnMut(),
) -> Vec<String> {
    let mut panicked = Vec::new();
    let mut running = threads;
    while !running.is_empty() {
        tick();
        let (finished, still): (Vec<_>, Vec<_>) = running
            .into_iter()
            .partition(std::thread::JoinHandle::is_finished);
        running = still;
        for thread in finished {
            let name = thread.thread().name().unwrap_or("pipeline").to_owned();
            if thread.join().is_err() {
                tracing::error!(thread = %name, "a pipeline thread panicked; stopping");
                stop.store(true, Ordering::Relaxed);
                panicked.push(name);
            }
        }
        if !running.is_empty() {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    panicked
}

// The camera's whole set-up, each piece named.
#[allow(clippy::too_many_arguments)]
fn capture_loop(
    node: &StreamNode,
    spec: &CameraStreamSpec,
    camera: &RigCamera,
    configured: Option<&CameraSource>,
    source_retry: RetrySettings,
    args: &SourceArgs,
    view: SyntheticView,
    anchor: Option<SharedAnchor>,
    gate: Option<CaptureGate>,
    progress: Progress,
) -> anyhow::Result<CaptureLoop> {
    // The source first: a missing camera fails before shared memory is set up.
    let (name, mut source) = source::open_for_camera(
        args.source.as_deref(),
        configured,
        camera,
        &args.replay,
        source_retry,
        None,
        view,
    )?;
    if name.starts_with("synthetic") {
        source = Box::new(MemoryLoop::new(source, SYNTHETIC_LOOP_FRAMES));
    }
    if gate.is_some() && source.is_live() {
        bail!(
            "camera `{}`: --every-frame is for recordings and the synthetic camera; a live camera does not wait for the worker",
            camera.name
        );
    }
    let publishers = node
        .capture_publishers(spec)
        .with_context(|| format!("camera `{}`", camera.name))?;
    let mut paced = Paced::new(
        source,
        Pacing::new(
            if args.max_rate {
                PacingSpeed::Max
            } else {
                PacingSpeed::Realtime
            },
            args.repeat,
        ),
    );
    if let Some(anchor) = anchor {
        paced = paced.with_shared_anchor(anchor);
    }
    Ok(CaptureLoop {
        camera: camera.name.clone(),
        source: paced,
        frames: publishers.frame,
        calibration: publishers.calibration,
        calibration_message: calibration_message(camera),
        max_frames: args.frames,
        source_retry,
        gate,
        progress,
    })
}

fn inference_worker(
    node: &Arc<StreamNode>,
    spec: &CameraStreamSpec,
    index: usize,
    config: &Config,
    max_frames: Option<u64>,
    gate: Option<WorkerGate>,
    progress: Progress,
) -> anyhow::Result<InferenceWorker> {
    let camera = &config.cameras[index];
    let publishers = node
        .depth_publishers(spec)
        .with_context(|| format!("camera `{}`", camera.name))?;
    let stereo = stereo_stage(node, config, index)?;
    let rays = RayTable::new(&camera.model);
    let estimator = DepthEstimator::new(&camera.model, &rays, &config.model)
        .with_context(|| format!("camera `{}`: cannot load the depth model", camera.name))?;
    let unprojector =
        Unprojector::new(&rays, estimator.settings().depth_kind, config.cloud_stride)?;
    Ok(InferenceWorker {
        camera: camera.name.clone(),
        node: Arc::clone(node),
        estimator,
        unprojector,
        depth: publishers.depth,
        cloud: publishers.cloud,
        max_frames,
        gate,
        progress,
        stereo,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spawn(name: &str, body: impl FnOnce() + Send + 'static) -> std::thread::JoinHandle<()> {
        std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(body)
            .expect("spawn")
    }

    #[test]
    fn a_panicking_thread_stops_the_others_and_is_named() {
        let stop = Arc::new(AtomicBool::new(false));
        let waiting = {
            let stop = Arc::clone(&stop);
            // Stands for a capture loop: runs until told to stop (or fails the test after 60 s).
            spawn("capture-cam0", move || {
                let started = std::time::Instant::now();
                while !stop.load(Ordering::Relaxed) {
                    assert!(started.elapsed() < Duration::from_secs(60), "never stopped");
                    std::thread::sleep(Duration::from_millis(5));
                }
            })
        };
        let failing = spawn("infer-cam0", || panic!("a worker broke"));
        let mut ticks = 0;
        let panicked = supervise(vec![waiting, failing], &stop, || ticks += 1);
        assert_eq!(panicked, ["infer-cam0"]);
        assert!(stop.load(Ordering::Relaxed));
        assert!(ticks >= 1);
    }

    #[test]
    fn threads_that_end_normally_report_nothing() {
        let stop = AtomicBool::new(false);
        let threads = vec![spawn("a", || {}), spawn("b", || {})];
        assert!(supervise(threads, &stop, || {}).is_empty());
        assert!(!stop.load(Ordering::Relaxed));
    }
}
