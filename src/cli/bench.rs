//! `bench`: the real pipeline on a replay or the synthetic camera (source -> frame service ->
//! runner -> depth and cloud services -> subscribers in the same process), after a warm-up, with
//! per-stage percentiles, fps per camera, CPU time, peak RSS, the shared memory reserved and the
//! heap allocations per frame.
//!
//! It measures the pipeline, not the source: the frames are rendered (or decoded) into memory
//! before timing starts and replayed from there, and at `--pacing max` the source runs in
//! lock-step with the worker (a frame is sent when the worker asks for one), so every frame
//! becomes a depth map and none is produced only to be skipped. `--reference` times the bare
//! runtime (the same runner, on the same preprocessed input, in a loop) in the same run and
//! reports service/bare.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use fisheye_depth::allocations::{self, thread_counts, AllocationCounts};
use fisheye_depth::camera::RayTable;
use fisheye_depth::capture::memory::MemoryLoop;
use fisheye_depth::capture::FrameSource;
use fisheye_depth::clock::process_cpu_ns;
use fisheye_depth::infer::{load_runner, AllocationCountedRunner, DepthEstimator};
use fisheye_depth::pipeline::{
    calibration_message, lock_step, monotonic_ns, quantile_index, threads_per_worker, CaptureLoop,
    CaptureReport, CaptureStep, InferenceWorker, Pacing, Progress, WorkerReport, WorkerStep,
};
use fisheye_depth::publish::{CameraStreamSpec, SharedMemoryBudget, StreamNode};
use fisheye_depth_client::Client;
use serde_json::json;

use super::common::{load_config, warn_about_model, BackendFlag};
use super::source;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Config file (default: the built-in synthetic camera and the default student).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// `synthetic`, `synthetic:<condition>` or a recording (looped when it ends); default: each
    /// camera's `[camera.source]` (a device or a recording), else the synthetic camera.
    #[arg(long)]
    pub source: Option<String>,
    /// Depth maps measured per camera, after the warm-up.
    #[arg(long, default_value_t = 30)]
    pub frames: u64,
    /// Depth maps per camera before measuring starts.
    #[arg(long, default_value_t = 3)]
    pub warmup: u64,
    /// Model file (overrides the config's `model.path`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[command(flatten)]
    pub runtime: BackendFlag,
    /// Subscribers of each camera's depth and cloud streams.
    #[arg(long, default_value_t = 1)]
    pub subscribers: usize,
    /// How the source is paced: `max` (as fast as it gives frames) or `realtime` (its
    /// timestamps, e.g. 30 fps).
    #[arg(long, value_enum, default_value_t = PacingArg::Max)]
    pub pacing: PacingArg,
    /// Point cloud decimation stride (overrides the config's `streams.cloud-stride`).
    #[arg(long)]
    pub cloud_stride: Option<u32>,
    /// Also write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Seed of the synthetic source.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub replay: source::ReplayFlags,
    /// Frames per camera rendered or decoded into memory before timing and replayed from
    /// there in a loop (default: warm-up + measured frames, at most 128 MiB per camera); 0: the
    /// source renders or decodes during the run. Live cameras are never preloaded.
    #[arg(long)]
    pub preload: Option<usize>,
    /// Also time the bare runtime (each camera's runner on the input of its last frame, in a
    /// loop without the pipeline) after the run, and report service/bare.
    #[arg(long)]
    pub reference: bool,
}

/// The most memory the preloaded frames of one camera take by default.
const PRELOAD_MAX_BYTES: usize = 128 << 20;

/// The most memory `--preload` may ask for per camera (it is reserved at once).
const PRELOAD_LIMIT_BYTES: usize = 4 << 30;

/// The most latency samples a thread reserves room for (8 or 16 bytes each); a longer run
/// keeps the first ones.
const MAX_SAMPLES: usize = 1 << 20;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PacingArg {
    Max,
    Realtime,
}

/// The stages of the report, in pipeline order.
const STAGES: [&str; 8] = [
    "source",
    "handoff",
    "preprocess",
    "inference",
    "postprocess",
    "cloud",
    "publish",
    "end_to_end",
];

/// How long a subscriber waits per receive before checking whether the run is over.
const RECEIVE_WAIT: Duration = Duration::from_millis(100);

/// What one camera's threads return.
struct CameraRun {
    camera: String,
    worker: WorkerReport,
    /// From the end of warm-up to this camera's last measured depth map.
    elapsed: Duration,
    source_ns: Vec<u64>,
    end_to_end_ns: Vec<u64>,
    delivered: u64,
    subscriber_lost: u64,
}

/// Percentiles of one stage in milliseconds.
#[derive(Clone, Copy, Debug)]
struct Percentiles {
    p50_ms: f64,
    p95_ms: f64,
    p99_ms: f64,
    samples: usize,
}

fn percentiles(mut samples_ns: Vec<u64>) -> Option<Percentiles> {
    if samples_ns.is_empty() {
        return None;
    }
    samples_ns.sort_unstable();
    let at = |q: f64| samples_ns[quantile_index(samples_ns.len(), q)] as f64 / 1e6;
    Some(Percentiles {
        p50_ms: at(0.50),
        p95_ms: at(0.95),
        p99_ms: at(0.99),
        samples: samples_ns.len(),
    })
}

/// Peak resident set size (VmHWM of /proc/self/status), `None` where there is no procfs.
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|line| line.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// What one camera's worker thread returns: the worker itself (its runner is timed bare
/// afterwards), its report, our allocations and how long its measured depth maps took.
struct WorkerRun {
    worker: InferenceWorker,
    report: WorkerReport,
    allocations: AllocationCounts,
    elapsed: Duration,
    /// Why the worker gave up before its frames were done (the model failed
    /// [`MAX_FAILURES_IN_A_ROW`] frames in a row), if it did.
    gave_up: Option<String>,
}

/// A worker whose frames fail this many times in a row (a model that fails on every frame)
/// gives up and the bench ends with an error, instead of waiting for ever for frames that
/// never succeed.
const MAX_FAILURES_IN_A_ROW: u32 = 20;

/// Steps `worker` until `wanted` frames were processed, `stop` is set, or
/// [`MAX_FAILURES_IN_A_ROW`] steps in a row failed (then `Err` with a reason, and `stop` is set
/// so that every other thread ends too). `processed` counts each success.
fn step_until_done(
    worker: &mut InferenceWorker,
    frames: &mut fisheye_depth_client::FrameSubscriber,
    report: &mut WorkerReport,
    wanted: u64,
    stop: &AtomicBool,
    mut processed: impl FnMut(),
) -> Result<(), String> {
    let mut done = 0;
    let mut failed_in_a_row = 0;
    while done < wanted && !stop.load(Ordering::Relaxed) {
        match worker.step(frames, RECEIVE_WAIT, report) {
            WorkerStep::Processed => {
                done += 1;
                failed_in_a_row = 0;
                processed();
            }
            WorkerStep::Idle => {}
            WorkerStep::Failed => {
                failed_in_a_row += 1;
                if failed_in_a_row >= MAX_FAILURES_IN_A_ROW {
                    stop.store(true, Ordering::Relaxed);
                    return Err(format!(
                        "camera `{}`: {failed_in_a_row} frames in a row failed (the warnings \
                         above say why); {done} of {wanted} done",
                        worker.camera
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Opens camera `index`'s source for the bench; a source that is not live is preloaded into a
/// [`MemoryLoop`] unless `--preload 0`. Returns the source and how many frames it holds.
fn bench_source(
    args: &BenchArgs,
    camera: &fisheye_depth::calibration::RigCamera,
    configured: Option<&fisheye_depth::config::CameraSource>,
    retry: fisheye_depth::capture::retry::RetrySettings,
    index: usize,
) -> anyhow::Result<(String, Box<dyn FrameSource>, usize)> {
    let (name, source) = source::open_for_camera(
        args.source.as_deref(),
        configured,
        camera,
        &args.replay,
        retry,
        None,
        args.seed + index as u64,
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

// One straight sequence: set up every camera, run, then report.
#[allow(clippy::too_many_lines)]
pub fn run(args: &BenchArgs) -> anyhow::Result<ExitCode> {
    if args.frames == 0 {
        bail!("--frames must be at least 1");
    }
    if args.subscribers == 0 {
        bail!("--subscribers must be at least 1 (the end-to-end stage is measured there)");
    }
    if args.warmup.checked_add(args.frames).is_none() {
        bail!(
            "--warmup {} and --frames {} add up past what can be counted",
            args.warmup,
            args.frames
        );
    }
    let mut config = load_config(
        args.config.as_deref(),
        args.model.as_deref(),
        args.runtime.backend,
    )?;
    if let Some(stride) = args.cloud_stride {
        if stride == 0 {
            bail!("--cloud-stride must be at least 1");
        }
        config.cloud_stride = stride;
    }
    warn_about_model(&config.model);
    if !allocations::is_counting() {
        tracing::warn!("the counting allocator is not installed: allocation counts read 0");
    }
    let mut settings = config.streams.clone();
    settings.service_prefix = format!("fisheye-depth-bench-{}", std::process::id());
    settings.node_name = format!("fisheye-depth-bench-{}", std::process::id());
    settings.max_subscribers = settings.max_subscribers.max(args.subscribers + 1);
    // Every subscriber thread is a node of its own (as a subscriber process would be).
    settings.max_nodes = settings
        .max_nodes
        .max(args.subscribers * config.cameras.len() + 4);
    let node =
        Arc::new(StreamNode::new(settings.clone()).context("cannot start the iceoryx2 node")?);

    let cameras = config.cameras.len();
    // The cameras' workers get their runtime threads as in the daemon.
    let mut model_settings = config.model.clone();
    model_settings.threads =
        threads_per_worker(config.model.threads, cameras, model_settings.backend);
    let stop = Arc::new(AtomicBool::new(false));
    // Set when warm-up is over: the threads count their own allocations from then on.
    let measuring = Arc::new(AtomicBool::new(false));
    let processed = Arc::new(AtomicU64::new(0));
    // Every worker and the main thread meet when warm-up is over.
    let warmed_up = Arc::new(Barrier::new(cameras + 1));
    let mut shared_memory_bytes = 0usize;
    let mut capture_threads = Vec::new();
    let mut worker_threads = Vec::new();
    let mut subscriber_threads = Vec::new();
    let mut model_id = String::new();
    let mut backend = "";
    let mut preloaded_frames = 0;
    let mut source_names = Vec::new();
    let mut lock_stepped = 0;
    for (index, camera) in config.cameras.iter().enumerate() {
        let spec = CameraStreamSpec {
            camera: camera.name.clone(),
            width: camera.model.width(),
            height: camera.model.height(),
            depth_kind: config.model.depth_kind,
            cloud_stride: config.cloud_stride,
        };
        shared_memory_bytes += SharedMemoryBudget::new(&settings, &spec).total_bytes();
        let (source_name, source, stored) = bench_source(
            args,
            camera,
            config.sources.get(index).and_then(Option::as_ref),
            config.source_retry,
            index,
        )?;
        preloaded_frames = preloaded_frames.max(stored);
        source_names.push(source_name);
        // Lock-step at max pacing: the next frame goes out when the worker asks for it. A live
        // camera does not wait, and `realtime` pacing keeps the daemon's latest-frame-wins.
        let (capture_gate, worker_gate) = if args.pacing == PacingArg::Max && !source.is_live() {
            lock_stepped += 1;
            let (capture, worker) = lock_step();
            (Some(capture), Some(worker))
        } else {
            (None, None)
        };
        let capture_publishers = node.capture_publishers(&spec)?;
        let depth_publishers = node.depth_publishers(&spec)?;
        let rays = RayTable::new(&camera.model);
        let (runner, counts) =
            AllocationCountedRunner::new(load_runner(&model_settings).with_context(|| {
                format!("camera `{}`: cannot load the depth model", camera.name)
            })?);
        model_id = runner_id(&runner);
        backend = fisheye_depth::infer::DepthRunner::backend(&runner);
        let estimator =
            DepthEstimator::with_runner(&camera.model, &rays, &model_settings, Box::new(runner))
                .with_context(|| format!("camera `{}`", camera.name))?;
        let mut worker = InferenceWorker {
            camera: camera.name.clone(),
            node: Arc::clone(&node),
            estimator,
            rays,
            depth: depth_publishers.depth,
            cloud: depth_publishers.cloud,
            cloud_stride: config.cloud_stride,
            max_frames: None,
            gate: worker_gate,
            progress: Progress::default(),
        };
        let capture = CaptureLoop {
            camera: camera.name.clone(),
            source,
            frames: capture_publishers.frame,
            calibration: capture_publishers.calibration,
            calibration_message: calibration_message(camera),
            pacing: match args.pacing {
                PacingArg::Max => Pacing::Max,
                PacingArg::Realtime => Pacing::Realtime,
            },
            repeat: true,
            source_retry: config.source_retry,
            max_frames: None,
            gate: capture_gate,
            progress: Progress::default(),
        };
        // Subscribers first, so that they see every depth map.
        for subscriber in 0..args.subscribers {
            let (prefix, name, stop) = (
                settings.service_prefix.clone(),
                camera.name.clone(),
                Arc::clone(&stop),
            );
            let capacity = usize::try_from(args.warmup + args.frames)
                .unwrap_or(usize::MAX)
                .saturating_add(16)
                .min(MAX_SAMPLES);
            let warmup = args.warmup;
            subscriber_threads.push((
                index,
                std::thread::Builder::new()
                    .name(format!("bench-sub{subscriber}-{name}"))
                    .spawn(move || subscribe(&prefix, &name, &stop, capacity, warmup))?,
            ));
        }
        let mut frames = worker.subscribe()?;
        let (stop_capture, measuring_capture, name) = (
            Arc::clone(&stop),
            Arc::clone(&measuring),
            camera.name.clone(),
        );
        capture_threads.push(
            std::thread::Builder::new()
                .name(format!("bench-capture-{name}"))
                .spawn(move || run_capture(capture, &stop_capture, &measuring_capture))?,
        );
        let (processed, warmed_up, stop_worker) = (
            Arc::clone(&processed),
            Arc::clone(&warmed_up),
            Arc::clone(&stop),
        );
        let (warmup, measured) = (args.warmup, args.frames);
        worker_threads.push(
            std::thread::Builder::new()
                .name(format!("bench-infer-{name}"))
                .spawn(move || -> WorkerRun {
                    let mut report = WorkerReport::default();
                    let warm = step_until_done(
                        &mut worker,
                        &mut frames,
                        &mut report,
                        warmup,
                        &stop_worker,
                        || {},
                    );
                    report = WorkerReport::default();
                    let skipped_before = frames.stats().skipped + frames.stats().lost;
                    // Every worker meets the main thread here, failed or not.
                    warmed_up.wait();
                    let started = Instant::now();
                    let (start, runtime_start) = (thread_counts(), counts.counts());
                    let gave_up = warm
                        .and_then(|()| {
                            step_until_done(
                                &mut worker,
                                &mut frames,
                                &mut report,
                                measured,
                                &stop_worker,
                                || {
                                    processed.fetch_add(1, Ordering::Relaxed);
                                },
                            )
                        })
                        .err();
                    let elapsed = started.elapsed();
                    // The runner's allocations on this thread are the runtime's, not ours.
                    let ours = thread_counts()
                        .since(start)
                        .since(counts.counts().since(runtime_start));
                    report.skipped = frames.stats().skipped + frames.stats().lost - skipped_before;
                    // No more frames wanted: a lock-stepped capture loop stops waiting.
                    if let Some(gate) = &worker.gate {
                        gate.close();
                    }
                    WorkerRun {
                        worker,
                        report,
                        allocations: ours,
                        elapsed,
                        gave_up,
                    }
                })?,
        );
    }

    warmed_up.wait();
    measuring.store(true, Ordering::Relaxed);
    let started = Instant::now();
    let cpu_start = process_cpu_ns();
    let allocations_start = allocations::process_counts();
    let total = args.frames * cameras as u64;
    let progress = indicatif::ProgressBar::new(total);
    while processed.load(Ordering::Relaxed) < total {
        progress.set_position(processed.load(Ordering::Relaxed));
        std::thread::sleep(Duration::from_millis(100));
        if worker_threads
            .iter()
            .all(std::thread::JoinHandle::is_finished)
        {
            break;
        }
    }
    let mut workers = Vec::new();
    let mut runs = Vec::new();
    let mut gave_up = Vec::new();
    // Allocations of our own threads (capture, worker outside the runtime, subscribers).
    let mut ours = AllocationCounts::default();
    for thread in worker_threads {
        let run = thread
            .join()
            .map_err(|_| anyhow::anyhow!("an inference worker panicked"))?;
        ours += run.allocations;
        gave_up.extend(run.gave_up);
        runs.push(CameraRun {
            camera: run.worker.camera.clone(),
            worker: run.report,
            elapsed: run.elapsed,
            source_ns: Vec::new(),
            end_to_end_ns: Vec::new(),
            delivered: 0,
            subscriber_lost: 0,
        });
        workers.push(run.worker);
    }
    let elapsed = started.elapsed();
    let cpu_ns = process_cpu_ns() - cpu_start;
    let allocations_spent = allocations::process_counts().since(allocations_start);
    progress.finish_and_clear();
    // Let the subscribers take the last messages, then stop everything.
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    let mut captured_frames = 0;
    for (run, thread) in runs.iter_mut().zip(capture_threads) {
        let (report, measured_frames, allocations) = thread
            .join()
            .map_err(|_| anyhow::anyhow!("a capture thread panicked"))?;
        run.source_ns = report.source.samples_ns().to_vec();
        captured_frames += measured_frames;
        ours += allocations;
    }
    for (index, thread) in subscriber_threads {
        let received = thread
            .join()
            .map_err(|_| anyhow::anyhow!("a subscriber panicked"))??;
        ours += received.allocations;
        let run = &mut runs[index];
        run.subscriber_lost += received.lost;
        for (sequence, end_to_end_ns) in received.samples {
            if sequence >= args.warmup {
                run.end_to_end_ns.push(end_to_end_ns);
                run.delivered += 1;
            }
        }
    }
    if !gave_up.is_empty() {
        bail!("the bench gave up: {}", gave_up.join("; "));
    }
    // The bare runtime, with the pipeline's threads gone: the same runners, their inputs
    // still holding the last frame each.
    let bare = if args.reference {
        let samples = time_bare_runtime(&mut workers, args.warmup, args.frames)?;
        percentiles(samples)
    } else {
        None
    };
    drop(workers);

    let frames_total: u64 = runs.iter().map(|r| r.worker.frames_out).sum();
    let mut stages = serde_json::Map::new();
    let mut table = Vec::new();
    for stage in STAGES {
        let samples: Vec<u64> = runs
            .iter_mut()
            .flat_map(|run| stage_samples(run, stage))
            .collect();
        if let Some(p) = percentiles(samples) {
            stages.insert(
                stage.to_owned(),
                json!({"p50_ms": p.p50_ms, "p95_ms": p.p95_ms, "p99_ms": p.p99_ms, "samples": p.samples}),
            );
            table.push((stage, p));
        }
    }
    let stage_p50 = |name: &str| {
        table
            .iter()
            .find(|(stage, _)| *stage == name)
            .map_or(0.0, |(_, p)| p.p50_ms)
    };
    let (end_to_end_ms, inference_ms) = (stage_p50("end_to_end"), stage_p50("inference"));
    let outside_model_ms = (end_to_end_ms - inference_ms).max(0.0);
    let stage_sum_ms: f64 = ["handoff", "preprocess", "postprocess", "cloud", "publish"]
        .iter()
        .map(|stage| stage_p50(stage))
        .sum();
    let per_frame = |count: u64| count as f64 / frames_total.max(1) as f64;
    let fps = frames_total as f64 / elapsed.as_secs_f64() / cameras as f64;
    let per_camera: Vec<serde_json::Value> = runs.iter_mut().map(camera_summary).collect();
    let expected_deliveries = frames_total * args.subscribers as u64;
    let delivered: u64 = runs.iter().map(|r| r.delivered).sum();
    let reference = bare.map(|bare| {
        let frame_ms = 1e3 / fps.max(f64::MIN_POSITIVE);
        json!({
            "p50_ms": bare.p50_ms,
            "p95_ms": bare.p95_ms,
            "p99_ms": bare.p99_ms,
            "samples": bare.samples,
            "service_over_bare": {
                "end_to_end": end_to_end_ms / bare.p50_ms,
                "inference": inference_ms / bare.p50_ms,
                "frame_time": frame_ms / bare.p50_ms,
            },
        })
    });
    let report = json!({
        "frames": frames_total,
        "cameras": cameras,
        "subscribers": args.subscribers,
        "warmup_frames": args.warmup,
        "source": source_names,
        "pacing": match args.pacing { PacingArg::Max => "max", PacingArg::Realtime => "realtime" },
        "lock_step": lock_stepped == cameras,
        "preloaded_frames": preloaded_frames,
        "backend": backend,
        "model": model_id,
        "network_width": config.model.network_width,
        "network_height": config.model.network_height,
        "threads": config.model.threads,
        "threads_per_worker": model_settings.threads,
        "elapsed_s": elapsed.as_secs_f64(),
        "fps": fps,
        "per_camera": per_camera,
        "cpu_ms_per_frame": cpu_ns as f64 / 1e6 / frames_total.max(1) as f64,
        "peak_rss_bytes": peak_rss_bytes(),
        "shared_memory_bytes": shared_memory_bytes,
        "allocs_per_frame": per_frame(allocations_spent.allocations),
        "allocs_per_frame_outside_runtime": per_frame(ours.allocations),
        "large_allocs_per_frame_outside_runtime": per_frame(ours.large_allocations),
        "frames_captured": captured_frames,
        "frames_skipped": runs.iter().map(|r| r.worker.skipped).sum::<u64>(),
        "non_finite_outputs": runs.iter().map(|r| r.worker.non_finite_outputs).sum::<u64>(),
        "frames_with_non_finite": runs.iter().map(|r| r.worker.frames_with_non_finite).sum::<u64>(),
        "deliveries_expected": expected_deliveries,
        "deliveries_received": delivered,
        "subscriber_lost": runs.iter().map(|r| r.subscriber_lost).sum::<u64>(),
        "outside_model": {
            "ms": outside_model_ms,
            "share_of_end_to_end": outside_model_ms / end_to_end_ms.max(f64::MIN_POSITIVE),
            "stage_sum_ms": stage_sum_ms,
        },
        "reference": reference,
        "stages": stages,
    });
    print_table(&report, &table);
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report).context("cannot serialise the report")?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// One camera's line of the report.
fn camera_summary(run: &mut CameraRun) -> serde_json::Value {
    let p50 = |samples: Vec<u64>| percentiles(samples).map(|p| p.p50_ms);
    json!({
        "camera": run.camera,
        "frames": run.worker.frames_out,
        "fps": run.worker.frames_out as f64 / run.elapsed.as_secs_f64().max(f64::MIN_POSITIVE),
        "inference_p50_ms": p50(stage_samples(run, "inference")),
        "end_to_end_p50_ms": p50(stage_samples(run, "end_to_end")),
        "frames_skipped": run.worker.skipped,
        "non_finite_outputs": run.worker.non_finite_outputs,
        "deliveries_received": run.delivered,
    })
}

/// Times each worker's runner bare: `warmup` runs, then `frames` timed runs, the cameras side
/// by side (as their workers ran) from a common start. Returns every run's time in ns.
fn time_bare_runtime(
    workers: &mut [InferenceWorker],
    warmup: u64,
    frames: u64,
) -> anyhow::Result<Vec<u64>> {
    let start = Barrier::new(workers.len());
    std::thread::scope(|scope| {
        let threads: Vec<_> = workers
            .iter_mut()
            .map(|worker| {
                let start = &start;
                scope.spawn(move || -> anyhow::Result<Vec<u64>> {
                    let camera = worker.camera.clone();
                    let runner = worker.estimator.runner_mut();
                    let warm = (0..warmup).try_for_each(|_| runner.run().map(|_| ()));
                    // Every thread meets here, failed or not, so none waits for ever.
                    start.wait();
                    warm.with_context(|| format!("camera `{camera}`: bare runtime"))?;
                    let mut samples = Vec::with_capacity(
                        usize::try_from(frames)
                            .unwrap_or(MAX_SAMPLES)
                            .min(MAX_SAMPLES),
                    );
                    for _ in 0..frames {
                        let started = Instant::now();
                        runner
                            .run()
                            .with_context(|| format!("camera `{camera}`: bare runtime"))?;
                        samples.push(started.elapsed().as_nanos() as u64);
                    }
                    Ok(samples)
                })
            })
            .collect();
        let mut samples = Vec::new();
        for thread in threads {
            samples.extend(
                thread
                    .join()
                    .map_err(|_| anyhow::anyhow!("a bare runtime thread panicked"))??,
            );
        }
        Ok(samples)
    })
}

/// The capture loop, stepped here so that its thread's allocations are counted from the end of
/// warm-up; returns its report, the frames captured while measuring and their allocations.
fn run_capture(
    mut capture: CaptureLoop,
    stop: &AtomicBool,
    measuring: &AtomicBool,
) -> (CaptureReport, u64, AllocationCounts) {
    let mut state = capture.start();
    let mut measured_from: Option<(AllocationCounts, u64)> = None;
    while !stop.load(Ordering::Relaxed) {
        if measured_from.is_none() && measuring.load(Ordering::Relaxed) {
            measured_from = Some((thread_counts(), state.report.frames));
        }
        match capture.step_until(&mut state, stop) {
            CaptureStep::Sent | CaptureStep::Rewound | CaptureStep::Reconnecting => {}
            CaptureStep::Failed { retry_in } => {
                fisheye_depth::capture::pacing::sleep_unless_stopped(retry_in, stop);
            }
            CaptureStep::Ended | CaptureStep::Unwanted => break,
        }
    }
    let (allocations, frames) = measured_from
        .map_or((AllocationCounts::default(), 0), |(start, frames)| {
            (thread_counts().since(start), state.report.frames - frames)
        });
    (state.report, frames, allocations)
}

fn runner_id(runner: &AllocationCountedRunner) -> String {
    fisheye_depth::infer::DepthRunner::model_id(runner).to_owned()
}

fn stage_samples(run: &mut CameraRun, stage: &str) -> Vec<u64> {
    let stages = &run.worker.stages;
    let window = match stage {
        "source" => return run.source_ns.clone(),
        "end_to_end" => return run.end_to_end_ns.clone(),
        "handoff" => &stages.handoff,
        "preprocess" => &stages.preprocess,
        "inference" => &stages.inference,
        "postprocess" => &stages.postprocess,
        "cloud" => &stages.cloud,
        "publish" => &stages.publish,
        _ => return Vec::new(),
    };
    window.samples_ns().to_vec()
}

/// The sources of the report's `source` array, comma separated.
fn source_list(sources: &serde_json::Value) -> String {
    sources.as_array().map_or_else(
        || sources.as_str().unwrap_or("?").to_owned(),
        |sources| {
            sources
                .iter()
                .map(|s| s.as_str().unwrap_or("?"))
                .collect::<Vec<_>>()
                .join(", ")
        },
    )
}

fn print_table(report: &serde_json::Value, table: &[(&str, Percentiles)]) {
    println!(
        "{} x {} depth maps ({} camera(s), {} subscriber(s)) on {} ({}), {:.2} fps per camera",
        report["frames"],
        report["model"].as_str().unwrap_or("?"),
        report["cameras"],
        report["subscribers"],
        report["backend"].as_str().unwrap_or("?"),
        source_list(&report["source"]),
        report["fps"].as_f64().unwrap_or(0.0),
    );
    println!(
        "{:<12} {:>10} {:>10} {:>10}",
        "stage", "p50 ms", "p95 ms", "p99 ms"
    );
    for (stage, p) in table {
        println!(
            "{stage:<12} {:>10.3} {:>10.3} {:>10.3}",
            p.p50_ms, p.p95_ms, p.p99_ms
        );
    }
    let mib = |value: &serde_json::Value| {
        value.as_f64().map_or_else(
            || "?".to_owned(),
            |b| format!("{:.1} MiB", b / f64::from(1u32 << 20)),
        )
    };
    println!(
        "cpu {:.1} ms/frame, peak RSS {}, shared memory {}, allocations/frame {:.1} ({:.2} outside the runtime, {:.2} frame-sized)",
        report["cpu_ms_per_frame"].as_f64().unwrap_or(0.0),
        mib(&report["peak_rss_bytes"]),
        mib(&report["shared_memory_bytes"]),
        report["allocs_per_frame"].as_f64().unwrap_or(0.0),
        report["allocs_per_frame_outside_runtime"].as_f64().unwrap_or(0.0),
        report["large_allocs_per_frame_outside_runtime"].as_f64().unwrap_or(0.0),
    );
    println!(
        "non-finite model outputs {} (in {} frames)",
        report["non_finite_outputs"], report["frames_with_non_finite"]
    );
    println!(
        "frames skipped by the worker {} ({}), deliveries {}/{}",
        report["frames_skipped"],
        if report["lock_step"].as_bool() == Some(true) {
            "lock-step: every frame is wanted"
        } else {
            "latest frame wins"
        },
        report["deliveries_received"],
        report["deliveries_expected"]
    );
    if let Some(cameras) = report["per_camera"].as_array().filter(|c| c.len() > 1) {
        for camera in cameras {
            println!(
                "camera {:<8} {:>8.3} fps, inference p50 {:.3} ms, end to end p50 {:.3} ms, skipped {}",
                camera["camera"].as_str().unwrap_or("?"),
                camera["fps"].as_f64().unwrap_or(0.0),
                camera["inference_p50_ms"].as_f64().unwrap_or(f64::NAN),
                camera["end_to_end_p50_ms"].as_f64().unwrap_or(f64::NAN),
                camera["frames_skipped"],
            );
        }
    }
    let outside = &report["outside_model"];
    println!(
        "outside the model: {:.3} ms of the end-to-end p50 ({:.2} %; stages around it sum to {:.3} ms)",
        outside["ms"].as_f64().unwrap_or(f64::NAN),
        100.0 * outside["share_of_end_to_end"].as_f64().unwrap_or(f64::NAN),
        outside["stage_sum_ms"].as_f64().unwrap_or(f64::NAN),
    );
    let reference = &report["reference"];
    if !reference.is_null() {
        let ratio = &reference["service_over_bare"];
        println!(
            "bare runtime p50 {:.3} ms (p95 {:.3}, {} runs); service/bare: end to end {:.3}x, inference {:.3}x, frame time {:.3}x",
            reference["p50_ms"].as_f64().unwrap_or(f64::NAN),
            reference["p95_ms"].as_f64().unwrap_or(f64::NAN),
            reference["samples"],
            ratio["end_to_end"].as_f64().unwrap_or(f64::NAN),
            ratio["inference"].as_f64().unwrap_or(f64::NAN),
            ratio["frame_time"].as_f64().unwrap_or(f64::NAN),
        );
    }
}

/// What a subscriber thread received: (depth sequence, capture -> receive ns) per depth map,
/// and its allocations from the last warm-up depth map on.
struct Received {
    samples: Vec<(u64, u64)>,
    lost: u64,
    allocations: AllocationCounts,
}

fn subscribe(
    prefix: &str,
    camera: &str,
    stop: &AtomicBool,
    capacity: usize,
    warmup: u64,
) -> anyhow::Result<Received> {
    let client = Client::new(prefix)?;
    let mut depth = client.depth(camera)?;
    let mut cloud = client.cloud(camera)?;
    let mut samples = Vec::with_capacity(capacity);
    // Counted from the last warm-up depth map to the last depth map received, so the end of the
    // run (services going away, reconnection attempts) is not counted as per-frame work.
    let mut measured_from = None;
    let mut measured_to = None;
    while !stop.load(Ordering::Relaxed) {
        let Some(message) = depth.recv(RECEIVE_WAIT)? else {
            continue;
        };
        let received_ns = monotonic_ns();
        let header = *message.header();
        drop(message);
        if header.sequence + 1 >= warmup {
            measured_from.get_or_insert_with(thread_counts);
        }
        if samples.len() < samples.capacity() {
            samples.push((
                header.sequence,
                received_ns.saturating_sub(header.capture_timestamp_monotonic_ns),
            ));
        }
        // The cloud of the same frame follows at once; take it so its queue never overflows.
        while cloud.try_recv()?.is_some() {}
        if measured_from.is_some() {
            measured_to = Some(thread_counts());
        }
    }
    Ok(Received {
        samples,
        lost: depth.stats().lost,
        allocations: match (measured_from, measured_to) {
            (Some(from), Some(to)) => to.since(from),
            _ => AllocationCounts::default(),
        },
    })
}
