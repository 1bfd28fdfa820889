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

//!
//! `setup` builds each camera's pipeline as the daemon does, `threads` holds what each thread
//! runs, `report` the typed report printed as the table and written as JSON.

mod report;
mod setup;
mod threads;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use fisheye_depth::allocations::{self, AllocationCounts};
use fisheye_depth::clock::process_cpu_ns;
use fisheye_depth::pipeline::threads_per_worker;
use fisheye_depth::publish::StreamNode;

use super::common::{load_config, warn_about_model, BackendFlag};
use super::source;
use report::{percentiles, Report, Setup, Totals};
use threads::{CameraRun, WorkerShared, MAX_SAMPLES};

/// How long the subscriber threads may take to connect before the cameras start anyway.
const SUBSCRIBERS_CONNECT_WITHIN: Duration = Duration::from_secs(10);
/// How long the subscribers may take to receive the last depth maps after the workers end;
/// what has not arrived by then counts as not delivered.
const LAST_DELIVERIES_WITHIN: Duration = Duration::from_secs(5);

/// Polls `done` every 5 ms until it holds or `within` has passed.
fn wait_until(within: Duration, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + within;
    while !done() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
}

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PacingArg {
    Max,
    Realtime,
}

impl PacingArg {
    fn name(self) -> &'static str {
        match self {
            Self::Max => "max",
            Self::Realtime => "realtime",
        }
    }
}

/// Peak resident set size (VmHWM of /proc/self/status), `None` where there is no procfs.
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|line| line.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

fn check_args(args: &BenchArgs) -> anyhow::Result<()> {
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
    if args.cloud_stride == Some(0) {
        bail!("--cloud-stride must be at least 1");
    }
    Ok(())
}

// One straight sequence: set up every camera, start its threads, wait, join, then report.
#[allow(clippy::too_many_lines)]
pub fn run(args: &BenchArgs) -> anyhow::Result<ExitCode> {
    check_args(args)?;
    let mut config = load_config(
        args.config.as_deref(),
        args.model.as_deref(),
        args.runtime.backend,
    )?;
    if let Some(stride) = args.cloud_stride {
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
    model_settings.threads = threads_per_worker(config.model.threads, cameras);
    let mut setup = Setup {
        cameras,
        subscribers: args.subscribers,
        warmup_frames: args.warmup,
        source: Vec::new(),
        pacing: args.pacing.name(),
        lock_step: true,
        preloaded_frames: 0,
        backend: "",
        model: String::new(),
        network_width: config.model.network_width,
        network_height: config.model.network_height,
        threads: config.model.threads,
        threads_per_worker: model_settings.threads,
        shared_memory_bytes: 0,
    };
    let stop = Arc::new(AtomicBool::new(false));
    // Set when warm-up is over: the threads count their own allocations from then on.
    let measuring = Arc::new(AtomicBool::new(false));
    let processed = Arc::new(AtomicU64::new(0));
    // Every worker and the main thread meet when warm-up is over.
    let warmed_up = Arc::new(Barrier::new(cameras + 1));
    let mut capture_threads = Vec::new();
    let mut worker_threads = Vec::new();
    let mut subscriber_threads = Vec::new();
    let tally = Arc::new(threads::SubscriberTally::default());
    // Every camera's streams exist before a stereo stage subscribes to its partner's frames.
    let mut pipelines = (0..cameras)
        .map(|index| setup::camera_pipeline(args, &config, &model_settings, &node, index))
        .collect::<anyhow::Result<Vec<_>>>()?;
    for (index, pipeline) in pipelines.iter_mut().enumerate() {
        pipeline.worker.stereo = super::common::stereo_stage(&node, &config, index)?;
    }
    for (index, pipeline) in pipelines.into_iter().enumerate() {
        setup.shared_memory_bytes += pipeline.shared_memory_bytes;
        setup.preloaded_frames = setup.preloaded_frames.max(pipeline.preloaded);
        setup.source.push(pipeline.source_name);
        setup.lock_step &= pipeline.lock_stepped;
        setup.model = pipeline.model_id;
        setup.backend = pipeline.backend;
        let name = pipeline.worker.camera.clone();
        // Subscribers first, so that they see every depth map.
        for subscriber in 0..args.subscribers {
            let (prefix, name, stop) = (
                settings.service_prefix.clone(),
                name.clone(),
                Arc::clone(&stop),
            );
            let capacity = usize::try_from(args.warmup + args.frames)
                .unwrap_or(usize::MAX)
                .saturating_add(16)
                .min(MAX_SAMPLES);
            let warmup = args.warmup;
            let tally = Arc::clone(&tally);
            subscriber_threads.push((
                index,
                std::thread::Builder::new()
                    .name(format!("bench-sub{subscriber}-{name}"))
                    .spawn(move || {
                        threads::subscribe(&prefix, &name, &stop, &tally, capacity, warmup)
                    })?,
            ));
        }
        wait_until(SUBSCRIBERS_CONNECT_WITHIN, || {
            tally.connected.load(Ordering::Relaxed) >= subscriber_threads.len()
                || subscriber_threads.iter().any(|(_, t)| t.is_finished())
        });
        let (stop_capture, measuring_capture, capture) =
            (Arc::clone(&stop), Arc::clone(&measuring), pipeline.capture);
        capture_threads.push(
            std::thread::Builder::new()
                .name(format!("bench-capture-{name}"))
                .spawn(move || threads::run_capture(capture, &stop_capture, &measuring_capture))?,
        );
        let (processed, warmed_up, stop_worker) = (
            Arc::clone(&processed),
            Arc::clone(&warmed_up),
            Arc::clone(&stop),
        );
        let (worker, frames, runtime) = (pipeline.worker, pipeline.frames, pipeline.runtime);
        let counts = (args.warmup, args.frames);
        worker_threads.push(
            std::thread::Builder::new()
                .name(format!("bench-infer-{name}"))
                .spawn(move || {
                    let shared = WorkerShared {
                        stop: &stop_worker,
                        processed: &processed,
                        warmed_up: &warmed_up,
                    };
                    threads::run_worker(worker, frames, &runtime, counts, &shared)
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
            cloud_end_to_end_ns: Vec::new(),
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
    let expected = total * args.subscribers as u64;
    wait_until(LAST_DELIVERIES_WITHIN, || {
        tally.delivered.load(Ordering::Relaxed) >= expected
            || subscriber_threads.iter().all(|(_, t)| t.is_finished())
    });
    stop.store(true, Ordering::Relaxed);
    let mut frames_captured = 0;
    for (run, thread) in runs.iter_mut().zip(capture_threads) {
        let (report, measured_frames, allocations) = thread
            .join()
            .map_err(|_| anyhow::anyhow!("a capture thread panicked"))?;
        run.source_ns = report.source.samples_ns().to_vec();
        frames_captured += measured_frames;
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
        for (sequence, end_to_end_ns) in received.cloud_samples {
            if sequence >= args.warmup {
                run.cloud_end_to_end_ns.push(end_to_end_ns);
            }
        }
    }
    if !gave_up.is_empty() {
        bail!("the bench gave up: {}", gave_up.join("; "));
    }
    // The bare runtime, with the pipeline's threads gone: the same runners, their inputs
    // still holding the last frame each.
    let bare = if args.reference {
        percentiles(threads::time_bare_runtime(
            &mut workers,
            args.warmup,
            args.frames,
        )?)
    } else {
        None
    };
    drop(workers);

    let totals = Totals {
        elapsed_s: elapsed.as_secs_f64(),
        cpu_ns,
        allocations: allocations_spent.allocations,
        allocations_outside_runtime: ours.allocations,
        large_allocations_outside_runtime: ours.large_allocations,
        frames_captured,
        peak_rss_bytes: peak_rss_bytes(),
        bare,
    };
    let report = Report::new(setup, &runs, &totals);
    report.print_table();
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report).context("cannot serialise the report")?;
        fisheye_depth::files::write_output(path, (text + "\n").as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
