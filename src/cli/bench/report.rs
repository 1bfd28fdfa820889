//! `bench`'s report: one typed value, written as JSON (`--json`) and printed as the table from
//! the same fields.

use serde::{Serialize, Serializer};

use fisheye_depth::pipeline::quantile_index;

use super::threads::CameraRun;

/// The stages of the report, in pipeline order.
pub const STAGES: [&str; 11] = [
    "source",
    "handoff",
    "preprocess",
    "inference",
    "postprocess",
    "pairing",
    "scale",
    "cloud",
    "publish",
    "end_to_end",
    "cloud_end_to_end",
];

/// Percentiles of one stage in milliseconds.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Percentiles {
    pub p50_ms: f64,
    pub p95_ms: f64,
    pub p99_ms: f64,
    pub samples: usize,
}

/// The percentiles of `samples_ns`; `None` without samples.
pub fn percentiles(mut samples_ns: Vec<u64>) -> Option<Percentiles> {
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

/// One camera's line of the report.
#[derive(Debug, Serialize)]
pub struct CameraSummary {
    pub camera: String,
    pub frames: u64,
    pub fps: f64,
    pub inference_p50_ms: Option<f64>,
    pub end_to_end_p50_ms: Option<f64>,
    pub frames_skipped: u64,
    pub non_finite_outputs: u64,
    pub deliveries_received: u64,
}

impl CameraSummary {
    pub fn of(run: &CameraRun) -> Self {
        let p50 = |stage| percentiles(run.stage_samples(stage)).map(|p| p.p50_ms);
        Self {
            camera: run.camera.clone(),
            frames: run.worker.frames_out,
            fps: run.worker.frames_out as f64 / run.elapsed.as_secs_f64().max(f64::MIN_POSITIVE),
            inference_p50_ms: p50("inference"),
            end_to_end_p50_ms: p50("end_to_end"),
            frames_skipped: run.worker.skipped,
            non_finite_outputs: run.worker.non_finite_outputs,
            deliveries_received: run.delivered,
        }
    }
}

/// The end-to-end p50 (capture -> depth map received) less the inference p50, and the p50s of
/// the stages around the model; the same for the cloud, which is made after the depth map is
/// sent.
#[derive(Debug, Serialize)]
pub struct OutsideModel {
    pub ms: f64,
    pub share_of_end_to_end: f64,
    pub stage_sum_ms: f64,
    /// Capture -> cloud received, p50 less the inference p50 (0 without clouds received).
    pub cloud_ms: f64,
    pub cloud_share_of_end_to_end: f64,
}

/// The service's p50s over the bare runtime's.
#[derive(Debug, Serialize)]
pub struct ServiceOverBare {
    pub end_to_end: f64,
    pub inference: f64,
    pub frame_time: f64,
}

/// The bare runtime (`--reference`).
#[derive(Debug, Serialize)]
pub struct Reference {
    pub p50_ms: f64,
    pub p95_ms: f64,
    pub p99_ms: f64,
    pub samples: usize,
    pub service_over_bare: ServiceOverBare,
}

/// What was run, known before the run starts.
#[derive(Debug, Serialize)]
pub struct Setup {
    pub cameras: usize,
    pub subscribers: usize,
    pub warmup_frames: u64,
    pub source: Vec<String>,
    pub pacing: &'static str,
    pub lock_step: bool,
    pub preloaded_frames: usize,
    pub backend: &'static str,
    pub model: String,
    pub network_width: u32,
    pub network_height: u32,
    pub threads: usize,
    pub threads_per_worker: usize,
    pub shared_memory_bytes: usize,
}

/// Everything `bench` measured (the field names are the JSON keys, docs/PERFORMANCE.md; the
/// setup's fields sit beside the measurements in one object).
#[derive(Debug, Serialize)]
pub struct Report {
    #[serde(flatten)]
    pub setup: Setup,
    pub frames: u64,
    pub elapsed_s: f64,
    pub fps: f64,
    pub per_camera: Vec<CameraSummary>,
    pub cpu_ms_per_frame: f64,
    pub peak_rss_bytes: Option<u64>,
    pub allocs_per_frame: f64,
    pub allocs_per_frame_outside_runtime: f64,
    pub large_allocs_per_frame_outside_runtime: f64,
    pub frames_captured: u64,
    pub frames_skipped: u64,
    pub non_finite_outputs: u64,
    pub frames_with_non_finite: u64,
    pub deliveries_expected: u64,
    pub deliveries_received: u64,
    pub subscriber_lost: u64,
    pub outside_model: OutsideModel,
    pub reference: Option<Reference>,
    /// In pipeline order; a JSON object keyed by stage.
    #[serde(serialize_with = "stage_map")]
    pub stages: Vec<(&'static str, Percentiles)>,
}

fn stage_map<S: Serializer>(
    stages: &[(&'static str, Percentiles)],
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serializer.collect_map(stages.iter().map(|(stage, p)| (*stage, p)))
}

/// What a run measured beside the cameras' own runs.
pub struct Totals {
    pub elapsed_s: f64,
    pub cpu_ns: u64,
    /// Heap allocations of the whole process while measuring.
    pub allocations: u64,
    /// Of those, the allocations of our own threads (not the runtime's) and the frame-sized ones.
    pub allocations_outside_runtime: u64,
    pub large_allocations_outside_runtime: u64,
    pub frames_captured: u64,
    pub peak_rss_bytes: Option<u64>,
    /// The bare runtime's per-run times (`--reference`).
    pub bare: Option<Percentiles>,
}

/// The p50 of `stage` in ms, 0 where it was not measured.
fn stage_p50(stages: &[(&'static str, Percentiles)], stage: &str) -> f64 {
    stages
        .iter()
        .find(|(name, _)| *name == stage)
        .map_or(0.0, |(_, p)| p.p50_ms)
}

impl Report {
    /// The report of a run: the stage percentiles over every camera's samples, the totals and
    /// rates, the time outside the model and service/bare.
    pub fn new(setup: Setup, runs: &[CameraRun], totals: &Totals) -> Self {
        let stages: Vec<_> = STAGES
            .iter()
            .filter_map(|&stage| {
                let samples = runs
                    .iter()
                    .flat_map(|run| run.stage_samples(stage))
                    .collect();
                percentiles(samples).map(|p| (stage, p))
            })
            .collect();
        let frames: u64 = runs.iter().map(|r| r.worker.frames_out).sum();
        let per_frame = |count: u64| count as f64 / frames.max(1) as f64;
        let fps = frames as f64 / totals.elapsed_s / setup.cameras as f64;
        let (end_to_end_ms, inference_ms) = (
            stage_p50(&stages, "end_to_end"),
            stage_p50(&stages, "inference"),
        );
        let outside_ms = (end_to_end_ms - inference_ms).max(0.0);
        let cloud_end_to_end_ms = stage_p50(&stages, "cloud_end_to_end");
        let cloud_outside_ms = (cloud_end_to_end_ms - inference_ms).max(0.0);
        let outside_model = OutsideModel {
            ms: outside_ms,
            share_of_end_to_end: outside_ms / end_to_end_ms.max(f64::MIN_POSITIVE),
            cloud_ms: cloud_outside_ms,
            cloud_share_of_end_to_end: cloud_outside_ms
                / cloud_end_to_end_ms.max(f64::MIN_POSITIVE),
            stage_sum_ms: [
                "handoff",
                "preprocess",
                "postprocess",
                "scale",
                "cloud",
                "publish",
            ]
            .iter()
            .map(|stage| stage_p50(&stages, stage))
            .sum(),
        };
        let frame_ms = 1e3 / fps.max(f64::MIN_POSITIVE);
        let reference = totals.bare.map(|bare| Reference {
            p50_ms: bare.p50_ms,
            p95_ms: bare.p95_ms,
            p99_ms: bare.p99_ms,
            samples: bare.samples,
            service_over_bare: ServiceOverBare {
                end_to_end: end_to_end_ms / bare.p50_ms,
                inference: inference_ms / bare.p50_ms,
                frame_time: frame_ms / bare.p50_ms,
            },
        });
        Self {
            frames,
            elapsed_s: totals.elapsed_s,
            fps,
            per_camera: runs.iter().map(CameraSummary::of).collect(),
            cpu_ms_per_frame: totals.cpu_ns as f64 / 1e6 / frames.max(1) as f64,
            peak_rss_bytes: totals.peak_rss_bytes,
            allocs_per_frame: per_frame(totals.allocations),
            allocs_per_frame_outside_runtime: per_frame(totals.allocations_outside_runtime),
            large_allocs_per_frame_outside_runtime: per_frame(
                totals.large_allocations_outside_runtime,
            ),
            frames_captured: totals.frames_captured,
            frames_skipped: runs.iter().map(|r| r.worker.skipped).sum(),
            non_finite_outputs: runs.iter().map(|r| r.worker.non_finite_outputs).sum(),
            frames_with_non_finite: runs.iter().map(|r| r.worker.frames_with_non_finite).sum(),
            deliveries_expected: frames * setup.subscribers as u64,
            deliveries_received: runs.iter().map(|r| r.delivered).sum(),
            subscriber_lost: runs.iter().map(|r| r.subscriber_lost).sum(),
            outside_model,
            reference,
            stages,
            setup,
        }
    }

    /// The human-readable table.
    pub fn print_table(&self) {
        println!(
            "{} x {} depth maps ({} camera(s), {} subscriber(s)) on {} ({}), {:.2} fps per camera",
            self.frames,
            self.setup.model,
            self.setup.cameras,
            self.setup.subscribers,
            self.setup.backend,
            self.setup.source.join(", "),
            self.fps,
        );
        println!(
            "{:<16} {:>10} {:>10} {:>10}",
            "stage", "p50 ms", "p95 ms", "p99 ms"
        );
        for (stage, p) in &self.stages {
            println!(
                "{stage:<16} {:>10.3} {:>10.3} {:>10.3}",
                p.p50_ms, p.p95_ms, p.p99_ms
            );
        }
        let mib = |bytes: f64| format!("{:.1} MiB", bytes / f64::from(1u32 << 20));
        println!(
            "cpu {:.1} ms/frame, peak RSS {}, shared memory {}, allocations/frame {:.1} ({:.2} outside the runtime, {:.2} frame-sized)",
            self.cpu_ms_per_frame,
            self.peak_rss_bytes.map_or_else(|| "?".to_owned(), |b| mib(b as f64)),
            mib(self.setup.shared_memory_bytes as f64),
            self.allocs_per_frame,
            self.allocs_per_frame_outside_runtime,
            self.large_allocs_per_frame_outside_runtime,
        );
        println!(
            "non-finite model outputs {} (in {} frames)",
            self.non_finite_outputs, self.frames_with_non_finite
        );
        println!(
            "frames skipped by the worker {} ({}), deliveries {}/{}",
            self.frames_skipped,
            if self.setup.lock_step {
                "lock-step: every frame is wanted"
            } else {
                "latest frame wins"
            },
            self.deliveries_received,
            self.deliveries_expected
        );
        if self.per_camera.len() > 1 {
            for camera in &self.per_camera {
                println!(
                    "camera {:<8} {:>8.3} fps, inference p50 {:.3} ms, end to end p50 {:.3} ms, skipped {}",
                    camera.camera,
                    camera.fps,
                    camera.inference_p50_ms.unwrap_or(f64::NAN),
                    camera.end_to_end_p50_ms.unwrap_or(f64::NAN),
                    camera.frames_skipped,
                );
            }
        }
        println!(
            "outside the model: {:.3} ms of the end-to-end p50 ({:.2} %; stages around it sum to {:.3} ms); the cloud: {:.3} ms ({:.2} %)",
            self.outside_model.ms,
            100.0 * self.outside_model.share_of_end_to_end,
            self.outside_model.stage_sum_ms,
            self.outside_model.cloud_ms,
            100.0 * self.outside_model.cloud_share_of_end_to_end,
        );
        if let Some(reference) = &self.reference {
            let ratio = &reference.service_over_bare;
            println!(
                "bare runtime p50 {:.3} ms (p95 {:.3}, {} runs); service/bare: end to end {:.3}x, inference {:.3}x, frame time {:.3}x",
                reference.p50_ms,
                reference.p95_ms,
                reference.samples,
                ratio.end_to_end,
                ratio.inference,
                ratio.frame_time,
            );
        }
    }
}
