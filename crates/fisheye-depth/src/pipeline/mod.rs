//! The daemon's threads: per camera a capture loop (source -> loaned frame sample -> send) and an
//! inference worker (newest frame -> depth written into a loaned depth sample -> cloud written
//! into a loaned cloud sample -> send). Capture never waits for inference: the worker always
//! takes the newest frame and the skipped ones are counted. The exception is lock-step
//! ([`lock_step`]), for benchmarks and replays where every frame is wanted: there the capture
//! loop sends a frame only when the worker asks for one.

mod lock_step;
mod stats;
mod stereo;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use fisheye_depth_wire::{Calibration, FrameHeader, ScaleInfo, ScaleSource};

use crate::calibration::RigCamera;
use crate::capture::pacing::{sleep_unless_stopped, Paced};
use crate::capture::retry::{Backoff, RetrySettings};
use crate::capture::{FrameSource, Next};
use crate::cloud::Unprojector;
use crate::infer::DepthEstimator;
use crate::publish::{
    CalibrationPublisher, CloudPublisher, DepthPublisher, FramePublisher, StreamNode,
};

pub use crate::clock::{monotonic_ns, realtime_ns};
use crate::clock::{process_cpu_ns, realtime_of_monotonic};
use crate::stereo::StereoReport;
pub use lock_step::{lock_step, CaptureGate, WorkerGate};
pub use stats::{quantile_index, LatencyWindow, StageStats};
pub use stereo::{Paired, StereoStage};

/// How many frames a pipeline thread has got through (capture: frames sent; worker: depth maps
/// sent), shared with a supervisor that watches the pipeline move while it runs (systemd's
/// watchdog in `run`). Clones count together.
#[derive(Clone, Debug, Default)]
pub struct Progress(Arc<AtomicU64>);

impl Progress {
    pub fn tick(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }

    pub fn count(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// How often the stats line is logged.
pub const STATS_INTERVAL: Duration = Duration::from_secs(5);
/// How long the worker waits for a frame before checking whether to stop.
const WORKER_WAIT: Duration = Duration::from_millis(100);

/// Runtime threads for each of `workers` inference workers running side by side with a budget
/// of `threads` (`model.threads`): a share each (at least one), so together they do not
/// oversubscribe the cores. The same on every runtime since OpenVINO's own thread pinning is off
/// (`OpenvinoRunner`): pinned by its CPU plugin, two one-thread workers ran on the same core, so
/// it had been given the whole budget per worker (two cameras on 2 cores, the light int8
/// student: 27.7 depth maps per second per camera with two threads each, 40-47 with one each
/// unpinned; docs/PERFORMANCE.md).
pub fn threads_per_worker(threads: usize, workers: usize) -> usize {
    (threads / workers.max(1)).max(1)
}

/// The calibration message of a camera.
pub fn calibration_message(camera: &RigCamera) -> Calibration {
    let p = camera.model.params();
    let mut message = Calibration {
        width: p.width,
        height: p.height,
        fx_px: p.fx,
        fy_px: p.fy,
        cx_px: p.cx,
        cy_px: p.cy,
        k: p.k,
        theta_max_rad: camera.model.theta_max(),
        ..Calibration::default()
    };
    message.set_camera_name(&camera.name);
    if let Some(pose) = camera.body_from_camera {
        // Row-major 4x4.
        let m = glam::DMat4::from(pose).transpose().to_cols_array();
        message.body_from_camera = m;
    }
    message
}

/// What a capture loop did, returned when it ends.
#[derive(Clone, Debug, Default)]
pub struct CaptureReport {
    pub frames: u64,
    pub source_errors: u64,
    /// How long the source took to write each frame into its sample (the most recent ones).
    pub source: LatencyWindow,
}

/// Runs one camera's capture loop until `stop`, the end of the source, or `max_frames`.
pub struct CaptureLoop {
    pub camera: String,
    /// The source, paced (realtime or max, looped or not; a live camera is never held back).
    pub source: Paced<Box<dyn FrameSource>>,
    pub frames: FramePublisher,
    pub calibration: CalibrationPublisher,
    pub calibration_message: Calibration,
    pub max_frames: Option<u64>,
    /// The waits after a failure (`[capture]` retry); frames flowing again start it over.
    pub source_retry: RetrySettings,
    /// Lock-step with the worker: each frame is sent only when the worker asks for it (`None`:
    /// frames go out as the source and pacing give them).
    pub gate: Option<CaptureGate>,
    /// Counts the frames sent.
    pub progress: Progress,
}

/// What one capture step did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaptureStep {
    /// A frame was sent.
    Sent,
    /// Something failed (counted in the report); the next step comes after `retry_in`.
    Failed { retry_in: Duration },
    /// A live device is being reconnected; the source paces the tries itself.
    Reconnecting,
    /// The source has no more frames.
    Ended,
    /// Lock-step: the worker is gone, so no frame will be wanted again.
    Unwanted,
}

/// What the capture loop keeps between steps.
#[derive(Debug)]
pub struct CaptureState {
    pub report: CaptureReport,
    width: u32,
    height: u32,
    retry: Backoff,
}

impl CaptureLoop {
    pub fn run(mut self, stop: &AtomicBool) -> CaptureReport {
        let mut state = self.start();
        while !stop.load(Ordering::Relaxed) {
            if self.max_frames.is_some_and(|n| state.report.frames >= n) {
                break;
            }
            match self.step_until(&mut state, stop) {
                CaptureStep::Sent | CaptureStep::Reconnecting => {}
                CaptureStep::Failed { retry_in } => {
                    sleep_unless_stopped(retry_in, stop);
                }
                CaptureStep::Ended | CaptureStep::Unwanted => break,
            }
        }
        state.report
    }

    /// Publishes the calibration and returns the loop's state.
    pub fn start(&mut self) -> CaptureState {
        if let Err(error) = self.calibration.publish(&self.calibration_message) {
            tracing::error!(camera = %self.camera, error = %crate::errors::chain(&error), "cannot publish the calibration");
        }
        CaptureState {
            report: CaptureReport::default(),
            width: self.source.width(),
            height: self.source.height(),
            retry: Backoff::from(self.source_retry),
        }
    }

    /// Counts a failure and schedules the next try.
    fn failed(
        &self,
        state: &mut CaptureState,
        what: &str,
        error: &dyn std::error::Error,
    ) -> CaptureStep {
        state.report.source_errors += 1;
        let retry_in = state.retry.next_delay();
        tracing::warn!(
            camera = %self.camera,
            error = %crate::errors::chain(error),
            retry_in_ms = retry_in.as_millis() as u64,
            "{what}"
        );
        CaptureStep::Failed { retry_in }
    }

    /// One frame: loan a sample, let the source write the pixels straight into it, pace (and
    /// under lock-step wait until the worker asks), stamp the header, send.
    pub fn step(&mut self, state: &mut CaptureState) -> CaptureStep {
        self.step_until(state, &AtomicBool::new(false))
    }

    /// [`Self::step`], with a pacing wait cut short once `stop` is set.
    pub fn step_until(&mut self, state: &mut CaptureState, stop: &AtomicBool) -> CaptureStep {
        let mut loan = match self.frames.loan() {
            Ok(loan) => loan,
            Err(error) => return self.failed(state, "cannot loan a frame sample", &error),
        };
        // A frame not yet due is held inside (its wait looks at `stop` between slices; a stopped
        // wait still sends the frame, and the loop then ends); the wait is not the source's time.
        let source_started = Instant::now();
        let meta = match self
            .source
            .next_frame_unless_stopped(loan.payload_mut(), stop)
        {
            Ok(Next::Frame(meta)) => {
                let spent = source_started.elapsed();
                state
                    .report
                    .source
                    .push(spent.saturating_sub(self.source.last_wait()));
                meta
            }
            Ok(Next::EndOfStream) => {
                tracing::info!(camera = %self.camera, frames = state.report.frames, "source ended");
                return CaptureStep::Ended;
            }
            // A lost device: the source logged it and paces its reconnection tries.
            Err(error) if error.is_reconnecting() => return CaptureStep::Reconnecting,
            Err(error) => return self.failed(state, "source failed; retrying", &error),
        };
        let live = self.source.is_live();
        // The frame is ready; it is stamped when it goes, so the wait is not counted as latency.
        if self
            .gate
            .as_ref()
            .is_some_and(|gate| !gate.wait_until_wanted())
        {
            return CaptureStep::Unwanted;
        }
        // Both capture stamps name one instant: a live device's exposure (its driver's
        // CLOCK_MONOTONIC stamp, carried over to the realtime clock), else the moment the frame
        // is played (after pacing; under lock-step when the worker asks for it, so a frame
        // waiting unplayed is not counted as latency). The source's own time travels beside.
        let (monotonic, realtime) = if live {
            (meta.timestamp_ns, realtime_of_monotonic(meta.timestamp_ns))
        } else {
            (monotonic_ns(), realtime_ns())
        };
        *loan.header_mut() = FrameHeader {
            capture_timestamp_monotonic_ns: monotonic,
            capture_timestamp_realtime_ns: realtime,
            source_timestamp_ns: meta.timestamp_ns,
            exposure_us: meta.exposure_us.map_or(0, |e| e.round() as u32),
            gain: meta.gain.unwrap_or(f32::NAN),
            width: state.width,
            height: state.height,
            stride_bytes: state.width,
            ..FrameHeader::default()
        };
        if let Err(error) = loan.send() {
            return self.failed(state, "cannot send a frame", &error);
        }
        if let Some(gate) = &self.gate {
            gate.released();
        }
        // Late subscribers get the calibration from the history on the next connection update.
        if let Err(error) = self.calibration.deliver_history() {
            tracing::debug!(camera = %self.camera, error = %crate::errors::chain(&error), "calibration history not delivered");
        }
        state.report.frames += 1;
        self.progress.tick();
        state.retry.reset();
        CaptureStep::Sent
    }
}

/// What `InferenceWorker::process` made of a frame.
struct Processed {
    non_finite_outputs: usize,
    /// When the depth map was sent (`monotonic_ns`); its cloud follows.
    depth_sent_ns: u64,
}

/// Why one frame could not be turned into depth and a cloud; the worker goes on with the next.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error(transparent)]
    Publish(#[from] crate::publish::PublishError),
    #[error(transparent)]
    Infer(#[from] crate::infer::InferError),
    #[error(transparent)]
    Cloud(#[from] crate::cloud::CloudError),
}

/// What an inference worker did, returned when it ends.
#[derive(Clone, Debug, Default)]
pub struct WorkerReport {
    pub frames_in: u64,
    pub frames_out: u64,
    pub skipped: u64,
    pub errors: u64,
    /// Network outputs that were NaN or infinite, summed over the frames sent (their pixels
    /// went out invalid, NaN).
    pub non_finite_outputs: u64,
    /// Frames sent whose network output held a NaN or infinite value.
    pub frames_with_non_finite: u64,
    pub stages: StageStats,
    /// The stereo stage's counters (all 0 without a partner).
    pub stereo: StereoReport,
}

impl WorkerReport {
    /// Counts a frame's non-finite network outputs, warning at the 1st, 2nd, 4th, 8th, ...
    /// such frame (a model that emits NaN on every frame does not flood the log).
    fn count_non_finite(&mut self, camera: &str, outputs: usize) {
        if outputs == 0 {
            return;
        }
        self.non_finite_outputs += outputs as u64;
        self.frames_with_non_finite += 1;
        if self.frames_with_non_finite.is_power_of_two() {
            tracing::warn!(
                camera,
                outputs,
                frames_so_far = self.frames_with_non_finite,
                "the model's output holds NaN or infinite values; those pixels are sent invalid \
                 (is the model exported right?)"
            );
        }
    }
}

/// Runs one camera's inference worker.
pub struct InferenceWorker {
    pub camera: String,
    pub node: Arc<StreamNode>,
    pub estimator: DepthEstimator,
    pub depth: DepthPublisher,
    pub cloud: CloudPublisher,
    /// The camera's clouds at their decimation: `Unprojector::new(rays,
    /// estimator.settings().depth_kind, stride)`, the kind the depth maps hold.
    pub unprojector: Unprojector,
    /// Stop after this many depth maps (`None`: until `stop`).
    pub max_frames: Option<u64>,
    /// Lock-step with the capture loop: the worker asks for each frame and takes every frame in
    /// order (`None`: it takes the newest and counts the skipped ones).
    pub gate: Option<WorkerGate>,
    /// Counts the depth maps sent.
    pub progress: Progress,
    /// The metric scale from a stereo partner (`None`: depth up to the student's scale).
    pub stereo: Option<StereoStage>,
}

/// What one worker step did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorkerStep {
    /// A frame became depth and a cloud, both sent.
    Processed,
    /// No frame came within the wait.
    Idle,
    /// Receiving or processing failed (counted in the report).
    Failed,
}

impl InferenceWorker {
    /// Runs until `stop`, `max_frames` depth maps, or until `capture_done` is set and no frame
    /// is left.
    pub fn run(mut self, stop: &AtomicBool, capture_done: &AtomicBool) -> WorkerReport {
        let mut report = WorkerReport::default();
        let mut frames = match self.subscribe() {
            Ok(frames) => frames,
            Err(error) => {
                tracing::error!(camera = %self.camera, error = %crate::errors::chain(&error), "cannot subscribe to frames");
                report.errors += 1;
                return report;
            }
        };
        let mut last_stats = Instant::now();
        let mut window_start = (0u64, 0u64);
        let mut window_cpu_ns = process_cpu_ns();
        while !stop.load(Ordering::Relaxed) {
            if self.max_frames.is_some_and(|n| report.frames_out >= n) {
                break;
            }
            match self.step(&mut frames, WORKER_WAIT, &mut report) {
                WorkerStep::Idle if capture_done.load(Ordering::Acquire) => break,
                WorkerStep::Processed | WorkerStep::Idle => {}
                WorkerStep::Failed => std::thread::sleep(WORKER_WAIT),
            }
            if last_stats.elapsed() >= STATS_INTERVAL {
                let seconds = last_stats.elapsed().as_secs_f64();
                let cpu_ns = process_cpu_ns();
                // The whole process (every camera, the runtime's own threads): 100 = one core.
                let cpu_pct = cpu_ns.saturating_sub(window_cpu_ns) as f64 / 1e7 / seconds;
                window_cpu_ns = cpu_ns;
                let stats = frames.stats();
                let skipped = stats.skipped + stats.lost;
                let frames_seen = report.frames_in + skipped;
                let stereo = self.stereo.as_ref().map_or_else(String::new, |stage| {
                    let r = stage.report();
                    format!(
                        "paired {} unpaired {} accepted {} unscaled {} bad partner frames {}",
                        r.paired, r.unpaired, r.accepted, r.unscaled, r.bad_partner_frames
                    )
                });
                tracing::info!(
                    camera = %self.camera,
                    fps_in = format!("{:.1}", (frames_seen - window_start.0) as f64 / seconds),
                    fps_out = format!("{:.1}", (report.frames_out - window_start.1) as f64 / seconds),
                    skipped_total = skipped,
                    non_finite_total = report.non_finite_outputs,
                    process_cpu_pct = format!("{cpu_pct:.0}"),
                    stages = %report.stages.summary(),
                    stereo,
                    "stats"
                );
                window_start = (frames_seen, report.frames_out);
                last_stats = Instant::now();
            }
        }
        let stats = frames.stats();
        report.skipped = stats.skipped + stats.lost;
        if let Some(stage) = &self.stereo {
            report.stereo = stage.report();
        }
        if let Some(gate) = &self.gate {
            gate.close();
        }
        report
    }

    /// The worker's frame subscriber.
    pub fn subscribe(
        &self,
    ) -> Result<fisheye_depth_client::FrameSubscriber, fisheye_depth_client::ClientError> {
        self.node.frame_subscriber(&self.camera)
    }

    /// Waits up to `wait` for the newest frame (under lock-step: asks for the next one and takes
    /// it), turns it into depth and a cloud written straight into loaned samples, and sends them.
    pub fn step(
        &mut self,
        frames: &mut fisheye_depth_client::FrameSubscriber,
        wait: Duration,
        report: &mut WorkerReport,
    ) -> WorkerStep {
        let received = match &self.gate {
            Some(gate) => {
                gate.want_next();
                frames.recv(wait)
            }
            None => frames.recv_latest(wait),
        };
        let frame = match received {
            Ok(Some(frame)) => {
                if let Some(gate) = &self.gate {
                    gate.took();
                }
                frame
            }
            Ok(None) => return WorkerStep::Idle,
            Err(error) => {
                report.errors += 1;
                tracing::warn!(camera = %self.camera, error = %crate::errors::chain(&error), "frame receive failed");
                return WorkerStep::Failed;
            }
        };
        let inference_start_ns = monotonic_ns();
        let header = *frame.header();
        report.frames_in += 1;
        match self.process(
            &header,
            frame.data(),
            inference_start_ns,
            &mut report.stages,
        ) {
            Ok(processed) => {
                let cloud_sent_ns = monotonic_ns();
                report.count_non_finite(&self.camera, processed.non_finite_outputs);
                report.frames_out += 1;
                self.progress.tick();
                let capture_ns = header.capture_timestamp_monotonic_ns;
                report
                    .stages
                    .end_to_end
                    .push_ns(processed.depth_sent_ns.saturating_sub(capture_ns));
                report
                    .stages
                    .cloud_end_to_end
                    .push_ns(cloud_sent_ns.saturating_sub(capture_ns));
                report
                    .stages
                    .handoff
                    .push_ns(inference_start_ns.saturating_sub(capture_ns));
                WorkerStep::Processed
            }
            Err(error) => {
                report.errors += 1;
                tracing::warn!(camera = %self.camera, frame = header.sequence, error = %crate::errors::chain(&error), "frame dropped");
                WorkerStep::Failed
            }
        }
    }

    fn process(
        &mut self,
        frame_header: &FrameHeader,
        pixels: &[u8],
        inference_start_ns: u64,
        stages: &mut StageStats,
    ) -> Result<Processed, FrameError> {
        let pairing_started = Instant::now();
        let paired = self
            .stereo
            .as_mut()
            .and_then(|stage| stage.pair(frame_header));
        let pairing_time = pairing_started.elapsed();
        let mut depth = self.depth.loan()?;
        let (timings, stats) = self.estimator.estimate(pixels, depth.payload_mut())?;
        let scale_started = Instant::now();
        let scale = match &mut self.stereo {
            Some(stage) => stage.apply(frame_header, paired, pixels, depth.payload_mut()),
            None => ScaleInfo::default(),
        };
        let scale_time = scale_started.elapsed();
        let metric = scale.source() != Some(ScaleSource::None);
        let depth_kind = self.estimator.settings().depth_kind;
        debug_assert_eq!(
            self.unprojector.kind(),
            depth_kind,
            "the worker's Unprojector must take the estimator's depth kind"
        );
        let model_id = self.estimator.runner().model_id();
        // The depth map goes out before its cloud is made, so depth subscribers do not wait for
        // the cloud: the grid's depths are kept first (a quarter of the map at stride 2).
        let keep_started = Instant::now();
        self.unprojector.keep_grid(depth.payload())?;
        let keep_time = keep_started.elapsed();
        // Everything after the network up to the depth map's send: the depth map, its scale and
        // the grid kept for the cloud. The cloud's header adds the cloud's own time.
        let postprocess_ns =
            (timings.postprocess + pairing_time + scale_time + keep_time).as_nanos() as u64;
        // Depth and cloud headers share these fields by name.
        macro_rules! stamp {
            ($header:expr) => {{
                let h = $header;
                h.frame_sequence = frame_header.sequence;
                h.capture_timestamp_monotonic_ns = frame_header.capture_timestamp_monotonic_ns;
                h.capture_timestamp_realtime_ns = frame_header.capture_timestamp_realtime_ns;
                h.source_timestamp_ns = frame_header.source_timestamp_ns;
                h.exposure_us = frame_header.exposure_us;
                h.gain = frame_header.gain;
                h.depth_kind = depth_kind as u32;
                h.scale_units_per_m = if metric { 1.0 } else { 0.0 };
                h.scale = scale;
                h.set_model_id(model_id);
                h.capture_to_inference_start_ns =
                    inference_start_ns.saturating_sub(frame_header.capture_timestamp_monotonic_ns);
                h.inference_ns = timings.inference.as_nanos() as u64;
                h.postprocess_ns = postprocess_ns;
            }};
        }
        stamp!(depth.header_mut());
        depth.header_mut().non_finite_outputs =
            u32::try_from(stats.non_finite_outputs).unwrap_or(u32::MAX);
        let publish_started = Instant::now();
        depth.send()?;
        let depth_sent_ns = monotonic_ns();
        let depth_publish_time = publish_started.elapsed();
        let cloud_started = Instant::now();
        let mut cloud = self.cloud.loan()?;
        self.unprojector.run_kept(cloud.payload_mut())?;
        let unproject_time = cloud_started.elapsed();
        let cloud_time = keep_time + unproject_time;
        stamp!(cloud.header_mut());
        cloud.header_mut().postprocess_ns = postprocess_ns + unproject_time.as_nanos() as u64;
        let cloud_publish_started = Instant::now();
        cloud.send()?;
        stages.preprocess.push(timings.preprocess);
        stages.inference.push(timings.inference);
        stages.postprocess.push(timings.postprocess);
        if self.stereo.is_some() {
            stages.pairing.push(pairing_time);
            stages.scale.push(scale_time);
        }
        stages.cloud.push(cloud_time);
        stages
            .publish
            .push(depth_publish_time + cloud_publish_started.elapsed());
        Ok(Processed {
            non_finite_outputs: stats.non_finite_outputs,
            depth_sent_ns,
        })
    }
}
