//! The per-frame path allocates nothing in steady state: capture -> frame service -> receive, and
//! receive -> depth and cloud written into loaned samples -> send -> receive. Its own test binary,
//! because it installs a counting global allocator.
//!
//! Counts are per thread, so the test harness's other threads do not disturb them; the publisher
//! and the subscribers run on the test's thread, stepped one frame at a time.

use std::sync::Arc;
use std::time::Duration;

use fisheye_depth::allocations::{thread_counts, AllocationCounts, CountingAllocator};
use fisheye_depth::camera::RayTable;
use fisheye_depth::capture::memory::MemoryLoop;
use fisheye_depth::capture::pacing::{Paced, Pacing, PacingSpeed};
use fisheye_depth::capture::retry::RetrySettings;
use fisheye_depth::capture::synthetic::SyntheticSource;
use fisheye_depth::capture::FrameSource;
use fisheye_depth::cloud::Unprojector;
use fisheye_depth::config::Config;
use fisheye_depth::infer::{AllocationCountedRunner, DepthEstimator, TractRunner};
use fisheye_depth::pipeline::{
    calibration_message, lock_step, CaptureGate, CaptureLoop, CaptureStep, InferenceWorker,
    Progress, WorkerReport, WorkerStep,
};
use fisheye_depth::publish::{CameraStreamSpec, StreamNode, StreamSettings};
use fisheye_depth::synth::{Condition, SynthSettings};
use fisheye_depth_client::wire::DepthKind;
use fisheye_depth_client::Client;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

// iceoryx2 grows an internal list once, around the 25th loan; steady state starts after it.
const WARM_UP_FRAMES: usize = 30;
const MEASURED_FRAMES: usize = 30;
const WAIT: Duration = Duration::from_secs(10);
/// iceoryx2 0.10 allocates one small shared-state handle (an `Arc` of about 100 bytes,
/// `ChunkMutSharedState::new`) per loaned sample; the sample's memory itself is the shared
/// segment. Nothing else on the path may allocate.
const ICEORYX2_ALLOCATIONS_PER_LOAN: u64 = 1;

fn unique_prefix(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("fisheye-depth-test-{test}-{}-{nanos}", std::process::id())
}

fn synthetic_source() -> Box<dyn FrameSource> {
    let config = Config::synthetic_default();
    let settings = SynthSettings {
        seed: 1,
        room: 1,
        condition: Condition::Normal,
        supersample: false,
        ..SynthSettings::default()
    };
    Box::new(SyntheticSource::new(
        &config.cameras[0].model,
        settings,
        None,
    ))
}

fn capture_loop(
    node: &StreamNode,
    spec: &CameraStreamSpec,
    source: Box<dyn FrameSource>,
    gate: Option<CaptureGate>,
) -> CaptureLoop {
    let config = Config::synthetic_default();
    let camera = &config.cameras[0];
    let publishers = node.capture_publishers(spec).expect("capture services");
    CaptureLoop {
        camera: camera.name.clone(),
        source: Paced::new(source, Pacing::new(PacingSpeed::Max, false)),
        frames: publishers.frame,
        calibration: publishers.calibration,
        calibration_message: calibration_message(camera),
        max_frames: None,
        source_retry: RetrySettings::default(),
        gate,
        progress: Progress::default(),
    }
}

fn spec() -> CameraStreamSpec {
    CameraStreamSpec {
        camera: "cam0".into(),
        width: 640,
        height: 400,
        depth_kind: DepthKind::Z,
        cloud_stride: 1,
    }
}

#[test]
fn capture_publish_receive_makes_no_frame_sized_allocation() {
    let prefix = unique_prefix("alloc-frames");
    let node = StreamNode::new(StreamSettings::with_prefix(&prefix)).expect("node");
    let spec = spec();
    let mut capture = capture_loop(&node, &spec, synthetic_source(), None);
    let client = Client::new(&prefix).expect("client");
    let mut frames = client.frames("cam0").expect("frame subscriber");
    let mut state = capture.start();
    let mut received = Vec::with_capacity(WARM_UP_FRAMES + MEASURED_FRAMES);
    let mut measured = AllocationCounts::default();
    for index in 0..WARM_UP_FRAMES + MEASURED_FRAMES {
        let before = thread_counts();
        assert_eq!(capture.step(&mut state), CaptureStep::Sent);
        let message = frames.recv(WAIT).expect("receive").expect("a frame");
        received.push(message.header().sequence);
        assert_eq!(message.data().len(), 640 * 400);
        drop(message);
        if index >= WARM_UP_FRAMES {
            let spent = thread_counts().since(before);
            measured.allocations += spent.allocations;
            measured.large_allocations += spent.large_allocations;
        }
    }
    assert_eq!(
        received,
        (0..(WARM_UP_FRAMES + MEASURED_FRAMES) as u64).collect::<Vec<_>>()
    );
    assert_eq!(
        measured.large_allocations, 0,
        "frame-sized allocations on the capture path"
    );
    assert!(
        measured.allocations <= ICEORYX2_ALLOCATIONS_PER_LOAN * MEASURED_FRAMES as u64,
        "{} allocations on the capture path over {MEASURED_FRAMES} frames",
        measured.allocations
    );
}

#[test]
fn depth_and_cloud_path_makes_no_frame_sized_allocation_outside_the_runtime() {
    depth_and_cloud_path("alloc-depth", synthetic_source(), false);
}

/// As `bench` runs it: frames replayed from memory, the source in lock-step with the worker.
#[test]
fn lock_stepped_replay_from_memory_makes_no_frame_sized_allocation_outside_the_runtime() {
    let mut preloaded = MemoryLoop::new(synthetic_source(), 4);
    assert_eq!(preloaded.fill().expect("preload"), 4);
    depth_and_cloud_path("alloc-lock-step", Box::new(preloaded), true);
}

fn depth_and_cloud_path(test: &str, source: Box<dyn FrameSource>, lock_stepped: bool) {
    let prefix = unique_prefix(test);
    let node = Arc::new(StreamNode::new(StreamSettings::with_prefix(&prefix)).expect("node"));
    let spec = spec();
    let (capture_gate, worker_gate) = if lock_stepped {
        let (capture, worker) = lock_step();
        (Some(capture), Some(worker))
    } else {
        (None, None)
    };
    let mut capture = capture_loop(&node, &spec, source, capture_gate);
    let config = Config::synthetic_default();
    let camera = &config.cameras[0];
    let rays = RayTable::new(&camera.model);
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/models/tiny-student.onnx");
    let mut settings = config.model.clone();
    settings.path.clone_from(&model);
    // The tiny student runs at the paper's 640x384, the size the runner below is loaded at.
    (settings.network_width, settings.network_height) = (640, 384);
    settings.threads = 1;
    // tract allocates its intermediate tensors on every run: counted apart.
    let runner = TractRunner::load(&model, 640, 384, None, 1).expect("tiny model");
    let (runner, inside_runtime) = AllocationCountedRunner::new(Box::new(runner));
    let estimator = DepthEstimator::with_runner(&camera.model, &rays, &settings, Box::new(runner))
        .expect("estimator");
    let publishers = node.depth_publishers(&spec).expect("depth services");
    let unprojector = Unprojector::new(&rays, estimator.settings().depth_kind, 1).expect("stride");
    let mut worker = InferenceWorker {
        camera: "cam0".into(),
        node: Arc::clone(&node),
        estimator,
        unprojector,
        depth: publishers.depth,
        cloud: publishers.cloud,
        max_frames: None,
        gate: worker_gate,
        progress: Progress::default(),
        stereo: None,
    };
    let mut frames = worker.subscribe().expect("frame subscriber");
    let client = Client::new(&prefix).expect("client");
    let mut depth = client.depth("cam0").expect("depth subscriber");
    let mut cloud = client.cloud("cam0").expect("cloud subscriber");
    let mut state = capture.start();
    let mut report = WorkerReport::default();
    let mut measured = AllocationCounts::default();
    let mut capture_measured = AllocationCounts::default();
    for index in 0..WARM_UP_FRAMES + MEASURED_FRAMES {
        // Stepped on one thread: the worker's request (which its step repeats) comes first.
        if let Some(gate) = &worker.gate {
            gate.want_next();
        }
        let capture_before = thread_counts();
        assert_eq!(capture.step(&mut state), CaptureStep::Sent);
        let capture_spent = thread_counts().since(capture_before);
        let before = thread_counts();
        let runtime_before = inside_runtime.counts();
        assert_eq!(
            worker.step(&mut frames, WAIT, &mut report),
            WorkerStep::Processed
        );
        let depth_message = depth.recv(WAIT).expect("receive").expect("depth");
        let cloud_message = cloud.recv(WAIT).expect("receive").expect("cloud");
        assert_eq!(depth_message.header().frame_sequence, index as u64);
        assert_eq!(cloud_message.header().frame_sequence, index as u64);
        drop((depth_message, cloud_message));
        if index >= WARM_UP_FRAMES {
            let runtime = inside_runtime.counts().since(runtime_before);
            let spent = thread_counts().since(before);
            measured.allocations += spent.allocations - runtime.allocations;
            measured.large_allocations += spent.large_allocations - runtime.large_allocations;
            capture_measured.allocations += capture_spent.allocations;
            capture_measured.large_allocations += capture_spent.large_allocations;
        }
    }
    assert_eq!(
        capture_measured.large_allocations, 0,
        "frame-sized allocations on the capture path"
    );
    assert!(
        capture_measured.allocations <= ICEORYX2_ALLOCATIONS_PER_LOAN * MEASURED_FRAMES as u64,
        "{} allocations on the capture path over {MEASURED_FRAMES} frames",
        capture_measured.allocations
    );
    assert_eq!(report.frames_out, (WARM_UP_FRAMES + MEASURED_FRAMES) as u64);
    assert_eq!(frames.stats().skipped, 0, "every frame taken");
    assert_eq!(
        measured.large_allocations, 0,
        "frame-sized allocations outside the runtime"
    );
    // Depth and cloud: two loans per frame.
    assert!(
        measured.allocations <= 2 * ICEORYX2_ALLOCATIONS_PER_LOAN * MEASURED_FRAMES as u64,
        "{} allocations outside the runtime over {MEASURED_FRAMES} frames (preprocess, \
         postprocess, cloud, publish, receive)",
        measured.allocations
    );
}

/// OpenVINO and ONNX Runtime run with their tensors set once at load: writing a frame into the
/// input and running allocates nothing frame-sized through Rust's allocator, and OpenVINO
/// nothing at all (the libraries' own C++ allocations are theirs and not seen here).
#[cfg(all(feature = "openvino", feature = "ort"))]
#[test]
fn openvino_and_ort_runs_allocate_nothing_per_frame() {
    use fisheye_depth::infer::{
        DepthRunner, OpenvinoRunner, OpenvinoSettings, OrtRunner, OrtSettings,
    };
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/models/tiny-student.onnx");
    let runners: [Box<dyn DepthRunner>; 2] = [
        Box::new(
            OpenvinoRunner::load(&model, 640, 384, None, 1, &OpenvinoSettings::default())
                .unwrap_or_else(|error| panic!("{error}")),
        ),
        Box::new(
            OrtRunner::load(&model, 640, 384, None, 1, &OrtSettings::default())
                .unwrap_or_else(|error| panic!("{error}")),
        ),
    ];
    for mut runner in runners {
        let mut measured = AllocationCounts::default();
        for index in 0..10 {
            let before = thread_counts();
            runner.input_mut().fill(index as f32 / 10.0);
            let output = runner.run().expect("runs");
            assert!(output[0] > 0.0);
            let spent = thread_counts().since(before);
            if index >= 2 {
                measured.allocations += spent.allocations;
                measured.large_allocations += spent.large_allocations;
            }
        }
        assert_eq!(
            measured.large_allocations,
            0,
            "{}: frame-sized allocations over 8 frames",
            runner.backend()
        );
        // ort's `run_binding` builds a small output map per run; OpenVINO's bindings nothing.
        if runner.backend() == "openvino" {
            assert_eq!(
                measured.allocations, 0,
                "openvino: allocations over 8 frames"
            );
        }
    }
}

#[test]
fn lens_resampling_allocates_nothing_per_frame() {
    use fisheye_depth::infer::{DepthBounds, FrameFit, InputChannels, Postprocessor, Preprocessor};
    let training = Config::synthetic_default().cameras[0].model;
    // TUM VI's 512x512 lens, another than the student's.
    let tum_vi = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tum-vi-512.toml");
    let sensor = Config::load(&tum_vi).expect("tum-vi-512.toml").cameras[0].model;
    let rays = RayTable::new(&sensor);
    let mut pre = Preprocessor::resampled(
        &sensor,
        &training,
        320,
        192,
        FrameFit::Resize,
        InputChannels::Gray3,
    )
    .expect("fits");
    let mut post = Postprocessor::resampled(
        &rays,
        pre.network_camera(),
        DepthBounds::from_range(0.1, 100.0),
    );
    let frame = vec![100u8; 512 * 512];
    let mut input = vec![0.0; pre.input_len()];
    let disparity = vec![0.3f32; 320 * 192];
    let mut depth = vec![0.0f32; 512 * 512];
    let before = thread_counts();
    for _ in 0..10 {
        pre.run(&frame, &mut input).expect("runs");
        post.run(&disparity, &mut depth).expect("runs");
    }
    assert_eq!(thread_counts().since(before).allocations, 0);
}

/// The stereo stage: partner frames received from their service into the ring, paired, the
/// scale measured, filtered and applied; nothing allocated per frame.
#[test]
fn the_stereo_stage_allocates_nothing_per_frame() {
    const LOOPED: usize = 4;
    use fisheye_depth::pipeline::StereoStage;
    use fisheye_depth_client::wire::FrameHeader;

    let prefix = unique_prefix("alloc-stereo");
    let node = StreamNode::new(StreamSettings::with_prefix(&prefix)).expect("node");
    let config = Config::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/synthetic-stereo.toml"),
    )
    .expect("synthetic-stereo.toml");
    let (cam0, cam1) = (&config.cameras[0], &config.cameras[1]);
    let settings = SynthSettings {
        seed: 2,
        room: 2,
        supersample: false,
        ..SynthSettings::default()
    };
    let at_pose = |camera: &fisheye_depth::calibration::RigCamera| {
        SyntheticSource::at_pose(
            &camera.model,
            camera.body_from_camera.expect("posed"),
            settings,
            None,
        )
    };
    // Four rendered frames each, looped (timestamps go on), and cam0's exact depth of them.
    let pixels = 640 * 400;
    let mut truth = at_pose(cam0);
    let depths: Vec<Vec<f32>> = (0..LOOPED)
        .map(|_| {
            let (mut image, mut depth) = (vec![0; pixels], vec![0.0; pixels]);
            truth
                .next_with_truth(&mut image, Some(&mut depth), None)
                .expect("renders")
                .expect("a frame");
            depth
        })
        .collect();
    let mut left = MemoryLoop::new(Box::new(at_pose(cam0)), LOOPED);
    let spec1 = CameraStreamSpec {
        camera: "cam1".into(),
        ..spec()
    };
    let mut right = capture_loop(
        &node,
        &spec1,
        Box::new(MemoryLoop::new(Box::new(at_pose(cam1)), LOOPED)),
        None,
    );
    let subscriber = node.frame_subscriber("cam1").expect("partner subscriber");
    let mut stage = StereoStage::new(cam0, cam1, subscriber, &config.stereo).expect("a pair");
    let mut state = right.start();
    let (mut image, mut depth) = (vec![0u8; pixels], vec![0.0f32; pixels]);
    let mut allocations = 0;
    let mut metric = 0;
    for index in 0..WARM_UP_FRAMES + MEASURED_FRAMES {
        let meta = match left.next_frame(&mut image).expect("frame") {
            fisheye_depth::capture::Next::Frame(meta) => meta,
            fisheye_depth::capture::Next::EndOfStream => panic!("endless"),
        };
        assert_eq!(right.step(&mut state), CaptureStep::Sent);
        depth.copy_from_slice(&depths[index % LOOPED]);
        // Stamped as the capture loop does (the synthetic clock's first frame is at 0, which
        // pairs by the capture stamps).
        let header = FrameHeader {
            source_timestamp_ns: meta.timestamp_ns,
            capture_timestamp_monotonic_ns: fisheye_depth::pipeline::monotonic_ns(),
            width: 640,
            height: 400,
            stride_bytes: 640,
            ..FrameHeader::default()
        };
        let before = thread_counts();
        let paired = stage.pair(&header);
        let scale = stage.apply(&header, paired, &image, &mut depth);
        let spent = thread_counts().since(before);
        assert!(paired.is_some(), "frame {index} unpaired");
        if index >= WARM_UP_FRAMES {
            allocations += spent.allocations;
            metric += u32::from(scale.source != 0 && !scale.is_stale());
        }
    }
    assert!(metric > 0, "no measurement accepted: {:?}", stage.report());
    // A partner frame that does not come: the stage waits for it a little, in vain.
    let late = FrameHeader {
        source_timestamp_ns: u64::MAX / 2,
        ..FrameHeader::default()
    };
    let before = thread_counts();
    let paired = stage.pair(&late);
    let _ = stage.apply(&late, paired, &image, &mut depth);
    let waited = thread_counts().since(before).allocations;
    assert!(paired.is_none());
    assert_eq!(waited, 0, "allocations while waiting for a partner frame");
    assert_eq!(
        allocations, 0,
        "allocations in the stereo stage over {MEASURED_FRAMES} frames"
    );
}
