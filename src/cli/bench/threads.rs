//! `bench`'s threads: each camera's capture loop, inference worker and subscribers, and the
//! bare runtime of `--reference`, each counting its own allocations from the end of warm-up.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Barrier;
use std::time::{Duration, Instant};

use anyhow::Context;
use fisheye_depth::allocations::{thread_counts, AllocationCounts};
use fisheye_depth::infer::RuntimeAllocations;
use fisheye_depth::pipeline::{
    monotonic_ns, CaptureLoop, CaptureReport, CaptureStep, InferenceWorker, WorkerReport,
    WorkerStep,
};
use fisheye_depth_client::{Client, FrameSubscriber};

/// How long a subscriber or worker waits per receive before checking whether the run is over.
const RECEIVE_WAIT: Duration = Duration::from_millis(100);
/// Waits of `RECEIVE_WAIT` a subscriber gives a depth map's cloud before it goes on without.
const CLOUD_WAITS: u32 = 5;

/// The most latency samples a thread reserves room for (8 or 16 bytes each); a longer run
/// keeps the first ones.
pub const MAX_SAMPLES: usize = 1 << 20;

/// A worker whose frames fail this many times in a row (a model that fails on every frame)
/// gives up and the bench ends with an error, instead of waiting for ever for frames that
/// never succeed.
const MAX_FAILURES_IN_A_ROW: u32 = 20;

/// What one camera's threads measured.
pub struct CameraRun {
    pub camera: String,
    pub worker: WorkerReport,
    /// From the end of warm-up to this camera's last measured depth map.
    pub elapsed: Duration,
    pub source_ns: Vec<u64>,
    pub end_to_end_ns: Vec<u64>,
    /// Capture -> the cloud of the same frame received.
    pub cloud_end_to_end_ns: Vec<u64>,
    pub delivered: u64,
    pub subscriber_lost: u64,
}

impl CameraRun {
    /// The samples of one of the report's stages (`report::STAGES`), in ns.
    pub fn stage_samples(&self, stage: &str) -> Vec<u64> {
        let stages = &self.worker.stages;
        let window = match stage {
            "source" => return self.source_ns.clone(),
            "end_to_end" => return self.end_to_end_ns.clone(),
            "cloud_end_to_end" => return self.cloud_end_to_end_ns.clone(),
            "handoff" => &stages.handoff,
            "preprocess" => &stages.preprocess,
            "inference" => &stages.inference,
            "postprocess" => &stages.postprocess,
            "pairing" => &stages.pairing,
            "scale" => &stages.scale,
            "cloud" => &stages.cloud,
            "publish" => &stages.publish,
            _ => return Vec::new(),
        };
        window.samples_ns().to_vec()
    }
}

/// What one camera's worker thread returns: the worker itself (its runner is timed bare
/// afterwards), its report, our allocations and how long its measured depth maps took.
pub struct WorkerRun {
    pub worker: InferenceWorker,
    pub report: WorkerReport,
    pub allocations: AllocationCounts,
    pub elapsed: Duration,
    /// Why the worker gave up before its frames were done (the model failed
    /// [`MAX_FAILURES_IN_A_ROW`] frames in a row), if it did.
    pub gave_up: Option<String>,
}

/// Steps `worker` until `wanted` frames were processed, `stop` is set, or
/// [`MAX_FAILURES_IN_A_ROW`] steps in a row failed (then `Err` with a reason, and `stop` is set
/// so that every other thread ends too). `processed` counts each success.
fn step_until_done(
    worker: &mut InferenceWorker,
    frames: &mut FrameSubscriber,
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

/// What a worker thread shares with the main thread.
pub struct WorkerShared<'a> {
    pub stop: &'a AtomicBool,
    /// Measured depth maps of every camera, for the progress bar.
    pub processed: &'a AtomicU64,
    /// Every worker and the main thread meet here when warm-up is over.
    pub warmed_up: &'a Barrier,
}

/// One camera's worker thread: `warmup` depth maps, the barrier, then `measured` ones timed
/// and their allocations counted (the runtime's own, `runtime`, taken out).
pub fn run_worker(
    mut worker: InferenceWorker,
    mut frames: FrameSubscriber,
    runtime: &RuntimeAllocations,
    (warmup, measured): (u64, u64),
    shared: &WorkerShared<'_>,
) -> WorkerRun {
    let mut report = WorkerReport::default();
    let warm = step_until_done(
        &mut worker,
        &mut frames,
        &mut report,
        warmup,
        shared.stop,
        || {},
    );
    report = WorkerReport::default();
    // Every worker meets the main thread here, failed or not.
    shared.warmed_up.wait();
    if worker.gate.is_none() {
        // At real-time pacing the source went on while this worker waited for the others: the
        // frames sent meanwhile are dropped here, before the window, so `skipped` counts only
        // frames the worker was too slow for while measured.
        let _ = frames.recv_latest(Duration::ZERO);
    }
    let skipped_before = frames.stats().skipped + frames.stats().lost;
    let started = Instant::now();
    let (start, runtime_start) = (thread_counts(), runtime.counts());
    let gave_up = warm
        .and_then(|()| {
            step_until_done(
                &mut worker,
                &mut frames,
                &mut report,
                measured,
                shared.stop,
                || {
                    shared.processed.fetch_add(1, Ordering::Relaxed);
                },
            )
        })
        .err();
    let elapsed = started.elapsed();
    // The runner's allocations on this thread are the runtime's, not ours.
    let ours = thread_counts()
        .since(start)
        .since(runtime.counts().since(runtime_start));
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
}

/// The capture loop, stepped here so that its thread's allocations are counted from the end of
/// warm-up; returns its report, the frames captured while measuring and their allocations.
pub fn run_capture(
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
            CaptureStep::Sent | CaptureStep::Reconnecting => {}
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

/// What a subscriber thread received: (depth sequence, capture -> receive ns) per depth map,
/// and its allocations from the last warm-up depth map on.
pub struct Received {
    pub samples: Vec<(u64, u64)>,
    /// (depth sequence, capture -> receive ns) of the cloud of the same frame.
    pub cloud_samples: Vec<(u64, u64)>,
    pub lost: u64,
    pub allocations: AllocationCounts,
}

/// What the subscriber threads tell the main thread while they run: how many are connected
/// (the cameras start once all are, so none misses the first measured depth map) and how many
/// measured depth maps they received in all (the run ends once all arrived, or a deadline).
#[derive(Default)]
pub struct SubscriberTally {
    pub connected: AtomicUsize,
    pub delivered: AtomicU64,
}

/// A subscriber of `camera`'s depth and cloud streams until `stop`.
pub fn subscribe(
    prefix: &str,
    camera: &str,
    stop: &AtomicBool,
    tally: &SubscriberTally,
    capacity: usize,
    warmup: u64,
) -> anyhow::Result<Received> {
    let client = Client::new(prefix)?;
    let mut depth = client.depth(camera)?;
    let mut cloud = client.cloud(camera)?;
    tally.connected.fetch_add(1, Ordering::Relaxed);
    let mut samples = Vec::with_capacity(capacity);
    let mut cloud_samples = Vec::with_capacity(capacity);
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
        if header.sequence >= warmup {
            tally.delivered.fetch_add(1, Ordering::Relaxed);
        }
        if samples.len() < samples.capacity() {
            samples.push((
                header.sequence,
                received_ns.saturating_sub(header.capture_timestamp_monotonic_ns),
            ));
        }
        // The cloud of the same frame follows the depth map: wait for it (and take any older
        // one, so its queue never overflows) and time it too.
        let mut waited = 0;
        while waited < CLOUD_WAITS && !stop.load(Ordering::Relaxed) {
            let Some(message) = cloud.recv(RECEIVE_WAIT)? else {
                waited += 1;
                continue;
            };
            let cloud_header = *message.header();
            drop(message);
            if cloud_header.frame_sequence >= header.frame_sequence {
                if cloud_samples.len() < cloud_samples.capacity() {
                    cloud_samples.push((
                        header.sequence,
                        monotonic_ns().saturating_sub(cloud_header.capture_timestamp_monotonic_ns),
                    ));
                }
                break;
            }
        }
        if measured_from.is_some() {
            measured_to = Some(thread_counts());
        }
    }
    Ok(Received {
        samples,
        cloud_samples,
        lost: depth.stats().lost,
        allocations: match (measured_from, measured_to) {
            (Some(from), Some(to)) => to.since(from),
            _ => AllocationCounts::default(),
        },
    })
}

/// Times each worker's runner bare: `warmup` runs, then `frames` timed runs, the cameras side
/// by side (as their workers ran) from a common start. Returns every run's time in ns.
pub fn time_bare_runtime(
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

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use fisheye_depth::camera::RayTable;
    use fisheye_depth::capture::memory::MemoryLoop;
    use fisheye_depth::capture::pacing::{Paced, Pacing, PacingSpeed};
    use fisheye_depth::capture::retry::RetrySettings;
    use fisheye_depth::capture::synthetic::SyntheticSource;
    use fisheye_depth::cloud::Unprojector;
    use fisheye_depth::config::Config;
    use fisheye_depth::infer::{DepthEstimator, DepthRunner, InferError, InputChannels};
    use fisheye_depth::pipeline::{calibration_message, Progress};
    use fisheye_depth::publish::{CameraStreamSpec, StreamNode, StreamSettings};
    use fisheye_depth::synth::SynthSettings;
    use fisheye_depth_client::wire::DepthKind;

    use super::*;

    /// A runner whose every run fails, as a broken model or runtime would.
    struct FailingRunner {
        input: Vec<f32>,
    }

    impl DepthRunner for FailingRunner {
        fn backend(&self) -> &'static str {
            "failing"
        }

        fn model_id(&self) -> &'static str {
            "failing.onnx"
        }

        fn channels(&self) -> InputChannels {
            InputChannels::Gray3
        }

        fn input_mut(&mut self) -> &mut [f32] {
            &mut self.input
        }

        fn run(&mut self) -> Result<&[f32], InferError> {
            Err(InferError::Runtime {
                backend: "failing",
                message: "this model fails on every frame".into(),
            })
        }

        fn last_output(&self) -> &[f32] {
            &[]
        }
    }

    /// A model that fails on every frame makes the worker give up after
    /// `MAX_FAILURES_IN_A_ROW` frames, with the reason, and stop every other thread, instead
    /// of waiting for ever for frames that never succeed.
    #[test]
    fn a_worker_whose_model_fails_on_every_frame_gives_up_and_stops_the_bench() {
        let prefix = format!("fisheye-depth-test-bench-gives-up-{}", std::process::id());
        let node = Arc::new(StreamNode::new(StreamSettings::with_prefix(&prefix)).expect("node"));
        let config = Config::synthetic_default();
        let camera = &config.cameras[0];
        let spec = CameraStreamSpec {
            camera: camera.name.clone(),
            width: camera.model.width(),
            height: camera.model.height(),
            depth_kind: DepthKind::Z,
            cloud_stride: 4,
        };
        let mut settings = config.model.clone();
        (settings.network_width, settings.network_height) = (64, 40);
        let rays = RayTable::new(&camera.model);
        let runner = FailingRunner {
            input: vec![0.0; 3 * 64 * 40],
        };
        let estimator =
            DepthEstimator::with_runner(&camera.model, &rays, &settings, Box::new(runner))
                .expect("estimator");
        let depth = node.depth_publishers(&spec).expect("depth services");
        let unprojector =
            Unprojector::new(&rays, estimator.settings().depth_kind, 4).expect("stride");
        let mut worker = InferenceWorker {
            camera: camera.name.clone(),
            node: Arc::clone(&node),
            estimator,
            unprojector,
            depth: depth.depth,
            cloud: depth.cloud,
            max_frames: None,
            gate: None,
            progress: Progress::default(),
            stereo: None,
        };
        let mut frames = worker.subscribe().expect("frame subscriber");
        let synthetic = SyntheticSource::new(&camera.model, SynthSettings::default(), None);
        let mut preloaded = MemoryLoop::new(Box::new(synthetic), 2);
        preloaded.fill().expect("preload");
        let capture_publishers = node.capture_publishers(&spec).expect("capture services");
        let capture = CaptureLoop {
            camera: camera.name.clone(),
            source: Paced::new(
                Box::new(preloaded),
                Pacing::new(PacingSpeed::Realtime, true),
            ),
            frames: capture_publishers.frame,
            calibration: capture_publishers.calibration,
            calibration_message: calibration_message(camera),
            max_frames: None,
            source_retry: RetrySettings::default(),
            gate: None,
            progress: Progress::default(),
        };
        let stop = AtomicBool::new(false);
        let measuring = AtomicBool::new(false);
        let mut report = WorkerReport::default();
        let result = std::thread::scope(|scope| {
            scope.spawn(|| run_capture(capture, &stop, &measuring));
            step_until_done(&mut worker, &mut frames, &mut report, 1_000, &stop, || {})
        });
        let reason = result.expect_err("the worker gives up");
        assert!(
            reason.contains(&format!("{MAX_FAILURES_IN_A_ROW} frames in a row failed")),
            "{reason}"
        );
        assert!(
            stop.load(Ordering::Relaxed),
            "every other thread is told to stop"
        );
        assert_eq!(report.errors, u64::from(MAX_FAILURES_IN_A_ROW));
    }
}
