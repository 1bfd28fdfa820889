//! The fuzz targets' smoke run on the stable toolchain: every committed seed
//! (`fuzz/corpus/<target>/`) and every input that once crashed a target
//! (`tests/fixtures/fuzz/<target>/`) goes through the target's entry function in
//! `fisheye_depth::fuzzing`, the same function the libFuzzer target calls.
//!
//! The generated seeds are written by `write_generated_seeds` (ignored; run it with
//! `cargo test --test integration fuzz_corpus::write_generated_seeds -- --ignored`).

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use fisheye_depth::fuzzing::TARGETS;
use fisheye_depth::interop::{foxglove, ros2};
use fisheye_depth::npy::encode_f32;
use fisheye_depth_wire::{
    Calibration, CloudHeader, DepthHeader, DepthKind, FrameHeader, WIRE_VERSION,
};

use crate::common::repo_path;

fn files_in(folder: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(folder) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = entries
        .map(|entry| entry.expect("a readable corpus folder").path())
        .filter(|path| path.is_file())
        .collect();
    files.sort();
    files
}

#[test]
fn every_committed_corpus_file_runs_through_its_target_without_a_panic() {
    let mut failures = Vec::new();
    for (name, target) in TARGETS {
        let seeds = files_in(&repo_path(&format!("fuzz/corpus/{name}")));
        assert!(!seeds.is_empty(), "fuzz/corpus/{name} holds no seed");
        let regressions = files_in(&repo_path(&format!("tests/fixtures/fuzz/{name}")));
        for path in seeds.iter().chain(&regressions) {
            let data = std::fs::read(path).expect("a readable corpus file");
            if catch_unwind(AssertUnwindSafe(|| target(&data))).is_err() {
                failures.push(format!("{name}: {}", path.display()));
            }
        }
    }
    assert!(failures.is_empty(), "panicked on: {failures:#?}");
}

/// Every target has a `[[bin]]` in fuzz/Cargo.toml, so the list here and the fuzz targets agree.
#[test]
fn every_target_has_a_fuzz_binary_that_calls_it() {
    let manifest = std::fs::read_to_string(repo_path("fuzz/Cargo.toml")).expect("fuzz manifest");
    for (name, _) in TARGETS {
        assert!(
            manifest.contains(&format!("name = \"{name}\"")),
            "fuzz/Cargo.toml has no [[bin]] {name}"
        );
        let source = std::fs::read_to_string(repo_path(&format!("fuzz/fuzz_targets/{name}.rs")))
            .expect("a fuzz target source");
        assert!(
            source.contains(&format!("fuzzing::{name}")),
            "fuzz/fuzz_targets/{name}.rs does not call fisheye_depth::fuzzing::{name}"
        );
    }
}

fn write_seed(target: &str, name: &str, bytes: &[u8]) {
    let folder = repo_path(&format!("fuzz/corpus/{target}"));
    std::fs::create_dir_all(&folder).expect("corpus folder");
    std::fs::write(folder.join(name), bytes).expect("seed written");
}

/// A small gray test pattern.
fn pattern(width: u32, height: u32, phase: u32) -> Vec<u8> {
    (0..width * height)
        .map(|i| ((i * 37 + phase * 11) % 251) as u8)
        .collect()
}

/// Writes the seeds that are made rather than copied: `.npy` arrays, image messages, raw
/// streams, wire headers and small MCAP recordings.
#[test]
#[ignore = "writes the generated seeds into fuzz/corpus"]
fn write_generated_seeds() {
    write_npy_seeds();
    write_image_and_raw_seeds();
    write_wire_seeds();
    write_mcap_seeds();
}

fn write_npy_seeds() {
    // .npy: a depth map, a three-channel map, a 1-D array, version 2.0 and an empty array.
    let depth: Vec<f32> = (0..12).map(|i| i as f32 * 0.25).collect();
    write_seed("npy", "depth_3x4.npy", &encode_f32(&[3, 4], &depth));
    let points: Vec<f32> = (0..18).map(|i| i as f32 - 9.0).collect();
    write_seed("npy", "points_2x3x3.npy", &encode_f32(&[2, 3, 3], &points));
    write_seed("npy", "vector_5.npy", &encode_f32(&[5], &depth[..5]));
    write_seed("npy", "empty_0x4.npy", &encode_f32(&[0, 4], &[]));
    let header = "{'shape': (2, 1), 'fortran_order': False, 'descr': '<f4'}";
    let mut version_2 = b"\x93NUMPY\x02\x00".to_vec();
    version_2.extend_from_slice(&(header.len() as u32).to_le_bytes());
    version_2.extend_from_slice(header.as_bytes());
    version_2.extend_from_slice(&1.5_f32.to_le_bytes());
    version_2.extend_from_slice(&f32::NAN.to_le_bytes());
    write_seed("npy", "version_2.npy", &version_2);
}

fn write_image_and_raw_seeds() {
    // Image messages: the first byte selects the decoder (even ROS 2, odd foxglove).
    let (width, height) = (4, 3);
    let gray = pattern(width, height, 0);
    let mut padded = Vec::new();
    for row in gray.chunks(width as usize) {
        padded.extend_from_slice(row);
        padded.extend_from_slice(&[0xee; 2]);
    }
    let gray16: Vec<u8> = gray
        .iter()
        .flat_map(|&v| (u16::from(v) << 4).to_be_bytes())
        .collect();
    let rgb: Vec<u8> = gray.iter().flat_map(|&v| [v, v / 2, 255 - v]).collect();
    let ros_mono8 = ros2::image(1_000, "cam0", width, height, "mono8", false, 6, &padded);
    let ros_mono16 = ros2::image(2_000, "cam0", width, height, "mono16", true, 8, &gray16);
    let ros_rgb8 = ros2::image(3_000, "cam0", width, height, "rgb8", false, 12, &rgb);
    let foxglove_mono8 =
        foxglove::raw_image_bytes(4_000, "cam1", width, height, "mono8", width, &gray);
    let foxglove_bgr8 =
        foxglove::raw_image_bytes(5_000, "cam1", width, height, "bgr8", width * 3, &rgb);
    for (name, selector, message) in [
        ("ros2_mono8", 0_u8, &ros_mono8),
        ("ros2_mono16_be", 8, &ros_mono16),
        ("ros2_rgb8", 2, &ros_rgb8),
        ("foxglove_mono8", 1, &foxglove_mono8),
        ("foxglove_bgr8", 3, &foxglove_bgr8),
    ] {
        let mut seed = vec![selector];
        seed.extend_from_slice(message);
        write_seed("image_message", &format!("{name}.bin"), &seed);
    }

    // Raw Y8 streams: two bytes of frame size, then the frames (two whole, one truncated).
    let mut raw = vec![4_u8, 3];
    raw.extend_from_slice(&pattern(4, 3, 1));
    raw.extend_from_slice(&pattern(4, 3, 2));
    write_seed("raw_stream", "two_frames_4x3.raw", &raw);
    raw.extend_from_slice(&[7; 5]);
    write_seed("raw_stream", "truncated_4x3.raw", &raw);
}

fn write_wire_seeds() {
    // Wire headers: selector, payload length in elements, then the fields in order.
    let mut frame = FrameHeader {
        width: 4,
        height: 3,
        stride_bytes: 6,
        ..FrameHeader::default()
    };
    frame.sequence = 7;
    write_seed("wire_headers", "frame.bin", &frame_bytes(&frame, 18));
    let mut depth_header = DepthHeader {
        width: 4,
        height: 3,
        depth_kind: DepthKind::Range as u32,
        scale_units_per_m: 1.0,
        ..DepthHeader::default()
    };
    depth_header.set_model_id("student-r18");
    write_seed("wire_headers", "depth.bin", &depth_bytes(&depth_header, 12));
    let cloud = CloudHeader {
        width: 5,
        height: 3,
        stride: 2,
        columns: 3,
        rows: 2,
        ..CloudHeader::default()
    };
    write_seed("wire_headers", "cloud.bin", &cloud_bytes(&cloud, 18));
    let mut calibration = Calibration {
        width: 640,
        height: 400,
        fx_px: 281.36,
        fy_px: 281.12,
        cx_px: 318.67,
        cy_px: 201.54,
        k: [-0.0112, 0.0043, -0.0021, 0.00031],
        theta_max_rad: 1.7,
        ..Calibration::default()
    };
    calibration.set_camera_name("cam0");
    write_seed(
        "wire_headers",
        "calibration.bin",
        &calibration_bytes(&calibration),
    );
}

fn write_mcap_seeds() {
    // MCAP: ROS 2 images chunked with zstd, foxglove images unchunked, and a file with two
    // image topics (refused as ambiguous) plus a non-image topic.
    let dir = tempfile::tempdir().expect("temp dir");
    for (name, compression, use_chunks, topics) in [
        (
            "ros2_zstd_chunked",
            Some(mcap::Compression::Zstd),
            true,
            &["ros2"][..],
        ),
        ("foxglove_unchunked", None, false, &["foxglove"][..]),
        (
            "ros2_lz4_and_imu",
            Some(mcap::Compression::Lz4),
            true,
            &["ros2", "imu"][..],
        ),
        ("two_image_topics", None, true, &["ros2", "foxglove"][..]),
    ] {
        let path = dir.path().join(format!("{name}.mcap"));
        write_mcap(&path, compression, use_chunks, topics);
        write_seed(
            "mcap_file",
            &format!("{name}.mcap"),
            &std::fs::read(&path).expect("mcap"),
        );
    }
}

fn le_u32(out: &mut Vec<u8>, value: u32) {
    out.extend_from_slice(&value.to_le_bytes());
}

fn le_u64(out: &mut Vec<u8>, value: u64) {
    out.extend_from_slice(&value.to_le_bytes());
}

fn frame_bytes(header: &FrameHeader, payload_len: u32) -> Vec<u8> {
    let mut out = vec![0];
    le_u32(&mut out, payload_len);
    le_u32(&mut out, header.wire_version);
    le_u32(&mut out, header.pixel_format);
    le_u64(&mut out, header.sequence);
    le_u64(&mut out, header.capture_timestamp_monotonic_ns);
    le_u64(&mut out, header.capture_timestamp_realtime_ns);
    le_u64(&mut out, header.source_timestamp_ns);
    le_u32(&mut out, header.exposure_us);
    le_u32(&mut out, header.gain.to_bits());
    le_u32(&mut out, header.width);
    le_u32(&mut out, header.height);
    le_u32(&mut out, header.stride_bytes);
    le_u32(&mut out, header.reserved);
    out
}

fn depth_bytes(header: &DepthHeader, payload_len: u32) -> Vec<u8> {
    let mut out = vec![1];
    le_u32(&mut out, payload_len);
    le_u32(&mut out, header.wire_version);
    le_u32(&mut out, header.depth_kind);
    le_u64(&mut out, header.sequence);
    le_u64(&mut out, header.frame_sequence);
    le_u64(&mut out, header.capture_timestamp_monotonic_ns);
    le_u64(&mut out, header.capture_timestamp_realtime_ns);
    le_u64(&mut out, header.source_timestamp_ns);
    le_u32(&mut out, header.exposure_us);
    le_u32(&mut out, header.gain.to_bits());
    le_u32(&mut out, header.width);
    le_u32(&mut out, header.height);
    le_u32(&mut out, header.scale_units_per_m.to_bits());
    le_u32(&mut out, header.non_finite_outputs);
    out.extend_from_slice(&header.model_id);
    le_u64(&mut out, header.capture_to_inference_start_ns);
    le_u64(&mut out, header.inference_ns);
    le_u64(&mut out, header.postprocess_ns);
    scale_fields(&mut out, &header.scale);
    out
}

fn cloud_bytes(header: &CloudHeader, payload_len: u32) -> Vec<u8> {
    let mut out = vec![2];
    le_u32(&mut out, payload_len);
    le_u32(&mut out, header.wire_version);
    le_u32(&mut out, header.depth_kind);
    le_u64(&mut out, header.sequence);
    le_u64(&mut out, header.frame_sequence);
    le_u64(&mut out, header.capture_timestamp_monotonic_ns);
    le_u64(&mut out, header.capture_timestamp_realtime_ns);
    le_u64(&mut out, header.source_timestamp_ns);
    le_u32(&mut out, header.exposure_us);
    le_u32(&mut out, header.gain.to_bits());
    le_u32(&mut out, header.width);
    le_u32(&mut out, header.height);
    le_u32(&mut out, header.scale_units_per_m.to_bits());
    for value in [
        header.stride,
        header.columns,
        header.rows,
        header.point_format,
        header.reserved,
    ] {
        le_u32(&mut out, value);
    }
    out.extend_from_slice(&header.model_id);
    le_u64(&mut out, header.capture_to_inference_start_ns);
    le_u64(&mut out, header.inference_ns);
    le_u64(&mut out, header.postprocess_ns);
    scale_fields(&mut out, &header.scale);
    out
}

/// `ScaleInfo`'s fields in order, as the fuzz target reads them.
fn scale_fields(out: &mut Vec<u8>, scale: &fisheye_depth_wire::ScaleInfo) {
    out.extend_from_slice(&scale.source.to_le_bytes());
    out.extend_from_slice(&scale.flags.to_le_bytes());
    out.extend_from_slice(&scale.factor.to_le_bytes());
    out.extend_from_slice(&scale.confidence.to_le_bytes());
    out.extend_from_slice(&scale.log_sigma.to_le_bytes());
    out.extend_from_slice(&scale.points.to_le_bytes());
    le_u64(out, scale.age_ns);
}

fn calibration_bytes(calibration: &Calibration) -> Vec<u8> {
    let mut out = vec![3];
    le_u32(&mut out, 0);
    for value in [
        calibration.wire_version,
        calibration.width,
        calibration.height,
        calibration.reserved,
    ] {
        le_u32(&mut out, value);
    }
    out.extend_from_slice(&calibration.camera_name);
    let floats = [
        calibration.fx_px,
        calibration.fy_px,
        calibration.cx_px,
        calibration.cy_px,
    ]
    .into_iter()
    .chain(calibration.k)
    .chain([calibration.theta_max_rad])
    .chain(calibration.body_from_camera);
    for value in floats {
        le_u64(&mut out, value.to_bits());
    }
    out
}

/// A tiny MCAP file with two 4x3 frames on each named topic kind (`ros2`, `foxglove`, `imu`).
fn write_mcap(
    path: &Path,
    compression: Option<mcap::Compression>,
    use_chunks: bool,
    topics: &[&str],
) {
    let (width, height) = (4, 3);
    let file = BufWriter::new(std::fs::File::create(path).expect("mcap file"));
    let mut writer = mcap::WriteOptions::new()
        .compression(compression)
        .use_chunks(use_chunks)
        .create(file)
        .expect("mcap writer");
    let no_metadata = BTreeMap::new();
    let mut channels = Vec::new();
    for &topic in topics {
        let channel = match topic {
            "ros2" => {
                let schema = writer
                    .add_schema("sensor_msgs/msg/Image", "ros2msg", b"uint32 height\n")
                    .expect("schema");
                writer.add_channel(schema, "/cam0/image_raw", "cdr", &no_metadata)
            }
            "foxglove" => {
                let schema = writer
                    .add_schema("foxglove.RawImage", "protobuf", b"")
                    .expect("schema");
                writer.add_channel(schema, "/cam1/raw", "protobuf", &no_metadata)
            }
            _ => writer.add_channel(0, "/imu", "json", &no_metadata),
        }
        .expect("channel");
        channels.push((topic, channel));
    }
    for index in 0..2_u32 {
        let stamp_ns = 1_700_000_000_000_000_000 + u64::from(index) * 50_000_000;
        let gray = pattern(width, height, index);
        for &(topic, channel_id) in &channels {
            let message = match topic {
                "ros2" => ros2::image(
                    stamp_ns, "cam0", width, height, "mono8", false, width, &gray,
                ),
                "foxglove" => foxglove::raw_image_bytes(
                    stamp_ns, "cam1", width, height, "mono8", width, &gray,
                ),
                _ => b"{}".to_vec(),
            };
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: index,
                log_time: stamp_ns + 1_000,
                publish_time: stamp_ns + 1_000,
            };
            writer
                .write_to_known_channel(&header, &message)
                .expect("message");
        }
    }
    writer.finish().expect("mcap finished");
}

#[test]
fn wire_seed_layout_matches_the_header_size() {
    // The seeds fill the headers field by field; their length is the header's size (minus the
    // explicit padding the field order already holds) plus the selector and length prefix.
    assert_eq!(
        frame_bytes(&FrameHeader::default(), 0).len(),
        5 + std::mem::size_of::<FrameHeader>()
    );
    assert_eq!(
        depth_bytes(&DepthHeader::default(), 0).len(),
        5 + std::mem::size_of::<DepthHeader>()
    );
    assert_eq!(
        cloud_bytes(&CloudHeader::default(), 0).len(),
        5 + std::mem::size_of::<CloudHeader>()
    );
    assert_eq!(
        calibration_bytes(&Calibration::default()).len(),
        5 + std::mem::size_of::<Calibration>()
    );
    assert_eq!(WIRE_VERSION, 4);
}

#[cfg(target_os = "linux")]
#[test]
fn a_config_naming_an_endless_calibration_file_is_refused_unread() {
    use fisheye_depth::calibration::CalibrationError;
    use fisheye_depth::config::{Config, ConfigError};

    let path = repo_path("tests/fixtures/fuzz/config_toml/endless_calibration_file.toml");
    let error = Config::load(&path).expect_err("/dev/zero is no calibration");
    // A character device is no regular file: refused before a byte is read
    // (fisheye_depth::files), where it used to be read up to the 16 MiB cap.
    match error {
        ConfigError::Calibration { error, .. } => assert!(
            matches!(
                *error,
                CalibrationError::Io { ref path, ref error }
                    if path == Path::new("/dev/zero")
                        && error.to_string().contains("character device")
            ),
            "{error}"
        ),
        other => panic!("{other}"),
    }
}

#[test]
fn configs_naming_themselves_each_other_or_a_config_are_refused_by_content() {
    use fisheye_depth::calibration::CalibrationError;
    use fisheye_depth::config::{Config, ConfigError};

    for name in ["names_itself.TOML", "cycle_a.toml", "names_a_config.toml"] {
        let path = repo_path(&format!("tests/fixtures/fuzz/config_toml/{name}"));
        let text = std::fs::read_to_string(&path).expect("fixture");
        // As the fuzz target parses it: relative paths from fuzz/.
        let error = Config::parse(&text, &repo_path("fuzz/config.toml")).expect_err(name);
        match error {
            ConfigError::Calibration { error, .. } => assert!(
                matches!(*error, CalibrationError::IsConfig { .. }),
                "{name}: {error}"
            ),
            other => panic!("{name}: {other}"),
        }
    }
}

/// The generated seeds are inputs the parsers accept, so the fuzzer starts from deep paths.
#[test]
fn generated_seeds_are_accepted_by_their_parsers() {
    use fisheye_depth::capture::replay::{McapSource, ReplayOptions};
    use fisheye_depth::capture::{FrameSource, Next};
    use fisheye_depth_wire::validate;

    for name in [
        "ros2_zstd_chunked",
        "foxglove_unchunked",
        "ros2_lz4_and_imu",
    ] {
        let path = repo_path(&format!("fuzz/corpus/mcap_file/{name}.mcap"));
        let mut source = McapSource::open(&path, &ReplayOptions::default())
            .unwrap_or_else(|error| panic!("{name}: {error}"));
        let mut pixels = vec![0; (source.width() * source.height()) as usize];
        let mut frames = 0;
        while let Next::Frame(_) = source.next_frame(&mut pixels).expect("a frame") {
            frames += 1;
        }
        assert_eq!(frames, 2, "{name}");
    }
    // The written seeds have names; what libFuzzer added is named by hash and may be invalid.
    for path in files_in(&repo_path("fuzz/corpus/npy"))
        .into_iter()
        .filter(|path| path.extension().is_some_and(|e| e == "npy"))
    {
        fisheye_depth::npy::read_f32(&path).unwrap_or_else(|error| panic!("{error}"));
    }
    let frame = FrameHeader {
        width: 4,
        height: 3,
        stride_bytes: 6,
        ..FrameHeader::default()
    };
    assert_eq!(
        std::fs::read(repo_path("fuzz/corpus/wire_headers/frame.bin")).expect("seed"),
        frame_bytes(
            &FrameHeader {
                sequence: 7,
                ..frame
            },
            18
        )
    );
    assert!(validate(&frame, 18).is_ok());
}

/// A mutation pass over the committed seeds without coverage guidance, for machines without
/// nightly Rust: random byte edits, splices and boundary values, each run through its target.
/// `FUZZ_MUTATIONS` inputs per target (default 2000); inputs that panic are written to
/// `FUZZ_MUTATION_OUT` (default: the temporary folder), as are inputs that take over a second;
/// `FUZZ_TARGET` runs one target only.
#[test]
#[ignore = "a long mutation run; see fuzz/README.md"]
fn mutated_seeds_do_not_panic() {
    let per_target: usize = std::env::var("FUZZ_MUTATIONS")
        .ok()
        .and_then(|text| text.parse().ok())
        .unwrap_or(2000);
    let out = std::env::var_os("FUZZ_MUTATION_OUT").map_or_else(std::env::temp_dir, PathBuf::from);
    std::panic::set_hook(Box::new(|_| {}));
    let mut rng = crate::common::SeededRng::new(0x5eed);
    let mut failures = Vec::new();
    let only = std::env::var("FUZZ_TARGET").ok();
    for (name, target) in TARGETS {
        if only.as_deref().is_some_and(|only| only != name) {
            continue;
        }
        let seeds: Vec<Vec<u8>> = files_in(&repo_path(&format!("fuzz/corpus/{name}")))
            .iter()
            .map(|path| std::fs::read(path).expect("seed"))
            .collect();
        let started = std::time::Instant::now();
        let mut slowest = std::time::Duration::ZERO;
        for index in 0..per_target {
            let mut input = seeds[rng.next_u64() as usize % seeds.len()].clone();
            let other = &seeds[rng.next_u64() as usize % seeds.len()];
            for _ in 0..=(rng.next_u64() % 4) {
                mutate(&mut input, other, &mut rng);
            }
            let one = std::time::Instant::now();
            if catch_unwind(AssertUnwindSafe(|| target(&input))).is_err() {
                let path = out.join(format!("mutation-{name}-{index}.bin"));
                std::fs::write(&path, &input).expect("crash input written");
                failures.push(path);
            }
            let took = one.elapsed();
            if took > std::time::Duration::from_secs(1) {
                std::fs::write(out.join(format!("slow-{name}-{index}.bin")), &input)
                    .expect("slow input written");
            }
            slowest = slowest.max(took);
        }
        println!(
            "{name}: {per_target} inputs in {:.1} s, slowest {:.1} ms",
            started.elapsed().as_secs_f64(),
            slowest.as_secs_f64() * 1e3
        );
    }
    let _ = std::panic::take_hook();
    assert!(failures.is_empty(), "panicked on: {failures:#?}");
}

fn mutate(input: &mut Vec<u8>, other: &[u8], rng: &mut crate::common::SeededRng) {
    let mut below = |n: usize| {
        if n == 0 {
            0
        } else {
            rng.next_u64() as usize % n
        }
    };
    let at = below(input.len() + 1);
    match below(6) {
        0 if !input.is_empty() => {
            let at = at.min(input.len() - 1);
            input[at] ^= 1 << below(8);
        }
        1 if !input.is_empty() => {
            let at = at.min(input.len() - 1);
            input[at] = [0, 1, 0x7f, 0x80, 0xff, b'-', b'9', b'\n'][below(8)];
        }
        2 => {
            let end = (at + below(16)).min(input.len());
            input.drain(at..end);
        }
        3 => {
            let start = below(other.len());
            let end = (start + below(64)).min(other.len());
            input.splice(at..at, other[start..end].iter().copied());
        }
        4 if input.len() >= at + 4 => {
            let value: [u8; 4] =
                [[0xff; 4], [0; 4], [0xff, 0xff, 0xff, 0x7f], [0, 0, 0, 0x80]][below(4)];
            input[at..at + 4].copy_from_slice(&value);
        }
        _ => input.truncate(at),
    }
}

/// Found by `mcap_file`: a zstd chunk whose data ends before its declared uncompressed size made
/// mcap's streaming decompression spin for ever; it is refused when the file is opened.
#[test]
fn an_mcap_chunk_shorter_than_declared_is_refused_not_spun_on() {
    use fisheye_depth::capture::replay::{McapSource, ReplayError, ReplayOptions};

    let path = repo_path("tests/fixtures/fuzz/mcap_file/zstd_chunk_shorter_than_declared.mcap");
    let error = McapSource::open(&path, &ReplayOptions::default()).expect_err("a corrupt chunk");
    assert!(
        matches!(&error, ReplayError::Mcap { path: found, .. } if found == &path),
        "{error}"
    );
    let message = fisheye_depth::errors::chain(&error).to_string();
    assert!(message.contains("zstd chunk"), "{message}");
}
