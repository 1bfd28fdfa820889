//! What `bridge` and `gateway` spend per message to fit a wireless link, on a rendered 640x400
//! frame and its exact depth (the student's depth is smoother and compresses better): the JPEG
//! of the frame, the depth's 16-bit PNG of millimetres (ROS compressedDepth), the turbo colour
//! map and its JPEG, and the decimated cloud. Sizes are printed once per run.

use criterion::{criterion_group, criterion_main, Criterion};

use fisheye_depth::camera::RayTable;
use fisheye_depth::capture::synthetic::SyntheticSource;
use fisheye_depth::cloud::unproject_depth;
use fisheye_depth::config::Config;
use fisheye_depth::infer::DepthKind;
use fisheye_depth::interop::compress::{Compressor, Pixels, DEFAULT_JPEG_QUALITY};
use fisheye_depth::interop::{append_points_xyzi, CloudGrid, GrayImage};
use fisheye_depth::output::DepthColourizer;
use fisheye_depth::synth::SynthSettings;

fn link(c: &mut Criterion) {
    let config = Config::synthetic_default();
    let camera = config.cameras[0].model;
    let (width, height) = (camera.width(), camera.height());
    let count = width as usize * height as usize;
    let mut source = SyntheticSource::new(&camera, SynthSettings::default(), None);
    let mut pixels = vec![0_u8; count];
    let mut depth = vec![0_f32; count];
    source
        .next_with_truth(&mut pixels, Some(&mut depth), None)
        .expect("frame");
    let mut compressor = Compressor::default();
    let mut out = Vec::new();
    let quality = DEFAULT_JPEG_QUALITY;

    let frame_jpeg = |compressor: &mut Compressor, out: &mut Vec<u8>| {
        compressor
            .jpeg(out, (width, height), Pixels::Mono8, width, &pixels, quality)
            .expect("jpeg");
    };
    frame_jpeg(&mut compressor, &mut out);
    eprintln!("frame jpeg q{quality}: {} bytes (raw {count})", out.len());
    compressor
        .compressed_depth(&mut out, (width, height), &depth)
        .expect("png");
    eprintln!("depth png16 mm: {} bytes (raw {})", out.len(), count * 4);

    let mut group = c.benchmark_group("link");
    group.bench_function("frame_jpeg", |b| {
        b.iter(|| frame_jpeg(&mut compressor, &mut out));
    });
    group.bench_function("depth_png16", |b| {
        b.iter(|| {
            compressor
                .compressed_depth(&mut out, (width, height), &depth)
                .expect("png");
        });
    });
    let mut rgb = vec![0_u8; count * 3];
    let mut colourizer = DepthColourizer::default();
    group.bench_function("depth_colour_map", |b| {
        b.iter(|| colourizer.colorize(&depth, &mut rgb));
    });
    group.bench_function("depth_colour_jpeg", |b| {
        b.iter(|| {
            compressor
                .jpeg(
                    &mut out,
                    (width, height),
                    Pixels::Rgb8,
                    width * 3,
                    &rgb,
                    quality,
                )
                .expect("jpeg");
        });
    });
    let rays = RayTable::new(&camera);
    let mut xyz = vec![0_f32; count * 3];
    unproject_depth(&depth, &rays, DepthKind::Z, 1, &mut xyz).expect("cloud");
    let frame = GrayImage {
        width,
        height,
        pixels: &pixels,
    };
    group.bench_function("cloud_every_4", |b| {
        b.iter(|| {
            out.clear();
            let grid = CloudGrid {
                columns: width,
                stride: 1,
                depth_width: width,
                depth_height: height,
                keep_every: 4,
            };
            append_points_xyzi(&xyz, grid, Some(&frame), &mut out)
        });
    });
    group.finish();
}

criterion_group!(benches, link);
criterion_main!(benches);
