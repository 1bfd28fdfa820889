//! Replays of recordings written by the tests themselves: ASL / TUM VI folders, image
//! folders, raw Y8 streams, MCAP files, and every kind of bad input.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use fisheye_depth::capture::pacing::{Paced, Pacing};
use fisheye_depth::capture::replay::{
    open_replay, open_replay_detailed, ImageMessageError, ReplayCounters, ReplayError,
    ReplayFormat, ReplayOptions,
};
use fisheye_depth::capture::{FrameMeta, FrameSource, Next, SourceError};
use fisheye_depth::interop::{foxglove, ros2};

const WIDTH: u32 = 16;
const HEIGHT: u32 = 8;

fn pattern(seed: u32, width: u32, height: u32) -> Vec<u8> {
    (0..width * height)
        .map(|index| ((index * 13 + seed * 31) % 256) as u8)
        .collect()
}

fn save_gray_png(path: &Path, width: u32, height: u32, pixels: Vec<u8>) {
    image::GrayImage::from_raw(width, height, pixels)
        .unwrap()
        .save(path)
        .unwrap();
}

/// Writes `DIR/mav0/cam{index}/` with the given CSV text and 8-bit frames named `{t}.png`.
fn write_asl(root: &Path, camera: &str, csv_text: &str, frames: &[(u64, Vec<u8>)]) -> PathBuf {
    let camera_folder = root.join("mav0").join(camera);
    std::fs::create_dir_all(camera_folder.join("data")).unwrap();
    std::fs::write(camera_folder.join("data.csv"), csv_text).unwrap();
    for (timestamp_ns, pixels) in frames {
        save_gray_png(
            &camera_folder
                .join("data")
                .join(format!("{timestamp_ns}.png")),
            WIDTH,
            HEIGHT,
            pixels.clone(),
        );
    }
    camera_folder
}

/// A EuRoC-style `data.csv` for the timestamps: header, CRLF, stray spaces, blank tail.
fn euroc_csv(timestamps: &[u64]) -> String {
    let mut text = String::from("#timestamp [ns],filename\r\n");
    for timestamp_ns in timestamps {
        write!(text, "{timestamp_ns}, {timestamp_ns}.png \r\n").unwrap();
    }
    text.push_str("\r\n\r\n");
    text
}

fn asl_fixture(root: &Path, timestamps: &[u64]) -> Vec<(u64, Vec<u8>)> {
    let frames: Vec<(u64, Vec<u8>)> = timestamps
        .iter()
        .enumerate()
        .map(|(index, &timestamp_ns)| (timestamp_ns, pattern(index as u32, WIDTH, HEIGHT)))
        .collect();
    write_asl(root, "cam0", &euroc_csv(timestamps), &frames);
    frames
}

fn read_all(source: &mut dyn FrameSource) -> Result<Vec<(FrameMeta, Vec<u8>)>, SourceError> {
    let mut pixels = vec![0_u8; source.width() as usize * source.height() as usize];
    let mut frames = Vec::new();
    loop {
        match source.next_frame(&mut pixels)? {
            Next::Frame(meta) => frames.push((meta, pixels.clone())),
            Next::EndOfStream => return Ok(frames),
        }
    }
}

fn open_error(path: &Path, options: &ReplayOptions) -> ReplayError {
    match open_replay(path, options) {
        Ok(_) => panic!("{} opened, expected an error", path.display()),
        Err(error) => error,
    }
}

fn replay_error(error: SourceError) -> ReplayError {
    match error {
        SourceError::Replay(error) => *error,
        other => panic!("expected a replay error, got {other}"),
    }
}

const TIMESTAMPS: [u64; 3] = [
    1_403_636_579_763_555_584,
    1_403_636_579_813_555_456,
    1_403_636_579_863_555_584,
];

#[test]
fn asl_folder_round_trips_pixels_and_timestamps() {
    let dir = tempfile::tempdir().unwrap();
    let frames = asl_fixture(dir.path(), &TIMESTAMPS);
    let opened = open_replay_detailed(dir.path(), &ReplayOptions::default()).unwrap();
    assert_eq!(opened.format, ReplayFormat::Asl);
    assert!(opened.calibration.is_none());
    let mut source = opened.source;
    assert_eq!((source.width(), source.height()), (WIDTH, HEIGHT));
    let read = read_all(source.as_mut()).unwrap();
    assert_eq!(read.len(), 3);
    for (index, ((meta, pixels), (timestamp_ns, expected))) in read.iter().zip(&frames).enumerate()
    {
        assert_eq!(meta.sequence, index as u64);
        assert_eq!(meta.timestamp_ns, *timestamp_ns);
        assert_eq!(pixels, expected);
    }
    source.rewind().unwrap();
    assert_eq!(read_all(source.as_mut()).unwrap().len(), 3);
    assert_eq!(opened.counters.timestamps_backwards(), 0);
}

#[test]
fn tum_vi_folder_with_16_bit_pngs_is_scaled_to_8_bits() {
    let dir = tempfile::tempdir().unwrap();
    let camera_folder = dir
        .path()
        .join("dataset-room1_512_16")
        .join("mav0")
        .join("cam1");
    std::fs::create_dir_all(camera_folder.join("data")).unwrap();
    std::fs::write(
        camera_folder.join("data.csv"),
        "#timestamp [ns],filename\n1520530308199447626,1520530308199447626.png\n",
    )
    .unwrap();
    let expected = pattern(5, WIDTH, HEIGHT);
    // High byte carries the value, low byte noise that >> 8 must drop.
    let samples: Vec<u16> = expected
        .iter()
        .map(|&value| u16::from(value) << 8 | 0x5a)
        .collect();
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(WIDTH, HEIGHT, samples)
        .unwrap()
        .save(camera_folder.join("data").join("1520530308199447626.png"))
        .unwrap();
    let options = ReplayOptions {
        camera_index: 1,
        ..ReplayOptions::default()
    };
    let mut source = open_replay(&dir.path().join("dataset-room1_512_16"), &options).unwrap();
    let read = read_all(source.as_mut()).unwrap();
    assert_eq!(read.len(), 1);
    assert_eq!(read[0].0.timestamp_ns, 1_520_530_308_199_447_626);
    assert_eq!(read[0].1, expected);
}

#[test]
fn twelve_bit_samples_in_16_bit_pngs_scale_by_their_true_depth() {
    let dir = tempfile::tempdir().unwrap();
    let camera_folder = dir.path().join("mav0").join("cam0");
    std::fs::create_dir_all(camera_folder.join("data")).unwrap();
    std::fs::write(camera_folder.join("data.csv"), "0,a.png\n").unwrap();
    let expected = pattern(2, WIDTH, HEIGHT);
    let samples: Vec<u16> = expected
        .iter()
        .map(|&value| u16::from(value) << 4 | 0x7)
        .collect();
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(WIDTH, HEIGHT, samples)
        .unwrap()
        .save(camera_folder.join("data").join("a.png"))
        .unwrap();
    let options = ReplayOptions {
        sixteen_bit_depth: Some(12),
        ..ReplayOptions::default()
    };
    let mut source = open_replay(dir.path(), &options).unwrap();
    assert_eq!(read_all(source.as_mut()).unwrap()[0].1, expected);
}

#[test]
fn image_folder_is_sorted_by_name_and_timed_by_the_rate() {
    let dir = tempfile::tempdir().unwrap();
    let first = pattern(1, WIDTH, HEIGHT);
    let second = pattern(2, WIDTH, HEIGHT);
    // b.pgm written first on disk, a.png must still come first.
    image::GrayImage::from_raw(WIDTH, HEIGHT, second.clone())
        .unwrap()
        .save_with_format(dir.path().join("b.pgm"), image::ImageFormat::Pnm)
        .unwrap();
    save_gray_png(&dir.path().join("a.png"), WIDTH, HEIGHT, first.clone());
    std::fs::write(dir.path().join("notes.txt"), "not an image").unwrap();
    let options = ReplayOptions {
        rate_hz: 10.0,
        ..ReplayOptions::default()
    };
    let opened = open_replay_detailed(dir.path(), &options).unwrap();
    assert_eq!(opened.format, ReplayFormat::ImageFolder);
    let mut source = opened.source;
    let read = read_all(source.as_mut()).unwrap();
    assert_eq!(
        read.iter()
            .map(|(meta, _)| meta.timestamp_ns)
            .collect::<Vec<_>>(),
        [0, 100_000_000]
    );
    assert_eq!(read[0].1, first);
    assert_eq!(read[1].1, second);
}

#[test]
fn raw_stream_round_trips_and_names_the_truncation_offset() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("stream.y8");
    let frames: Vec<Vec<u8>> = (0..4).map(|seed| pattern(seed, WIDTH, HEIGHT)).collect();
    std::fs::write(&path, frames.concat()).unwrap();
    let options = ReplayOptions {
        frame_size: Some((WIDTH, HEIGHT)),
        rate_hz: 20.0,
        ..ReplayOptions::default()
    };
    let mut source = open_replay(&path, &options).unwrap();
    let read = read_all(source.as_mut()).unwrap();
    assert_eq!(
        read.iter()
            .map(|(_, pixels)| pixels.clone())
            .collect::<Vec<_>>(),
        frames
    );
    assert_eq!(read[3].0.timestamp_ns, 150_000_000);

    let mut truncated = frames.concat();
    truncated.truncate(truncated.len() - 10);
    let truncated_path = dir.path().join("cut.raw");
    std::fs::write(&truncated_path, &truncated).unwrap();
    let mut source = open_replay(&truncated_path, &options).unwrap();
    let mut pixels = vec![0; (WIDTH * HEIGHT) as usize];
    for _ in 0..3 {
        assert!(matches!(
            source.next_frame(&mut pixels).unwrap(),
            Next::Frame(_)
        ));
    }
    let error = replay_error(source.next_frame(&mut pixels).unwrap_err());
    let frame_bytes = u64::from(WIDTH * HEIGHT);
    match &error {
        ReplayError::TruncatedRaw {
            path,
            offset,
            found_bytes,
            ..
        } => {
            assert_eq!(path, &truncated_path);
            assert_eq!(*offset, 3 * frame_bytes);
            assert_eq!(*found_bytes, frame_bytes - 10);
        }
        other => panic!("{other}"),
    }
    assert!(error.to_string().contains("byte offset 384"), "{error}");

    let missing_size = open_error(&path, &ReplayOptions::default());
    assert!(
        matches!(
            missing_size,
            ReplayError::BadOption {
                option: "frame-size",
                ..
            }
        ),
        "{missing_size}"
    );
}

/// Writes an MCAP file with a ROS 2 CDR image topic (step > width), a Foxglove `RawImage`
/// topic (mono16), and a non-image topic. Returns the 8-bit frames written on each.
fn write_mcap(
    path: &Path,
    compression: Option<mcap::Compression>,
    use_chunks: bool,
) -> (Vec<Vec<u8>>, Vec<Vec<u8>>) {
    let file = BufWriter::new(std::fs::File::create(path).unwrap());
    let mut writer = mcap::WriteOptions::new()
        .compression(compression)
        .use_chunks(use_chunks)
        .create(file)
        .unwrap();
    let no_metadata = BTreeMap::new();
    let ros_schema = writer
        .add_schema("sensor_msgs/msg/Image", "ros2msg", b"uint32 height\n")
        .unwrap();
    let foxglove_schema = writer
        .add_schema("foxglove.RawImage", "protobuf", b"")
        .unwrap();
    let ros_channel = writer
        .add_channel(ros_schema, "/cam0/image_raw", "cdr", &no_metadata)
        .unwrap();
    let foxglove_channel = writer
        .add_channel(foxglove_schema, "/cam1/raw", "protobuf", &no_metadata)
        .unwrap();
    let imu_channel = writer.add_channel(0, "/imu", "json", &no_metadata).unwrap();
    let step = WIDTH + 4;
    let (mut ros_frames, mut foxglove_frames) = (Vec::new(), Vec::new());
    for index in 0..3_u32 {
        let stamp_ns = 1_700_000_000_000_000_000 + u64::from(index) * 50_000_000;
        let gray = pattern(index, WIDTH, HEIGHT);
        let mut padded = Vec::new();
        for row in gray.chunks(WIDTH as usize) {
            padded.extend_from_slice(row);
            padded.extend_from_slice(&[0xee; 4]);
        }
        let cdr = ros2::image(
            stamp_ns, "cam0", WIDTH, HEIGHT, "mono8", false, step, &padded,
        );
        let header = |channel_id| mcap::records::MessageHeader {
            channel_id,
            sequence: index,
            log_time: stamp_ns + 1_000,
            publish_time: stamp_ns + 1_000,
        };
        writer
            .write_to_known_channel(&header(ros_channel), &cdr)
            .unwrap();
        let gray16 = pattern(index + 10, WIDTH, HEIGHT);
        let samples: Vec<u8> = gray16
            .iter()
            .flat_map(|&value| (u16::from(value) << 8 | 0x33).to_le_bytes())
            .collect();
        let protobuf = foxglove::raw_image_bytes(
            stamp_ns + 7,
            "cam1",
            WIDTH,
            HEIGHT,
            "mono16",
            WIDTH * 2,
            &samples,
        );
        writer
            .write_to_known_channel(&header(foxglove_channel), &protobuf)
            .unwrap();
        writer
            .write_to_known_channel(&header(imu_channel), b"{}")
            .unwrap();
        ros_frames.push(gray);
        foxglove_frames.push(gray16);
    }
    writer.finish().unwrap();
    (ros_frames, foxglove_frames)
}

fn mcap_options(topic: &str) -> ReplayOptions {
    ReplayOptions {
        topic: Some(topic.to_owned()),
        ..ReplayOptions::default()
    }
}

#[test]
fn mcap_ros2_and_foxglove_images_replay_frame_exact() {
    let dir = tempfile::tempdir().unwrap();
    for (name, compression, use_chunks) in [
        ("zstd.mcap", Some(mcap::Compression::Zstd), true),
        ("plain.mcap", None, true),
        ("unchunked.mcap", None, false),
    ] {
        let path = dir.path().join(name);
        let (ros_frames, foxglove_frames) = write_mcap(&path, compression, use_chunks);
        let mut ros = open_replay(&path, &mcap_options("/cam0/image_raw")).unwrap();
        assert_eq!((ros.width(), ros.height()), (WIDTH, HEIGHT));
        let read = read_all(ros.as_mut()).unwrap();
        assert_eq!(
            read.iter()
                .map(|(_, pixels)| pixels.clone())
                .collect::<Vec<_>>(),
            ros_frames,
            "{name}"
        );
        assert_eq!(read[1].0.timestamp_ns, 1_700_000_000_050_000_000, "{name}");
        ros.rewind().unwrap();
        assert_eq!(read_all(ros.as_mut()).unwrap().len(), 3);

        let mut foxglove = open_replay(&path, &mcap_options("/cam1/raw")).unwrap();
        let read = read_all(foxglove.as_mut()).unwrap();
        assert_eq!(
            read.iter()
                .map(|(_, pixels)| pixels.clone())
                .collect::<Vec<_>>(),
            foxglove_frames,
            "{name}"
        );
        assert_eq!(read[0].0.timestamp_ns, 1_700_000_000_000_000_007, "{name}");
    }
}

#[test]
fn mcap_without_the_topic_lists_the_topics_it_has() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.mcap");
    write_mcap(&path, None, true);
    let error = open_error(&path, &mcap_options("/cam9"));
    let message = error.to_string();
    assert!(
        matches!(error, ReplayError::TopicMissing { .. }),
        "{message}"
    );
    for topic in ["/cam0/image_raw", "/cam1/raw", "/imu", "rec.mcap"] {
        assert!(message.contains(topic), "{message}");
    }
    // Two image topics: the replay will not guess.
    let error = open_error(&path, &ReplayOptions::default());
    assert!(
        matches!(error, ReplayError::TopicAmbiguous { .. }),
        "{error}"
    );
    let error = open_error(&path, &mcap_options("/imu"));
    assert!(matches!(error, ReplayError::TopicSchema { .. }), "{error}");
}

#[test]
fn mcap_message_whose_sizes_disagree_is_an_error_or_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let file = BufWriter::new(std::fs::File::create(&path).unwrap());
    let mut writer = mcap::Writer::new(file).unwrap();
    let schema = writer
        .add_schema("sensor_msgs/msg/Image", "ros2msg", b"")
        .unwrap();
    let channel = writer
        .add_channel(schema, "/cam", "cdr", &BTreeMap::new())
        .unwrap();
    let good = ros2::image(
        10,
        "c",
        WIDTH,
        HEIGHT,
        "mono8",
        false,
        WIDTH,
        &pattern(0, WIDTH, HEIGHT),
    );
    // Claims step * height bytes but holds one row fewer.
    let short = ros2::image(
        20,
        "c",
        WIDTH,
        HEIGHT,
        "mono8",
        false,
        WIDTH,
        &[1; (WIDTH * (HEIGHT - 1)) as usize],
    );
    let rgb: Vec<u8> = (0..WIDTH * HEIGHT)
        .flat_map(|_| [200_u8, 100, 50])
        .collect();
    let color = ros2::image(30, "c", WIDTH, HEIGHT, "rgb8", false, WIDTH * 3, &rgb);
    for (sequence, payload) in [&good, &short, &color].into_iter().enumerate() {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: sequence as u32,
            log_time: sequence as u64,
            publish_time: sequence as u64,
        };
        writer.write_to_known_channel(&header, payload).unwrap();
    }
    writer.finish().unwrap();

    let mut source = open_replay(&path, &ReplayOptions::default()).unwrap();
    let mut pixels = vec![0; (WIDTH * HEIGHT) as usize];
    assert!(matches!(
        source.next_frame(&mut pixels).unwrap(),
        Next::Frame(_)
    ));
    match replay_error(source.next_frame(&mut pixels).unwrap_err()) {
        ReplayError::BadMessage {
            topic,
            source: ImageMessageError::DataSize {
                expected, found, ..
            },
            ..
        } => {
            assert_eq!(topic, "/cam");
            assert_eq!(expected, u64::from(WIDTH * HEIGHT));
            assert_eq!(found, (WIDTH * (HEIGHT - 1)) as usize);
        }
        other => panic!("{other}"),
    }

    let options = ReplayOptions {
        skip_bad_frames: true,
        ..ReplayOptions::default()
    };
    let counters = Arc::clone(&options.counters);
    let mut source = open_replay(&path, &options).unwrap();
    let read = read_all(source.as_mut()).unwrap();
    assert_eq!(
        read.iter()
            .map(|(meta, _)| meta.sequence)
            .collect::<Vec<_>>(),
        [0, 2]
    );
    assert_eq!(counters.frames_skipped(), 1);
    assert_eq!(counters.frames_from_color(), 1);
    let expected_gray = fisheye_depth::capture::replay::image_message::luma(200, 100, 50);
    assert!(read[1].1.iter().all(|&value| value == expected_gray));
}

#[test]
fn missing_and_empty_folders_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothing-here");
    assert!(
        matches!(open_replay(&missing, &ReplayOptions::default()), Err(ReplayError::NotFound { path }) if path == missing)
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert!(matches!(
        open_replay(&empty, &ReplayOptions::default()),
        Err(ReplayError::Empty { .. })
    ));
    // A data.csv with a header only.
    write_asl(
        &dir.path().join("no-rows"),
        "cam0",
        "#timestamp [ns],filename\n",
        &[],
    );
    let error = open_error(&dir.path().join("no-rows"), &ReplayOptions::default());
    assert!(matches!(error, ReplayError::Empty { .. }), "{error}");
    assert!(error.to_string().contains("data.csv"), "{error}");
    // A folder with mav0/ but not the requested camera.
    let options = ReplayOptions {
        camera_index: 3,
        ..ReplayOptions::default()
    };
    let error = open_error(&dir.path().join("no-rows"), &options);
    assert!(error.to_string().contains("cam3"), "{error}");
}

#[test]
fn csv_rows_naming_missing_files_and_malformed_rows_name_their_line() {
    let dir = tempfile::tempdir().unwrap();
    let frames = vec![(1_u64, pattern(0, WIDTH, HEIGHT))];
    write_asl(
        dir.path(),
        "cam0",
        "#timestamp [ns],filename\n1,1.png\n2,2.png\n",
        &frames,
    );
    match open_error(dir.path(), &ReplayOptions::default()) {
        ReplayError::MissingImage {
            line, image_path, ..
        } => {
            assert_eq!(line, 3);
            assert!(image_path.ends_with("data/2.png"));
        }
        other => panic!("{other}"),
    }
    let options = ReplayOptions {
        skip_bad_frames: true,
        ..ReplayOptions::default()
    };
    let mut source = open_replay(dir.path(), &options).unwrap();
    assert_eq!(read_all(source.as_mut()).unwrap().len(), 1);
    assert_eq!(options.counters.frames_skipped(), 1);

    let malformed = tempfile::tempdir().unwrap();
    write_asl(
        malformed.path(),
        "cam0",
        "#timestamp [ns],filename\n1,1.png\n1.5e9,2.png\n",
        &frames,
    );
    match open_error(malformed.path(), &ReplayOptions::default()) {
        ReplayError::CsvRow {
            path, line, found, ..
        } => {
            assert_eq!(line, 3);
            assert!(path.ends_with("mav0/cam0/data.csv"));
            assert_eq!(found, "1.5e9,2.png");
        }
        other => panic!("{other}"),
    }
}

#[test]
fn truncated_and_unreadable_images_are_errors_or_skipped() {
    let dir = tempfile::tempdir().unwrap();
    asl_fixture(dir.path(), &TIMESTAMPS);
    let data = dir.path().join("mav0").join("cam0").join("data");
    let middle = data.join(format!("{}.png", TIMESTAMPS[1]));
    let bytes = std::fs::read(&middle).unwrap();
    std::fs::write(&middle, &bytes[..bytes.len() / 2]).unwrap();
    let mut source = open_replay(dir.path(), &ReplayOptions::default()).unwrap();
    let mut pixels = vec![0; (WIDTH * HEIGHT) as usize];
    assert!(matches!(
        source.next_frame(&mut pixels).unwrap(),
        Next::Frame(_)
    ));
    match replay_error(source.next_frame(&mut pixels).unwrap_err()) {
        ReplayError::ImageDecode { path, .. } => assert_eq!(path, middle),
        other => panic!("{other}"),
    }

    let options = ReplayOptions {
        skip_bad_frames: true,
        ..ReplayOptions::default()
    };
    let mut source = open_replay(dir.path(), &options).unwrap();
    let read = read_all(source.as_mut()).unwrap();
    assert_eq!(
        read.iter()
            .map(|(meta, _)| meta.sequence)
            .collect::<Vec<_>>(),
        [0, 2]
    );
    assert_eq!(options.counters.frames_skipped(), 1);

    // Not an image at all, first in the list: the size cannot even be read.
    std::fs::write(
        data.join(format!("{}.png", TIMESTAMPS[0])),
        b"GIF89a garbage",
    )
    .unwrap();
    let error = open_error(dir.path(), &ReplayOptions::default());
    assert!(matches!(error, ReplayError::ImageDecode { .. }), "{error}");
}

#[test]
fn a_resolution_other_than_the_camera_names_both_sizes() {
    let dir = tempfile::tempdir().unwrap();
    asl_fixture(dir.path(), &TIMESTAMPS);
    let options = ReplayOptions {
        frame_size: Some((640, 400)),
        ..ReplayOptions::default()
    };
    let mut source = open_replay(dir.path(), &options).unwrap();
    let mut pixels = vec![0; 640 * 400];
    let error = replay_error(source.next_frame(&mut pixels).unwrap_err());
    assert!(matches!(
        error,
        ReplayError::Resolution {
            expected_width: 640,
            expected_height: 400,
            found_width: WIDTH,
            found_height: HEIGHT,
            ..
        }
    ));
    let message = error.to_string();
    assert!(
        message.contains("16x8") && message.contains("640x400"),
        "{message}"
    );

    // A frame of another size in the middle of a recording.
    let odd = dir
        .path()
        .join("mav0")
        .join("cam0")
        .join("data")
        .join(format!("{}.png", TIMESTAMPS[2]));
    save_gray_png(&odd, WIDTH * 2, HEIGHT, pattern(0, WIDTH * 2, HEIGHT));
    let mut source = open_replay(dir.path(), &ReplayOptions::default()).unwrap();
    let error = replay_error(read_all(source.as_mut()).unwrap_err());
    assert!(
        matches!(
            error,
            ReplayError::Resolution {
                found_width: 32,
                ..
            }
        ),
        "{error}"
    );
}

#[test]
fn rgb_images_become_gray_and_are_counted() {
    let dir = tempfile::tempdir().unwrap();
    let camera_folder = write_asl(dir.path(), "cam0", "5,rgb.png\n", &[]);
    let rgb: Vec<u8> = (0..WIDTH * HEIGHT)
        .flat_map(|index| [index as u8, 128, 255 - index as u8])
        .collect();
    image::RgbImage::from_raw(WIDTH, HEIGHT, rgb.clone())
        .unwrap()
        .save(camera_folder.join("data").join("rgb.png"))
        .unwrap();
    let options = ReplayOptions::default();
    let mut source = open_replay(dir.path(), &options).unwrap();
    let read = read_all(source.as_mut()).unwrap();
    let luma = fisheye_depth::capture::replay::image_message::luma;
    let expected: Vec<u8> = rgb
        .chunks(3)
        .map(|pixel| luma(pixel[0], pixel[1], pixel[2]))
        .collect();
    assert_eq!(read[0].1, expected);
    assert_eq!(options.counters.frames_from_color(), 1);
}

#[test]
fn timestamps_that_go_backwards_are_counted() {
    let dir = tempfile::tempdir().unwrap();
    let counters = Arc::new(ReplayCounters::default());
    asl_fixture(dir.path(), &[30, 10, 20, 5]);
    let options = ReplayOptions {
        counters: Arc::clone(&counters),
        ..ReplayOptions::default()
    };
    let mut source = open_replay(dir.path(), &options).unwrap();
    let read = read_all(source.as_mut()).unwrap();
    assert_eq!(
        read.iter()
            .map(|(meta, _)| meta.timestamp_ns)
            .collect::<Vec<_>>(),
        [30, 10, 20, 5]
    );
    assert_eq!(counters.timestamps_backwards(), 2);
}

#[test]
fn an_explicit_format_overrides_detection() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frames.bin");
    std::fs::write(&path, pattern(0, WIDTH, HEIGHT)).unwrap();
    assert!(matches!(
        open_replay(&path, &ReplayOptions::default()),
        Err(ReplayError::UnknownFormat { .. })
    ));
    let options = ReplayOptions {
        format: Some(ReplayFormat::RawY8),
        frame_size: Some((WIDTH, HEIGHT)),
        ..ReplayOptions::default()
    };
    let mut source = open_replay(&path, &options).unwrap();
    assert_eq!(read_all(source.as_mut()).unwrap().len(), 1);
}

#[test]
fn a_boxed_replay_loops_under_pacing() {
    let dir = tempfile::tempdir().unwrap();
    asl_fixture(dir.path(), &TIMESTAMPS);
    let source = open_replay(dir.path(), &ReplayOptions::default()).unwrap();
    let mut paced = Paced::new(source, "max-loop".parse::<Pacing>().unwrap());
    let mut pixels = vec![0; (WIDTH * HEIGHT) as usize];
    let mut previous = None;
    for expected_sequence in 0..7 {
        let Next::Frame(meta) = paced.next_frame(&mut pixels).unwrap() else {
            panic!("loop ended")
        };
        assert_eq!(meta.sequence, expected_sequence);
        if let Some(previous) = previous {
            assert!(meta.timestamp_ns > previous);
        }
        previous = Some(meta.timestamp_ns);
    }
}

#[test]
fn asl_folder_exposes_its_sensor_yaml_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let camera_folder = write_asl(
        dir.path(),
        "cam0",
        "1,1.png\n",
        &[(1, pattern(0, WIDTH, HEIGHT))],
    );
    std::fs::write(
        camera_folder.join("sensor.yaml"),
        "sensor_type: camera\ncomment: test\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, \
         0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\nrate_hz: 20\nresolution: [16, 8]\ncamera_model: pinhole\n\
         intrinsics: [5.0, 5.0, 8.0, 4.0]\ndistortion_model: equidistant\ndistortion_coefficients: [0.01, 0.0, 0.0, 0.0]\n",
    )
    .unwrap();
    let opened = open_replay_detailed(dir.path(), &ReplayOptions::default()).unwrap();
    let rig = opened.calibration.expect("calibration read");
    assert_eq!(rig.cameras[0].model.width(), WIDTH);
    assert_eq!(rig.cameras[0].model.height(), HEIGHT);
}

#[test]
fn replay_flags_on_the_command_line_pick_the_camera_folder_and_check_the_rate() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("rec");
    let binary = || crate::common::binary();
    let status = binary()
        .args(["synth", "--frames", "2", "--out"])
        .arg(&recording)
        .status()
        .unwrap();
    assert!(status.success());
    // A recording whose only camera folder is cam1 (the right camera of a stereo rig).
    std::fs::rename(recording.join("mav0/cam0"), recording.join("mav0/cam1")).unwrap();
    let infer = |out: &str, extra: &[&str]| {
        binary()
            .args(["infer", "--save", "depth", "--frames", "2", "--source"])
            .arg(&recording)
            .arg("--out")
            .arg(dir.path().join(out))
            .arg("--model")
            .arg(crate::common::tiny_model())
            .args(extra)
            .output()
            .unwrap()
    };
    let output = infer("right", &["--asl-camera", "cam1"]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let written = std::fs::read_dir(dir.path().join("right/depth"))
        .unwrap()
        .count();
    assert_eq!(written, 2);
    // Without the flag the replay looks for cam0 and says so.
    let output = infer("left", &[]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("cam0"), "{stderr}");
    let output = infer("bad", &["--asl-camera", "left"]);
    assert!(!output.status.success());
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("cam0` .. `cam63"),
        "a camera folder is named camN"
    );
}

#[test]
fn a_stereo_recording_in_the_config_replays_as_two_cameras() {
    use std::process::Stdio;
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("rec");
    let binary = crate::common::binary;
    let status = binary()
        .args(["synth", "--stereo", "--frames", "3", "--out"])
        .arg(&recording)
        .status()
        .unwrap();
    assert!(status.success());
    // Each camera: its calibration and its camera folder of the one recording.
    let camera = |name: &str, folder: &str| {
        format!(
            "[[camera]]\nname = \"{name}\"\ncalibration-file = \"rec/mav0/{folder}/sensor.yaml\"\n\
             [camera.source]\nrecording = \"rec/mav0\"\nasl-camera = \"{folder}\"\n"
        )
    };
    let config = dir.path().join("stereo.toml");
    let model = crate::common::tiny_model();
    std::fs::write(
        &config,
        camera("left", "cam0")
            + &camera("right", "cam1")
            + &format!("[model]\npath = {:?}\n", model.display().to_string()),
    )
    .unwrap();
    let prefix = crate::common::unique_prefix("replay-stereo");
    let mut daemon = binary()
        .args(["run", "--prefix", &prefix, "--loop", "--config"])
        .arg(&config)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let echo = |camera: &str| {
        binary()
            .args(["echo", camera, "frame", "--prefix", &prefix, "--json"])
            .args(["--count", "2", "--idle-timeout-s", "60"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap()
    };
    let (left, right) = (echo("left"), echo("right"));
    let (left, right) = (
        left.wait_with_output().unwrap(),
        right.wait_with_output().unwrap(),
    );
    crate::common::signal(&daemon, "-TERM");
    assert!(daemon.wait().unwrap().success());
    // The recording's own timestamps, as data.csv has them.
    let csv = std::fs::read_to_string(recording.join("mav0/cam1/data.csv")).unwrap();
    let recorded: Vec<u64> = csv
        .lines()
        .filter(|line| !line.starts_with('#'))
        .filter_map(|line| line.split(',').next()?.trim().parse().ok())
        .collect();
    assert_eq!(recorded.len(), 3, "{csv}");
    for output in [&left, &right] {
        assert!(output.status.success(), "echo failed");
        let objects: Vec<serde_json::Value> = String::from_utf8_lossy(&output.stdout)
            .lines()
            .map(|line| serde_json::from_str(line).unwrap())
            .collect();
        assert_eq!(objects.len(), 2);
        for object in objects {
            assert_eq!(
                (object["width"].as_u64(), object["height"].as_u64()),
                (Some(640), Some(400))
            );
            let source = object["source_timestamp_ns"].as_u64().unwrap();
            // A looped replay continues the recording's clock past its end by its period.
            assert!(source >= recorded[0], "{object}");
            if source <= recorded[2] {
                assert!(recorded.contains(&source), "{object} not in {recorded:?}");
            }
        }
    }
}
