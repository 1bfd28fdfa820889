//! V4L2 buffer conversion at 640x400: one driver buffer (GREY with and without row padding,
//! Y10, Y16, YUYV) into the 8-bit frame, the copy the live source makes per frame.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use fisheye_depth::capture::v4l2::{convert_frame, FrameLayout, PixelFormat};

const WIDTH: u32 = 640;
const HEIGHT: u32 = 400;

fn conversions(c: &mut Criterion) {
    let mut group = c.benchmark_group("v4l2_convert_640x400");
    group.throughput(Throughput::Elements(1));
    let mut pixels = vec![0u8; (WIDTH * HEIGHT) as usize];
    for (name, format, stride_bytes) in [
        ("grey", PixelFormat::Grey, 640),
        ("grey_padded_704", PixelFormat::Grey, 704),
        ("y10", PixelFormat::Y10, 1280),
        ("y16", PixelFormat::Y16, 1280),
        ("yuyv", PixelFormat::Yuyv, 1280),
    ] {
        let layout = FrameLayout::new(format, WIDTH, HEIGHT, stride_bytes).expect("layout");
        let buffer: Vec<u8> = (0..stride_bytes * HEIGHT as usize)
            .map(|i| (i * 7) as u8)
            .collect();
        group.bench_function(name, |b| {
            b.iter(|| convert_frame(&layout, std::hint::black_box(&buffer), &mut pixels));
        });
    }
    group.finish();
}

criterion_group!(benches, conversions);
criterion_main!(benches);
