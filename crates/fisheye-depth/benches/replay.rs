//! Replay decode speed per format at 640x400: frames per second a source delivers with `max`
//! pacing, from files written to a temporary folder (so the page cache holds them).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::BufWriter;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use fisheye_depth::capture::replay::{open_replay, ReplayOptions};
use fisheye_depth::capture::{FrameSource, Next};
use fisheye_depth::interop::ros2;

const WIDTH: u32 = 640;
const HEIGHT: u32 = 400;
const FRAMES: u32 = 16;

/// A frame with gradients and texture, so PNG compression behaves as on a real image.
fn frame(seed: u32) -> Vec<u8> {
    (0..HEIGHT)
        .flat_map(|row| {
            (0..WIDTH)
                .map(move |column| ((column + 2 * row + seed * 7) ^ (column * row / 64)) as u8)
        })
        .collect()
}

fn write_asl(root: &Path, sixteen_bit: bool) {
    let camera = root.join("mav0").join("cam0");
    std::fs::create_dir_all(camera.join("data")).expect("bench folder");
    let mut csv = String::from("#timestamp [ns],filename\n");
    for index in 0..FRAMES {
        let timestamp_ns = u64::from(index) * 50_000_000;
        writeln!(csv, "{timestamp_ns},{timestamp_ns}.png").expect("csv line");
        let path = camera.join("data").join(format!("{timestamp_ns}.png"));
        let pixels = frame(index);
        if sixteen_bit {
            let samples: Vec<u16> = pixels
                .iter()
                .map(|&value| u16::from(value) << 8 | 0x21)
                .collect();
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(WIDTH, HEIGHT, samples)
                .expect("size")
                .save(path)
                .expect("png");
        } else {
            image::GrayImage::from_raw(WIDTH, HEIGHT, pixels)
                .expect("size")
                .save(path)
                .expect("png");
        }
    }
    std::fs::write(camera.join("data.csv"), csv).expect("csv");
}

fn write_raw(path: &Path) {
    let bytes: Vec<u8> = (0..FRAMES).flat_map(frame).collect();
    std::fs::write(path, bytes).expect("raw");
}

fn write_mcap(path: &Path, compression: Option<mcap::Compression>) {
    let file = BufWriter::new(std::fs::File::create(path).expect("mcap"));
    let mut writer = mcap::WriteOptions::new()
        .compression(compression)
        .create(file)
        .expect("mcap");
    let schema = writer
        .add_schema("sensor_msgs/msg/Image", "ros2msg", b"")
        .expect("schema");
    let channel = writer
        .add_channel(schema, "/cam0", "cdr", &BTreeMap::new())
        .expect("channel");
    for index in 0..FRAMES {
        let timestamp_ns = u64::from(index) * 50_000_000 + 1;
        let payload = ros2::image(
            timestamp_ns,
            "cam0",
            WIDTH,
            HEIGHT,
            "mono8",
            false,
            WIDTH,
            &frame(index),
        );
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: index,
            log_time: timestamp_ns,
            publish_time: timestamp_ns,
        };
        writer
            .write_to_known_channel(&header, &payload)
            .expect("message");
    }
    writer.finish().expect("finish");
}

fn replay_all(source: &mut dyn FrameSource, pixels: &mut [u8]) -> u32 {
    let mut count = 0;
    while let Ok(Next::Frame(_)) = source.next_frame(pixels) {
        count += 1;
    }
    source.rewind().expect("rewind");
    count
}

fn bench_formats(criterion: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    let asl8 = dir.path().join("asl8");
    let asl16 = dir.path().join("asl16");
    let raw = dir.path().join("frames.y8");
    let mcap_plain = dir.path().join("plain.mcap");
    let mcap_zstd = dir.path().join("zstd.mcap");
    write_asl(&asl8, false);
    write_asl(&asl16, true);
    write_raw(&raw);
    write_mcap(&mcap_plain, None);
    write_mcap(&mcap_zstd, Some(mcap::Compression::Zstd));

    let mut group = criterion.benchmark_group("replay_640x400");
    group.throughput(Throughput::Elements(u64::from(FRAMES)));
    group.sample_size(10);
    let options = ReplayOptions {
        frame_size: Some((WIDTH, HEIGHT)),
        ..ReplayOptions::default()
    };
    for (name, path) in [
        ("asl_png8", &asl8),
        ("asl_png16", &asl16),
        ("raw_y8", &raw),
        ("mcap_cdr", &mcap_plain),
        ("mcap_cdr_zstd", &mcap_zstd),
    ] {
        let mut source = open_replay(path, &options).expect("open");
        let mut pixels = vec![0_u8; (WIDTH * HEIGHT) as usize];
        assert_eq!(replay_all(source.as_mut(), &mut pixels), FRAMES, "{name}");
        group.bench_function(name, |bencher| {
            bencher.iter(|| replay_all(source.as_mut(), &mut pixels));
        });
    }
    group.finish();
}

criterion_group!(benches, bench_formats);
criterion_main!(benches);
