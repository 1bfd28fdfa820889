//! What each fuzz target in `fuzz/` exercises, one function per target. The libFuzzer targets
//! call these, and so does the integration test that replays every committed corpus file on the
//! stable toolchain, so both run the same code.
//!
//! Each function takes arbitrary bytes. A parser may refuse them with an error; it must never
//! panic, hang, or allocate from an unchecked size. The functions assert the invariants a parser
//! promises for what it accepts, so a broken promise shows up as a crash.

use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use fisheye_depth_wire::{
    validate, Calibration, CloudHeader, DepthHeader, FrameHeader, PointFormat, ScaleInfo,
    MAX_DIMENSION,
};

use crate::capture::replay::{
    decode_foxglove_raw_image, decode_ros2_image, parse_data_csv, McapSource, RawY8Source,
    ReplayOptions,
};
use crate::capture::{FrameSource, Next};
use crate::config::Config;

/// A fuzz entry point: bytes in, a panic only for a broken invariant.
pub type Target = fn(&[u8]);

/// Every target by the name of its binary in `fuzz/Cargo.toml` and its corpus folder.
pub const TARGETS: [(&str, Target); 8] = [
    ("data_csv", data_csv),
    ("image_message", image_message),
    ("raw_stream", raw_stream),
    ("calibration_yaml", calibration_yaml),
    ("config_toml", config_toml),
    ("npy", npy),
    ("wire_headers", wire_headers),
    ("mcap_file", mcap_file),
];

/// Frames read from one replayed input at most; a whole file replays twice within this.
const MAX_FRAMES_READ: usize = 4096;

/// An ASL/EuRoC `data.csv`; every row it accepts names a file.
///
/// # Panics
/// When an accepted row has an empty file name.
pub fn data_csv(data: &[u8]) {
    if let Ok(rows) = parse_data_csv(data) {
        for row in rows {
            assert!(!row.file_name.is_empty());
        }
    }
}

/// The first byte picks the decoder (even: ROS 2 CDR, odd: `foxglove.RawImage` protobuf) and,
/// in its upper bits, the 16-bit shift; a message that decodes converts to gray in bounds.
///
/// # Panics
/// When a decoded message cannot be written into a buffer of its own size.
pub fn image_message(data: &[u8]) {
    let Some((&selector, payload)) = data.split_first() else {
        return;
    };
    let decoded = if selector % 2 == 0 {
        decode_ros2_image(payload)
    } else {
        decode_foxglove_raw_image(payload)
    };
    if let Ok(message) = decoded {
        // The decoder checked the sizes against the payload, so this is at most its length.
        let mut gray = vec![0_u8; message.width as usize * message.height as usize];
        let written = message.write_gray(&mut gray, u32::from(selector >> 1) % 9);
        assert!(written.is_ok(), "{written:?}");
    }
}

/// The first two bytes give a small frame size; the rest is a raw Y8 stream, replayed to its end
/// (or its truncation error), rewound and replayed again.
pub fn raw_stream(data: &[u8]) {
    let Some((&[width, height], stream)) = data.split_first_chunk::<2>() else {
        return;
    };
    let options = ReplayOptions {
        frame_size: Some((u32::from(width), u32::from(height))),
        ..ReplayOptions::default()
    };
    let Ok(mut source) =
        RawY8Source::from_reader(Cursor::new(stream), Path::new("fuzz.raw"), &options)
    else {
        return;
    };
    let mut pixels = vec![0_u8; usize::from(width) * usize::from(height)];
    replay_twice(&mut source, &mut pixels);
}

/// Reads frames to the end (or the first error), rewinds, and reads again.
fn replay_twice(source: &mut dyn FrameSource, pixels: &mut [u8]) {
    let mut frames_read = 0;
    for _ in 0..2 {
        while let Ok(Next::Frame(_)) = source.next_frame(pixels) {
            frames_read += 1;
            if frames_read >= MAX_FRAMES_READ {
                return;
            }
        }
        if source.rewind().is_err() {
            return;
        }
    }
}

/// Text as a calibration file under names of every format family: the format comes from the
/// content alone, so every name detects the same one; parsing gives an error or cameras with a
/// valid range.
///
/// # Panics
/// When two names detect different formats, or a parsed camera has no valid range of
/// incidence angles.
pub fn calibration_yaml(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let names = [
        "sensor.yaml",
        "calibration.json",
        "calibration.TOML",
        "calibration",
    ];
    let detected = names.map(|name| crate::calibration::detect(&fuzz_path(name), text).ok());
    assert!(
        detected.iter().all(|format| *format == detected[0]),
        "the file name changed the detected format: {detected:?}"
    );
    let path = fuzz_path(names[0]);
    if let Some(format) = detected[0] {
        if let Ok(rig) = crate::calibration::parse(&path, text, format) {
            assert!(!rig.cameras.is_empty());
            for camera in rig.cameras {
                assert!(camera.model.theta_max() > 0.0);
            }
        }
    }
}

/// Text as a config file in `fuzz/` (relative calibration files resolve against the
/// repository's own fixtures): an error or a config with valid cameras.
///
/// # Panics
/// When an accepted config has no camera, two cameras of one name, or a camera without a
/// valid range.
pub fn config_toml(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = Config::parse(text, &fuzz_path("config.toml")) {
        assert!(!config.cameras.is_empty());
        for (index, camera) in config.cameras.iter().enumerate() {
            assert!(camera.model.theta_max() > 0.0);
            assert!(config.cameras[..index]
                .iter()
                .all(|other| other.name != camera.name));
        }
    }
}

/// Bytes as a `.npy` file: an error, or an array whose values fill its shape and that encodes
/// back to the same array.
///
/// # Panics
/// When a decoded array does not fill its shape or does not round-trip.
pub fn npy(data: &[u8]) {
    let path = Path::new("fuzz.npy");
    let Ok((shape, values)) = crate::npy::decode_f32(data, data.len() as u64, path) else {
        return;
    };
    assert_eq!(shape.iter().product::<usize>(), values.len());
    assert!(values.len() <= crate::npy::MAX_ELEMENTS);
    let encoded = crate::npy::encode_f32(&shape, &values);
    let again = crate::npy::decode_f32(encoded.as_slice(), encoded.len() as u64, path);
    let Ok((shape_again, values_again)) = again else {
        panic!("an encoded array does not decode: {again:?}");
    };
    assert_eq!(shape_again, shape);
    assert!(values_again
        .iter()
        .zip(&values)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
}

/// Little-endian fields read one after another; past the end every field reads as zero.
struct FieldReader<'a> {
    bytes: &'a [u8],
}

impl FieldReader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut field = [0_u8; N];
        let count = N.min(self.bytes.len());
        field[..count].copy_from_slice(&self.bytes[..count]);
        self.bytes = &self.bytes[count..];
        field
    }

    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }

    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }

    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.take())
    }

    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
}

/// The first byte picks the message (frame, depth, cloud, calibration), the next four give the
/// payload length in elements, the rest fill the header field by field in declaration order.
/// A header that validates must make every index a reader computes from it fall inside the
/// payload.
///
/// # Panics
/// When a header validates although its sizes do not match the payload.
pub fn wire_headers(data: &[u8]) {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let mut fields = FieldReader { bytes: rest };
    let payload_len = fields.u32() as usize;
    let max = MAX_DIMENSION as usize;
    match selector % 4 {
        0 => {
            let header = frame_header(&mut fields);
            if validate(&header, payload_len).is_ok() {
                let (width, height) = (header.width as usize, header.height as usize);
                let stride = header.stride_bytes as usize;
                assert!((1..=max).contains(&width) && (1..=max).contains(&height));
                assert!(header.pixel_format().is_some());
                // The last pixel of the last row.
                assert!(stride >= width && (height - 1) * stride + width <= payload_len);
            }
        }
        1 => {
            let header = depth_header(&mut fields);
            let _ = header.model_id();
            if validate(&header, payload_len).is_ok() {
                assert!(header.depth_kind().is_some());
                assert_eq!(header.width as usize * header.height as usize, payload_len);
            }
        }
        2 => {
            let header = cloud_header(&mut fields);
            let _ = header.model_id();
            if validate(&header, payload_len).is_ok() {
                let floats = header
                    .point_format()
                    .map_or(0, PointFormat::floats_per_point);
                let (columns, rows) = (header.columns as usize, header.rows as usize);
                assert!(floats > 0 && header.depth_kind().is_some());
                assert_eq!(columns * rows * floats, payload_len);
                // Every sampled pixel has its point in the payload.
                let stride = header.stride as usize;
                let last_column = (header.width as usize - 1) / stride;
                let last_row = (header.height as usize - 1) / stride;
                assert!((last_row * columns + last_column + 1) * floats <= payload_len);
            }
        }
        _ => {
            let calibration = calibration_message(&mut fields);
            let _ = calibration.camera_name();
            if calibration.validate().is_ok() {
                assert!((1..=MAX_DIMENSION).contains(&calibration.width));
                assert!((1..=MAX_DIMENSION).contains(&calibration.height));
            }
        }
    }
}

fn frame_header(fields: &mut FieldReader<'_>) -> FrameHeader {
    FrameHeader {
        wire_version: fields.u32(),
        pixel_format: fields.u32(),
        sequence: fields.u64(),
        capture_timestamp_monotonic_ns: fields.u64(),
        capture_timestamp_realtime_ns: fields.u64(),
        source_timestamp_ns: fields.u64(),
        exposure_us: fields.u32(),
        gain: fields.f32(),
        width: fields.u32(),
        height: fields.u32(),
        stride_bytes: fields.u32(),
        reserved: fields.u32(),
    }
}

fn depth_header(fields: &mut FieldReader<'_>) -> DepthHeader {
    DepthHeader {
        wire_version: fields.u32(),
        depth_kind: fields.u32(),
        sequence: fields.u64(),
        frame_sequence: fields.u64(),
        capture_timestamp_monotonic_ns: fields.u64(),
        capture_timestamp_realtime_ns: fields.u64(),
        source_timestamp_ns: fields.u64(),
        exposure_us: fields.u32(),
        gain: fields.f32(),
        width: fields.u32(),
        height: fields.u32(),
        scale_units_per_m: fields.f32(),
        non_finite_outputs: fields.u32(),
        model_id: fields.take(),
        capture_to_inference_start_ns: fields.u64(),
        inference_ns: fields.u64(),
        postprocess_ns: fields.u64(),
        scale: scale_info(fields),
    }
}

fn cloud_header(fields: &mut FieldReader<'_>) -> CloudHeader {
    CloudHeader {
        wire_version: fields.u32(),
        depth_kind: fields.u32(),
        sequence: fields.u64(),
        frame_sequence: fields.u64(),
        capture_timestamp_monotonic_ns: fields.u64(),
        capture_timestamp_realtime_ns: fields.u64(),
        source_timestamp_ns: fields.u64(),
        exposure_us: fields.u32(),
        gain: fields.f32(),
        width: fields.u32(),
        height: fields.u32(),
        scale_units_per_m: fields.f32(),
        stride: fields.u32(),
        columns: fields.u32(),
        rows: fields.u32(),
        point_format: fields.u32(),
        reserved: fields.u32(),
        model_id: fields.take(),
        capture_to_inference_start_ns: fields.u64(),
        inference_ns: fields.u64(),
        postprocess_ns: fields.u64(),
        scale: scale_info(fields),
    }
}

fn scale_info(fields: &mut FieldReader<'_>) -> ScaleInfo {
    ScaleInfo {
        source: fields.u32(),
        flags: fields.u32(),
        factor: fields.f32(),
        confidence: fields.f32(),
        log_sigma: fields.f32(),
        points: fields.u32(),
        age_ns: fields.u64(),
    }
}

fn calibration_message(fields: &mut FieldReader<'_>) -> Calibration {
    Calibration {
        wire_version: fields.u32(),
        width: fields.u32(),
        height: fields.u32(),
        reserved: fields.u32(),
        camera_name: fields.take(),
        fx_px: fields.f64(),
        fy_px: fields.f64(),
        cx_px: fields.f64(),
        cy_px: fields.f64(),
        k: std::array::from_fn(|_| fields.f64()),
        theta_max_rad: fields.f64(),
        body_from_camera: std::array::from_fn(|_| fields.f64()),
    }
}

/// Bytes as a whole MCAP file: opened (summary or linear scan, topic choice, first frame size)
/// and every frame of its image topic read, with bad frames skipped, twice over.
pub fn mcap_file(data: &[u8]) {
    let Some(scratch) = ScratchFile::write(data, "mcap") else {
        return;
    };
    let options = ReplayOptions {
        skip_bad_frames: true,
        ..ReplayOptions::default()
    };
    let Ok(mut source) = McapSource::open(&scratch.path, &options) else {
        return;
    };
    // The size comes from a decoded message, which the payload holds, so it fits the file.
    let mut pixels = vec![0_u8; source.width() as usize * source.height() as usize];
    replay_twice(&mut source, &mut pixels);
}

/// A file in the temporary folder, unique to this process and call, removed on drop.
struct ScratchFile {
    path: PathBuf,
}

impl ScratchFile {
    fn write(data: &[u8], extension: &str) -> Option<Self> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let path = std::env::temp_dir().join(format!(
            "fisheye-depth-fuzz-{}-{}.{extension}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::write(&path, data).ok()?;
        Some(Self { path })
    }
}

impl Drop for ScratchFile {
    fn drop(&mut self) {
        // Best effort: a leftover file in the temporary folder harms nothing.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// A file name in the repository's `fuzz/` folder, so that relative paths in a config resolve
/// against the repository (`../tests/fixtures/...`) wherever the fuzzer runs (this crate lies in
/// `crates/fisheye-depth` of the repository).
fn fuzz_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz")
        .join(name)
}
