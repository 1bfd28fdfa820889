//! `bench`'s set-up: each camera's source (preloaded into memory), streams, runner, worker and
//! capture loop, as the daemon builds them.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use fisheye_depth::calibration::RigCamera;
use fisheye_depth::camera::RayTable;
use fisheye_depth::capture::memory::MemoryLoop;
use fisheye_depth::capture::pacing::{Paced, Pacing, PacingSpeed};
use fisheye_depth::capture::FrameSource;
use fisheye_depth::cloud::Unprojector;
use fisheye_depth::config::Config;
use fisheye_depth::infer::{
    load_runner, AllocationCountedRunner, DepthEstimator, DepthRunner, ModelSettings,
    RuntimeAllocations,
};
use fisheye_depth::pipeline::{
    calibration_message, lock_step, CaptureLoop, InferenceWorker, Progress,
};
use fisheye_depth::publish::{CameraStreamSpec, SharedMemoryBudget, StreamNode};
use fisheye_depth_client::FrameSubscriber;

use super::super::source;
use super::{BenchArgs, PacingArg};

/// The most memory the preloaded frames of one camera take by default.
const PRELOAD_MAX_BYTES: usize = 128 << 20;

/// The most memory `--preload` may ask for per camera (it is reserved at once).
const PRELOAD_LIMIT_BYTES: usize = 4 << 30;

/// One camera's pipeline, ready to run on its threads.
pub struct CameraPipeline {
    pub worker: InferenceWorker,
    /// The worker's subscription to the camera's frames.
    pub frames: FrameSubscriber,
    pub capture: CaptureLoop,
    /// The allocations the runtime makes inside its runs.
    pub runtime: Arc<RuntimeAllocations>,
    pub source_name: String,
    /// Frames preloaded into memory (0: the source runs live).
    pub preloaded: usize,
    /// The capture loop sends the next frame when the worker asks for it.
    pub lock_stepped: bool,
    pub model_id: String,
    pub backend: &'static str,
    /// The shared memory this camera's streams reserve.
    pub shared_memory_bytes: usize,
}

/// Builds camera `index`'s pipeline on `node`, with `model` (the runtime threads of one
/// worker).
pub fn camera_pipeline(
    args: &BenchArgs,
    config: &Config,
    model: &ModelSettings,
    node: &Arc<StreamNode>,
    index: usize,
) -> anyhow::Result<CameraPipeline> {
    let camera = &config.cameras[index];
    let spec = CameraStreamSpec {
        camera: camera.name.clone(),
        width: camera.model.width(),
        height: camera.model.height(),
        depth_kind: config.model.depth_kind,
        cloud_stride: config.cloud_stride,
    };
    let shared_memory_bytes = SharedMemoryBudget::new(node.settings(), &spec).total_bytes();
    let (source_name, source, preloaded) = bench_source(args, config, index)?;
    // Lock-step at max pacing: the next frame goes out when the worker asks for it. A live
    // camera does not wait, and `realtime` pacing keeps the daemon's latest-frame-wins.
    let lock_stepped = args.pacing == PacingArg::Max && !source.is_live();
    let (capture_gate, worker_gate) = if lock_stepped {
        let (capture, worker) = lock_step();
        (Some(capture), Some(worker))
    } else {
        (None, None)
    };
    let capture_publishers = node.capture_publishers(&spec)?;
    let depth_publishers = node.depth_publishers(&spec)?;
    let rays = RayTable::new(&camera.model);
    let (runner, runtime) = AllocationCountedRunner::new(
        load_runner(model)
            .with_context(|| format!("camera `{}`: cannot load the depth model", camera.name))?,
    );
    let (model_id, backend) = (runner.model_id().to_owned(), runner.backend());
    let estimator = DepthEstimator::with_runner(&camera.model, &rays, model, Box::new(runner))
        .with_context(|| format!("camera `{}`", camera.name))?;
    let unprojector =
        Unprojector::new(&rays, estimator.settings().depth_kind, config.cloud_stride)?;
    let worker = InferenceWorker {
        camera: camera.name.clone(),
        node: Arc::clone(node),
        estimator,
        unprojector,
        depth: depth_publishers.depth,
        cloud: depth_publishers.cloud,
        max_frames: None,
        gate: worker_gate,
        progress: Progress::default(),
        // Set once every camera's streams exist (`bench::run`).
        stereo: None,
    };
    let capture = CaptureLoop {
        camera: camera.name.clone(),
        // Looped: a bench runs as long as it measures, whatever the source holds.
        source: Paced::new(
            source,
            Pacing::new(
                match args.pacing {
                    PacingArg::Max => PacingSpeed::Max,
                    PacingArg::Realtime => PacingSpeed::Realtime,
                },
                true,
            ),
        ),
        frames: capture_publishers.frame,
        calibration: capture_publishers.calibration,
        calibration_message: calibration_message(camera),
        source_retry: config.source_retry,
        max_frames: None,
        gate: capture_gate,
        progress: Progress::default(),
    };
    let frames = worker.subscribe()?;
    Ok(CameraPipeline {
        worker,
        frames,
        capture,
        runtime,
        source_name,
        preloaded,
        lock_stepped,
        model_id,
        backend,
        shared_memory_bytes,
    })
}

/// Opens camera `index`'s source for the bench; a source that is not live is preloaded into a
/// [`MemoryLoop`] unless `--preload 0`. Returns the source's name, the source and how many
/// frames it holds.
fn bench_source(
    args: &BenchArgs,
    config: &Config,
    index: usize,
) -> anyhow::Result<(String, Box<dyn FrameSource>, usize)> {
    let camera: &RigCamera = &config.cameras[index];
    let (name, source) = source::open_for_camera(
        args.source.as_deref(),
        config.sources.get(index).and_then(Option::as_ref),
        camera,
        &args.replay,
        config.source_retry,
        None,
        source::SyntheticView::of(config, index, args.seed),
    )?;
    let frame_bytes = (camera.model.width() as usize * camera.model.height() as usize).max(1);
    let frames = match args.preload {
        Some(frames) if frames.saturating_mul(frame_bytes) > PRELOAD_LIMIT_BYTES => bail!(
            "--preload {frames}: {frames} frames of {}x{} would take {} MiB per camera; at most \
             {} frames ({} MiB) fit",
            camera.model.width(),
            camera.model.height(),
            frames.saturating_mul(frame_bytes) >> 20,
            PRELOAD_LIMIT_BYTES / frame_bytes,
            PRELOAD_LIMIT_BYTES >> 20
        ),
        Some(frames) => frames,
        None => usize::try_from(args.warmup.saturating_add(args.frames))
            .unwrap_or(usize::MAX)
            .min((PRELOAD_MAX_BYTES / frame_bytes).max(1)),
    };
    if source.is_live() || frames == 0 {
        return Ok((name, source, 0));
    }
    let started = Instant::now();
    let mut preloaded = MemoryLoop::new(source, frames);
    let stored = preloaded
        .fill()
        .with_context(|| format!("camera `{}`: cannot preload the source", camera.name))?;
    if stored == 0 {
        bail!(
            "camera `{}`: the source `{name}` has no frames",
            camera.name
        );
    }
    tracing::info!(
        camera = %camera.name,
        frames = stored,
        seconds = format!("{:.1}", started.elapsed().as_secs_f64()),
        "source preloaded into memory; it is replayed from there"
    );
    Ok((name, Box::new(preloaded), stored))
}
