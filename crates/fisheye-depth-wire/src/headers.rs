//! The `#[repr(C)]` message types. Every padding byte is an explicit `reserved` field, so a filled
//! header has defined bytes (pinned by the golden-bytes tests) and C/Python mirrors are plain.
//! Enums travel as `u32` (an unknown value read from shared memory must not be undefined
//! behaviour); the typed accessors return `None` for a value this version does not know.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::{DepthKind, ScaleSource, WIRE_VERSION};

/// Length of the NUL-padded model identifier in depth and cloud headers.
pub const MODEL_ID_LEN: usize = 32;
/// Length of the NUL-padded camera name in the calibration message.
pub const CAMERA_NAME_LEN: usize = 16;

/// Pixel format of a frame payload.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum PixelFormat {
    /// One byte per pixel, rows `stride_bytes` apart.
    #[default]
    Gray8 = 0,
}

impl PixelFormat {
    pub fn from_wire(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::Gray8),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Gray8 => "gray8",
        }
    }

    pub fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Gray8 => 1,
        }
    }
}

/// Format of a cloud point.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum PointFormat {
    /// Three `f32` (x, y, z) in metres in the camera frame per point; NaN for an invalid pixel.
    #[default]
    XyzF32 = 0,
}

impl PointFormat {
    pub fn from_wire(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::XyzF32),
            _ => None,
        }
    }

    pub fn floats_per_point(self) -> usize {
        match self {
            Self::XyzF32 => 3,
        }
    }
}

/// User header of a camera frame; the payload is `[u8]` of `stride_bytes * height` bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("fisheye_depth_FrameHeader_v4")]
pub struct FrameHeader {
    pub wire_version: u32,
    /// [`PixelFormat`] as `u32`.
    pub pixel_format: u32,
    /// Per-service message counter, stamped by the publisher (+1 per frame); a gap means this
    /// subscriber lost frames.
    pub sequence: u64,
    /// CLOCK_MONOTONIC at exposure, for latency and ordering.
    pub capture_timestamp_monotonic_ns: u64,
    /// CLOCK_REALTIME at exposure (the same instant as the monotonic stamp), to line up with
    /// other devices.
    pub capture_timestamp_realtime_ns: u64,
    /// The source's own timestamp of the frame: a recording's time (its file's clock), a V4L2
    /// driver's buffer stamp, the synthetic camera's clock; 0 when the source has none.
    pub source_timestamp_ns: u64,
    pub exposure_us: u32,
    /// Analogue gain; NaN when the source does not know.
    pub gain: f32,
    pub width: u32,
    pub height: u32,
    pub stride_bytes: u32,
    pub reserved: u32,
}

impl Default for FrameHeader {
    fn default() -> Self {
        Self {
            wire_version: WIRE_VERSION,
            pixel_format: PixelFormat::Gray8 as u32,
            sequence: 0,
            capture_timestamp_monotonic_ns: 0,
            capture_timestamp_realtime_ns: 0,
            source_timestamp_ns: 0,
            exposure_us: 0,
            gain: f32::NAN,
            width: 0,
            height: 0,
            stride_bytes: 0,
            reserved: 0,
        }
    }
}

impl FrameHeader {
    pub fn pixel_format(&self) -> Option<PixelFormat> {
        PixelFormat::from_wire(self.pixel_format)
    }
}

/// Where the metric scale of a depth map or cloud comes from and how sure it is. The same 32 bytes
/// end [`DepthHeader`] and [`CloudHeader`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("fisheye_depth_ScaleInfo_v4")]
pub struct ScaleInfo {
    /// [`ScaleSource`] as `u32`.
    pub source: u32,
    /// [`ScaleInfo::STALE`] and nothing else yet; unknown bits are ignored.
    pub flags: u32,
    /// Metric depth = `factor` x the student's depth. Already applied to the payload when
    /// `source` is not none (then the header's `scale_units_per_m` is 1); 1 when none.
    pub factor: f32,
    /// 0..1: how clearly the measurement behind `factor` stood out from its rivals.
    pub confidence: f32,
    /// Standard deviation of ln(`factor`): about the relative error of the metric depth.
    pub log_sigma: f32,
    /// Sample points behind the measurement.
    pub points: u32,
    /// Capture time of this frame less that of the frame whose measurement was last accepted
    /// (0: this frame's own).
    pub age_ns: u64,
}

impl ScaleInfo {
    /// Flag: this frame gave no accepted measurement (its partner frame was missing, late or
    /// unsure); `factor` is the last good scale, carried over.
    pub const STALE: u32 = 1;

    pub fn source(&self) -> Option<ScaleSource> {
        ScaleSource::from_wire(self.source)
    }

    pub fn is_stale(&self) -> bool {
        self.flags & Self::STALE != 0
    }
}

impl Default for ScaleInfo {
    fn default() -> Self {
        Self {
            source: ScaleSource::None as u32,
            flags: 0,
            factor: 1.0,
            confidence: 0.0,
            log_sigma: 0.0,
            points: 0,
            age_ns: 0,
        }
    }
}

/// User header of a depth map; the payload is `[f32]` of `width * height` values, row-major.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("fisheye_depth_DepthHeader_v4")]
pub struct DepthHeader {
    pub wire_version: u32,
    /// [`DepthKind`] as `u32`.
    pub depth_kind: u32,
    /// Per-service message counter, stamped by the publisher (+1 per message); a gap means this
    /// subscriber lost messages.
    pub sequence: u64,
    /// The [`FrameHeader::sequence`] of the frame this was inferred from; gaps here are frames the
    /// service skipped, not losses.
    pub frame_sequence: u64,
    pub capture_timestamp_monotonic_ns: u64,
    pub capture_timestamp_realtime_ns: u64,
    /// [`FrameHeader::source_timestamp_ns`] of the source frame.
    pub source_timestamp_ns: u64,
    pub exposure_us: u32,
    pub gain: f32,
    pub width: u32,
    pub height: u32,
    /// Depth units per metre (1.0: metres, the scale known: see `scale`); 0 when the scale is
    /// unknown (relative depth).
    pub scale_units_per_m: f32,
    /// Network outputs of this map that were NaN or infinite (their pixels are NaN); saturates
    /// at `u32::MAX`. Version 2 had a reserved 0 here.
    pub non_finite_outputs: u32,
    /// Model identifier, UTF-8, NUL-padded.
    pub model_id: [u8; MODEL_ID_LEN],
    pub capture_to_inference_start_ns: u64,
    pub inference_ns: u64,
    /// After the network up to this depth map's send: postprocess, the stereo scale, the grid
    /// kept for the cloud (which is made after the depth map is sent).
    pub postprocess_ns: u64,
    /// The metric scale (version 4).
    pub scale: ScaleInfo,
}

impl Default for DepthHeader {
    fn default() -> Self {
        Self {
            wire_version: WIRE_VERSION,
            depth_kind: DepthKind::Z as u32,
            sequence: 0,
            frame_sequence: 0,
            capture_timestamp_monotonic_ns: 0,
            capture_timestamp_realtime_ns: 0,
            source_timestamp_ns: 0,
            exposure_us: 0,
            gain: f32::NAN,
            width: 0,
            height: 0,
            scale_units_per_m: 0.0,
            non_finite_outputs: 0,
            model_id: [0; MODEL_ID_LEN],
            capture_to_inference_start_ns: 0,
            inference_ns: 0,
            postprocess_ns: 0,
            scale: ScaleInfo::default(),
        }
    }
}

impl DepthHeader {
    pub fn depth_kind(&self) -> Option<DepthKind> {
        DepthKind::from_wire(self.depth_kind)
    }

    pub fn model_id(&self) -> &str {
        fixed_str(&self.model_id)
    }

    /// Stores `model_id`, truncated at a character boundary to fit.
    pub fn set_model_id(&mut self, model_id: &str) {
        self.model_id = fixed_bytes(model_id);
    }
}

/// User header of a point cloud; the payload is `[f32]` of `columns * rows * 3` values (xyz per
/// point, row-major), one point per `stride`-th pixel in both directions.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("fisheye_depth_CloudHeader_v4")]
pub struct CloudHeader {
    pub wire_version: u32,
    pub depth_kind: u32,
    /// Per-service message counter, stamped by the publisher.
    pub sequence: u64,
    /// The [`FrameHeader::sequence`] of the frame this was made from.
    pub frame_sequence: u64,
    pub capture_timestamp_monotonic_ns: u64,
    pub capture_timestamp_realtime_ns: u64,
    /// [`FrameHeader::source_timestamp_ns`] of the source frame.
    pub source_timestamp_ns: u64,
    pub exposure_us: u32,
    pub gain: f32,
    /// Size of the depth map the cloud was made from.
    pub width: u32,
    pub height: u32,
    pub scale_units_per_m: f32,
    /// Decimation: one point every `stride` pixels in x and y (1 = every pixel).
    pub stride: u32,
    pub columns: u32,
    pub rows: u32,
    /// [`PointFormat`] as `u32`.
    pub point_format: u32,
    pub reserved: u32,
    pub model_id: [u8; MODEL_ID_LEN],
    pub capture_to_inference_start_ns: u64,
    pub inference_ns: u64,
    /// The depth map's `postprocess_ns` plus this cloud's unprojection.
    pub postprocess_ns: u64,
    /// The metric scale (version 4).
    pub scale: ScaleInfo,
}

impl Default for CloudHeader {
    fn default() -> Self {
        Self {
            wire_version: WIRE_VERSION,
            depth_kind: DepthKind::Z as u32,
            sequence: 0,
            frame_sequence: 0,
            capture_timestamp_monotonic_ns: 0,
            capture_timestamp_realtime_ns: 0,
            source_timestamp_ns: 0,
            exposure_us: 0,
            gain: f32::NAN,
            width: 0,
            height: 0,
            scale_units_per_m: 0.0,
            stride: 1,
            columns: 0,
            rows: 0,
            point_format: PointFormat::XyzF32 as u32,
            reserved: 0,
            model_id: [0; MODEL_ID_LEN],
            capture_to_inference_start_ns: 0,
            inference_ns: 0,
            postprocess_ns: 0,
            scale: ScaleInfo::default(),
        }
    }
}

impl CloudHeader {
    pub fn depth_kind(&self) -> Option<DepthKind> {
        DepthKind::from_wire(self.depth_kind)
    }

    pub fn point_format(&self) -> Option<PointFormat> {
        PointFormat::from_wire(self.point_format)
    }

    pub fn model_id(&self) -> &str {
        fixed_str(&self.model_id)
    }

    pub fn set_model_id(&mut self, model_id: &str) {
        self.model_id = fixed_bytes(model_id);
    }
}

/// The calibration of one camera, a fixed-size payload (no user header), published with history
/// so that a late subscriber gets it at once.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("fisheye_depth_Calibration_v4")]
pub struct Calibration {
    pub wire_version: u32,
    pub width: u32,
    pub height: u32,
    pub reserved: u32,
    /// UTF-8, NUL-padded.
    pub camera_name: [u8; CAMERA_NAME_LEN],
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    /// Kannala-Brandt k1..k4.
    pub k: [f64; 4],
    /// Largest valid incidence angle, radians.
    pub theta_max_rad: f64,
    /// Row-major 4x4 rigid transform taking camera coordinates to body coordinates.
    pub body_from_camera: [f64; 16],
}

impl Default for Calibration {
    fn default() -> Self {
        let mut identity = [0.0; 16];
        for i in 0..4 {
            identity[i * 5] = 1.0;
        }
        Self {
            wire_version: WIRE_VERSION,
            width: 0,
            height: 0,
            reserved: 0,
            camera_name: [0; CAMERA_NAME_LEN],
            fx_px: 0.0,
            fy_px: 0.0,
            cx_px: 0.0,
            cy_px: 0.0,
            k: [0.0; 4],
            theta_max_rad: 0.0,
            body_from_camera: identity,
        }
    }
}

impl Calibration {
    pub fn camera_name(&self) -> &str {
        fixed_str(&self.camera_name)
    }

    pub fn set_camera_name(&mut self, name: &str) {
        self.camera_name = fixed_bytes(name);
    }
}

mod sealed {
    pub trait Sealed {}
}

/// A message type whose every byte is defined: `repr(C)` with its padding spelled out as
/// `reserved` fields (the layout tests check that each size is the sum of its fields). Its bytes
/// are what another process reads from shared memory, and what `gateway` sends off the host.
pub trait WireBytes: sealed::Sealed + Sized {
    /// The value's bytes, little-endian as laid out in shared memory.
    fn wire_bytes(&self) -> &[u8] {
        #[allow(unsafe_code)]
        // SAFETY: implemented (sealed) only for the `repr(C)` types of this file, none of which
        // has a padding byte, so all `size_of::<Self>()` bytes are initialised; the slice
        // borrows `self`.
        unsafe {
            core::slice::from_raw_parts(
                core::ptr::from_ref(self).cast::<u8>(),
                core::mem::size_of::<Self>(),
            )
        }
    }
}

macro_rules! wire_bytes {
    ($($t:ty),*) => {$(
        impl sealed::Sealed for $t {}
        impl WireBytes for $t {}
    )*};
}
wire_bytes!(
    FrameHeader,
    DepthHeader,
    CloudHeader,
    Calibration,
    ScaleInfo
);

/// The text before the first NUL; the longest valid UTF-8 prefix if a writer sent bad bytes.
fn fixed_str(bytes: &[u8]) -> &str {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    match core::str::from_utf8(&bytes[..end]) {
        Ok(text) => text,
        Err(error) => core::str::from_utf8(&bytes[..error.valid_up_to()]).unwrap_or_default(),
    }
}

fn fixed_bytes<const N: usize>(text: &str) -> [u8; N] {
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let mut bytes = [0; N];
    bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
    bytes
}

/// Pins the layout: a change here is a wire-format change and needs a new [`WIRE_VERSION`] and new
/// type names.
#[cfg(test)]
mod layout_tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    /// The bytes of a value, as another process sees them.
    fn bytes_of<T: WireBytes>(value: &T) -> Vec<u8> {
        value.wire_bytes().to_vec()
    }

    fn hex(bytes: &[u8]) -> String {
        use core::fmt::Write;
        bytes.iter().fold(String::new(), |mut text, b| {
            let _ = write!(text, "{b:02x}");
            text
        })
    }

    #[test]
    fn type_names_are_versioned_and_cross_language() {
        #[allow(unsafe_code)]
        // SAFETY: `type_name` is only unsafe to implement; calling it reads a constant.
        let names = unsafe {
            [
                <FrameHeader as ZeroCopySend>::type_name(),
                <DepthHeader as ZeroCopySend>::type_name(),
                <CloudHeader as ZeroCopySend>::type_name(),
                <Calibration as ZeroCopySend>::type_name(),
                <ScaleInfo as ZeroCopySend>::type_name(),
            ]
        };
        assert_eq!(
            names,
            [
                "fisheye_depth_FrameHeader_v4",
                "fisheye_depth_DepthHeader_v4",
                "fisheye_depth_CloudHeader_v4",
                "fisheye_depth_Calibration_v4",
                "fisheye_depth_ScaleInfo_v4",
            ]
        );
    }

    #[test]
    fn frame_header_layout() {
        assert_eq!(
            (size_of::<FrameHeader>(), align_of::<FrameHeader>()),
            (64, 8)
        );
        let offsets = [
            offset_of!(FrameHeader, wire_version),
            offset_of!(FrameHeader, pixel_format),
            offset_of!(FrameHeader, sequence),
            offset_of!(FrameHeader, capture_timestamp_monotonic_ns),
            offset_of!(FrameHeader, capture_timestamp_realtime_ns),
            offset_of!(FrameHeader, source_timestamp_ns),
            offset_of!(FrameHeader, exposure_us),
            offset_of!(FrameHeader, gain),
            offset_of!(FrameHeader, width),
            offset_of!(FrameHeader, height),
            offset_of!(FrameHeader, stride_bytes),
            offset_of!(FrameHeader, reserved),
        ];
        assert_eq!(offsets, [0, 4, 8, 16, 24, 32, 40, 44, 48, 52, 56, 60]);
        let header = FrameHeader {
            wire_version: 4,
            pixel_format: 0,
            sequence: 0x0102_0304_0506_0708,
            capture_timestamp_monotonic_ns: 1_000_000_007,
            capture_timestamp_realtime_ns: 1_700_000_000_000_000_000,
            source_timestamp_ns: 1_403_636_579_763_555_584,
            exposure_us: 5000,
            gain: 2.0,
            width: 640,
            height: 400,
            stride_bytes: 640,
            reserved: 0,
        };
        assert_eq!(
            hex(&bytes_of(&header)),
            "0400000000000000\
             0807060504030201\
             07ca9a3b00000000\
             00002a36fe9c9717\
             000d8d5208b87a13\
             8813000000000040\
             8002000090010000\
             8002000000000000"
        );
    }

    #[test]
    fn depth_header_layout() {
        assert_eq!(
            (size_of::<DepthHeader>(), align_of::<DepthHeader>()),
            (160, 8)
        );
        let offsets = [
            offset_of!(DepthHeader, wire_version),
            offset_of!(DepthHeader, depth_kind),
            offset_of!(DepthHeader, sequence),
            offset_of!(DepthHeader, frame_sequence),
            offset_of!(DepthHeader, capture_timestamp_monotonic_ns),
            offset_of!(DepthHeader, capture_timestamp_realtime_ns),
            offset_of!(DepthHeader, source_timestamp_ns),
            offset_of!(DepthHeader, exposure_us),
            offset_of!(DepthHeader, gain),
            offset_of!(DepthHeader, width),
            offset_of!(DepthHeader, height),
            offset_of!(DepthHeader, scale_units_per_m),
            offset_of!(DepthHeader, non_finite_outputs),
            offset_of!(DepthHeader, model_id),
            offset_of!(DepthHeader, capture_to_inference_start_ns),
            offset_of!(DepthHeader, inference_ns),
            offset_of!(DepthHeader, postprocess_ns),
            offset_of!(DepthHeader, scale),
        ];
        assert_eq!(
            offsets,
            [0, 4, 8, 16, 24, 32, 40, 48, 52, 56, 60, 64, 68, 72, 104, 112, 120, 128]
        );
        let mut header = DepthHeader {
            depth_kind: DepthKind::Range as u32,
            sequence: 7,
            frame_sequence: 8,
            capture_timestamp_monotonic_ns: 1,
            capture_timestamp_realtime_ns: 2,
            source_timestamp_ns: 11,
            exposure_us: 3,
            gain: 1.0,
            width: 640,
            height: 400,
            scale_units_per_m: 1.0,
            non_finite_outputs: 9,
            capture_to_inference_start_ns: 4,
            inference_ns: 5,
            postprocess_ns: 6,
            scale: ScaleInfo {
                source: ScaleSource::Stereo as u32,
                flags: ScaleInfo::STALE,
                factor: 2.0,
                confidence: 0.5,
                log_sigma: 0.25,
                points: 300,
                age_ns: 33_333_333,
            },
            ..DepthHeader::default()
        };
        header.set_model_id("r18");
        assert_eq!(header.model_id(), "r18");
        assert_eq!(
            hex(&bytes_of(&header)),
            "0400000001000000\
             0700000000000000\
             0800000000000000\
             0100000000000000\
             0200000000000000\
             0b00000000000000\
             030000000000803f\
             8002000090010000\
             0000803f09000000\
             7231380000000000000000000000000000000000000000000000000000000000\
             0400000000000000\
             0500000000000000\
             0600000000000000\
             0100000001000000\
             000000400000003f\
             0000803e2c010000\
             55a0fc0100000000"
        );
        assert_eq!(header.scale.source(), Some(ScaleSource::Stereo));
        assert!(header.scale.is_stale());
    }

    #[test]
    fn cloud_header_layout() {
        assert_eq!(
            (size_of::<CloudHeader>(), align_of::<CloudHeader>()),
            (176, 8)
        );
        let offsets = [
            offset_of!(CloudHeader, wire_version),
            offset_of!(CloudHeader, depth_kind),
            offset_of!(CloudHeader, sequence),
            offset_of!(CloudHeader, frame_sequence),
            offset_of!(CloudHeader, capture_timestamp_monotonic_ns),
            offset_of!(CloudHeader, capture_timestamp_realtime_ns),
            offset_of!(CloudHeader, source_timestamp_ns),
            offset_of!(CloudHeader, exposure_us),
            offset_of!(CloudHeader, gain),
            offset_of!(CloudHeader, width),
            offset_of!(CloudHeader, height),
            offset_of!(CloudHeader, scale_units_per_m),
            offset_of!(CloudHeader, stride),
            offset_of!(CloudHeader, columns),
            offset_of!(CloudHeader, rows),
            offset_of!(CloudHeader, point_format),
            offset_of!(CloudHeader, reserved),
            offset_of!(CloudHeader, model_id),
            offset_of!(CloudHeader, capture_to_inference_start_ns),
            offset_of!(CloudHeader, inference_ns),
            offset_of!(CloudHeader, postprocess_ns),
            offset_of!(CloudHeader, scale),
        ];
        assert_eq!(
            offsets,
            [
                0, 4, 8, 16, 24, 32, 40, 48, 52, 56, 60, 64, 68, 72, 76, 80, 84, 88, 120, 128, 136,
                144
            ]
        );
        let header = CloudHeader {
            sequence: 9,
            frame_sequence: 10,
            width: 640,
            height: 400,
            stride: 2,
            columns: 320,
            rows: 200,
            gain: 0.5,
            ..CloudHeader::default()
        };
        assert_eq!(
            hex(&bytes_of(&header)),
            "0400000000000000\
             0900000000000000\
             0a00000000000000\
             0000000000000000\
             0000000000000000\
             0000000000000000\
             000000000000003f\
             8002000090010000\
             0000000002000000\
             40010000c8000000\
             0000000000000000\
             0000000000000000000000000000000000000000000000000000000000000000\
             0000000000000000\
             0000000000000000\
             0000000000000000\
             00000000000000000000803f0000000000000000000000000000000000000000"
        );
    }

    #[test]
    fn scale_info_layout() {
        assert_eq!((size_of::<ScaleInfo>(), align_of::<ScaleInfo>()), (32, 8));
        let offsets = [
            offset_of!(ScaleInfo, source),
            offset_of!(ScaleInfo, flags),
            offset_of!(ScaleInfo, factor),
            offset_of!(ScaleInfo, confidence),
            offset_of!(ScaleInfo, log_sigma),
            offset_of!(ScaleInfo, points),
            offset_of!(ScaleInfo, age_ns),
        ];
        assert_eq!(offsets, [0, 4, 8, 12, 16, 20, 24]);
        assert_eq!(ScaleInfo::default().source(), Some(ScaleSource::None));
    }

    #[test]
    fn calibration_layout() {
        assert_eq!(
            (size_of::<Calibration>(), align_of::<Calibration>()),
            (232, 8)
        );
        let offsets = [
            offset_of!(Calibration, wire_version),
            offset_of!(Calibration, width),
            offset_of!(Calibration, height),
            offset_of!(Calibration, reserved),
            offset_of!(Calibration, camera_name),
            offset_of!(Calibration, fx_px),
            offset_of!(Calibration, fy_px),
            offset_of!(Calibration, cx_px),
            offset_of!(Calibration, cy_px),
            offset_of!(Calibration, k),
            offset_of!(Calibration, theta_max_rad),
            offset_of!(Calibration, body_from_camera),
        ];
        assert_eq!(offsets, [0, 4, 8, 12, 16, 32, 40, 48, 56, 64, 96, 104]);
        let mut calibration = Calibration {
            width: 640,
            height: 400,
            fx_px: 1.0,
            fy_px: 2.0,
            cx_px: 0.5,
            cy_px: -1.0,
            k: [0.25, 0.0, 0.0, 0.0],
            theta_max_rad: 1.5,
            ..Calibration::default()
        };
        calibration.set_camera_name("cam0");
        let bytes = bytes_of(&calibration);
        assert_eq!(
            hex(&bytes[..112]),
            "0400000080020000\
             9001000000000000\
             63616d3000000000\
             0000000000000000\
             000000000000f03f\
             0000000000000040\
             000000000000e03f\
             000000000000f0bf\
             000000000000d03f\
             0000000000000000\
             0000000000000000\
             0000000000000000\
             000000000000f83f\
             000000000000f03f"
        );
        // The rest: the identity's remaining 15 entries.
        assert_eq!(calibration.body_from_camera[5].to_bits(), 1.0_f64.to_bits());
        assert_eq!(calibration.camera_name(), "cam0");
    }

    #[test]
    fn fixed_strings_truncate_at_a_character_boundary() {
        let mut header = DepthHeader::default();
        header.set_model_id(&"é".repeat(20));
        assert_eq!(header.model_id(), "é".repeat(16));
        let mut bad = DepthHeader::default();
        bad.model_id[..3].copy_from_slice(&[b'a', 0xff, b'b']);
        assert_eq!(bad.model_id(), "a");
    }
}
