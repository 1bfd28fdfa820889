//! Camera-model speed: building the per-pixel ray table of the synthetic 640x400 camera, and
//! per-point projection and unprojection throughput over a batch.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use fisheye_depth::camera::{KannalaBrandt, RayTable};
use fisheye_depth::config::synthetic_camera_params;
use glam::{DVec2, DVec3};

const BATCH_LEN: usize = 10_000;

fn synthetic_camera() -> KannalaBrandt {
    KannalaBrandt::new(synthetic_camera_params()).expect("the built-in synthetic camera is valid")
}

/// Evenly spread valid pixels of the image (a golden-ratio sequence, no RNG needed).
fn valid_pixels(camera: &KannalaBrandt) -> Vec<DVec2> {
    let (w, h) = (f64::from(camera.width()), f64::from(camera.height()));
    (0..)
        .map(|i| {
            let i = f64::from(i);
            DVec2::new(
                (i * 0.618_033_988_749_895).fract() * w - 0.5,
                (i * 0.754_877_666_246_693).fract() * h - 0.5,
            )
        })
        .filter(|&pixel| camera.is_valid_pixel(pixel))
        .take(BATCH_LEN)
        .collect()
}

fn bench_camera(c: &mut Criterion) {
    let camera = synthetic_camera();
    let pixels = valid_pixels(&camera);
    let points: Vec<DVec3> = pixels
        .iter()
        .zip(1..)
        .map(|(&pixel, i)| camera.unproject(pixel).expect("valid pixel") * f64::from(i % 17 + 1))
        .collect();

    c.bench_function("ray_table_new_640x400", |b| {
        b.iter(|| RayTable::new(black_box(&camera)));
    });

    let mut group = c.benchmark_group("per_point");
    group.throughput(Throughput::Elements(BATCH_LEN as u64));
    group.bench_function("project", |b| {
        b.iter_batched_ref(
            || Vec::with_capacity(BATCH_LEN),
            |out: &mut Vec<Option<DVec2>>| {
                out.extend(points.iter().map(|&p| camera.project(black_box(p))));
            },
            BatchSize::SmallInput,
        );
    });
    group.bench_function("unproject", |b| {
        b.iter_batched_ref(
            || Vec::with_capacity(BATCH_LEN),
            |out: &mut Vec<Option<DVec3>>| {
                out.extend(pixels.iter().map(|&p| camera.unproject(black_box(p))));
            },
            BatchSize::SmallInput,
        );
    });
    group.finish();
}

criterion_group!(benches, bench_camera);
criterion_main!(benches);
