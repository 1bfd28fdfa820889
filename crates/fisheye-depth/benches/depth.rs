//! The depth path per frame at 640x400: preprocess, tract inference (the student when generated,
//! else the tiny model), postprocess and the point cloud; and the same pre- and post-processing
//! at the students' 320x192 with and without lens resampling (a 640x400 camera of another lens
//! into the training camera and back).

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use fisheye_depth::camera::{KannalaBrandt, KannalaBrandtParams, RayTable};
use fisheye_depth::cloud::Unprojector;
use fisheye_depth::config::synthetic_camera_params;
use fisheye_depth::infer::{
    DepthBounds, DepthKind, DepthRunner, FrameFit, InputChannels, Postprocessor, Preprocessor,
    TractRunner,
};

fn camera() -> (KannalaBrandt, RayTable) {
    let camera = KannalaBrandt::new(synthetic_camera_params()).expect("valid camera");
    let rays = RayTable::new(&camera);
    (camera, rays)
}

fn pre_and_post(c: &mut Criterion) {
    let (camera, rays) = camera();
    let frame: Vec<u8> = (0..640 * 400).map(|i| (i % 251) as u8).collect();
    let mut pre =
        Preprocessor::new(&camera, 640, 384, FrameFit::Resize, InputChannels::Gray3).expect("fits");
    let mut input = vec![0.0; pre.input_len()];
    c.bench_function("preprocess 640x400 -> 3x640x384", |b| {
        b.iter(|| pre.run(&frame, &mut input).expect("runs"));
    });
    let mut post = Postprocessor::new(
        &rays,
        640,
        384,
        FrameFit::Resize,
        DepthBounds::from_range(0.1, 100.0),
    )
    .expect("fits");
    let disparity: Vec<f32> = (0..640 * 384).map(|i| (i % 97) as f32 / 97.0).collect();
    let mut depth = vec![0.0; 640 * 400];
    c.bench_function("postprocess 640x384 -> 640x400", |b| {
        b.iter(|| post.run(&disparity, &mut depth).expect("runs"));
    });
    let mut points = vec![0.0; 3 * 640 * 400];
    let mut full = Unprojector::new(&rays, DepthKind::Z, 1).expect("stride");
    c.bench_function("cloud 640x400 z-depth", |b| {
        b.iter(|| full.run(&depth, &mut points).expect("runs"));
    });
    // The real-time configs' cloud: every 2nd pixel of every 2nd row.
    let mut points = vec![0.0; 3 * 320 * 200];
    let mut half = Unprojector::new(&rays, DepthKind::Z, 2).expect("stride");
    c.bench_function("cloud 640x400 z-depth stride 2", |b| {
        b.iter(|| half.run(&depth, &mut points).expect("runs"));
    });
    // The worker's split: the grid's depths kept before the depth map is sent, the cloud after.
    c.bench_function("cloud stride 2: keep the grid", |b| {
        b.iter(|| half.keep_grid(&depth).expect("runs"));
    });
    c.bench_function("cloud stride 2: from the kept grid", |b| {
        b.iter(|| half.run_kept(&mut points).expect("runs"));
    });
}

/// A 640x400 camera of another lens than the students' (wider: fx 230 against 294).
fn other_lens() -> KannalaBrandt {
    KannalaBrandt::new(KannalaBrandtParams {
        fx: 230.0,
        fy: 231.0,
        cx: 322.0,
        cy: 197.5,
        k: [0.01, -0.002, 0.0, 0.0],
        width: 640,
        height: 400,
    })
    .expect("valid camera")
}

fn lens_resampling(c: &mut Criterion) {
    let (training, _) = camera();
    let sensor = other_lens();
    let sensor_rays = RayTable::new(&sensor);
    let frame: Vec<u8> = (0..640 * 400).map(|i| (i % 251) as u8).collect();
    let bounds = DepthBounds::from_range(0.1, 100.0);
    let disparity: Vec<f32> = (0..320 * 192).map(|i| (i % 97) as f32 / 97.0).collect();
    let mut depth = vec![0.0; 640 * 400];
    let mut group = c.benchmark_group("320x192 student");
    let mut pre =
        Preprocessor::new(&sensor, 320, 192, FrameFit::Resize, InputChannels::Gray3).expect("fits");
    let mut input = vec![0.0; pre.input_len()];
    group.bench_function("preprocess 640x400 resized", |b| {
        b.iter(|| pre.run(&frame, &mut input).expect("runs"));
    });
    let mut pre = Preprocessor::resampled(
        &sensor,
        &training,
        320,
        192,
        FrameFit::Resize,
        InputChannels::Gray3,
    )
    .expect("fits");
    group.bench_function("preprocess 640x400 lens-resampled", |b| {
        b.iter(|| pre.run(&frame, &mut input).expect("runs"));
    });
    let mut post =
        Postprocessor::new(&sensor_rays, 320, 192, FrameFit::Resize, bounds).expect("fits");
    group.bench_function("postprocess to 640x400 resized", |b| {
        b.iter(|| post.run(&disparity, &mut depth).expect("runs"));
    });
    let mut post = Postprocessor::resampled(&sensor_rays, pre.network_camera(), bounds);
    group.bench_function("postprocess to 640x400 lens-resampled", |b| {
        b.iter(|| post.run(&disparity, &mut depth).expect("runs"));
    });
    group.finish();
}

fn inference(c: &mut Criterion) {
    // The repository root: this crate lies in crates/fisheye-depth.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let student = root.join("models/student-r18-untrained.onnx");
    let tiny = root.join("tests/fixtures/models/tiny-student.onnx");
    let mut group = c.benchmark_group("tract");
    group.sample_size(10);
    for (name, path) in [("tiny", tiny), ("student-r18", student)] {
        if !path.exists() {
            eprintln!("{} missing: run ./scripts/setup.sh", path.display());
            continue;
        }
        let threads = std::env::var("FISHEYE_DEPTH_THREADS")
            .ok()
            .and_then(|t| t.parse().ok())
            .unwrap_or(2);
        let mut runner = TractRunner::load(&path, 640, 384, None, threads).expect("loads");
        runner.input_mut().fill(0.5);
        group.bench_function(format!("{name} 640x384 ({threads} threads)"), |b| {
            b.iter(|| {
                runner.run().expect("runs");
            });
        });
    }
    group.finish();
}

criterion_group!(benches, pre_and_post, lens_resampling, inference);
criterion_main!(benches);
