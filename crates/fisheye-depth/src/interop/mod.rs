//! Messages in the formats robotics tools read, built from the service's streams: Foxglove's
//! schemas (protobuf, `foxglove`) for the bridge and Foxglove-profile recordings, and ROS 2
//! messages (CDR, `ros2`) for ROS 2-profile recordings, one call per stream in either
//! ([`Profile`]). The wire formats, writer and reader side by side: `cdr` and `protobuf` (the
//! replay's image decoders read with them; `decode` holds their errors). What both profiles need
//! lives here: the points of a cloud with the frame's gray value as intensity, and the body ->
//! camera transform.

pub mod cdr;
pub mod compress;
pub mod decode;
pub mod foxglove;
pub mod profile;
pub mod protobuf;
pub mod rate;
pub mod rmw_zenoh;
pub mod ros2;
pub mod scale;

pub use profile::Profile;

use fisheye_depth_wire::{Calibration, CloudHeader};

/// The frame every camera's transform hangs from.
pub const BODY_FRAME: &str = "body";

/// Bytes per point in both profiles: x, y, z and intensity as little-endian f32.
pub const POINT_STEP: u32 = 16;

/// A gray frame borrowed for a cloud's intensity.
#[derive(Clone, Copy, Debug)]
pub struct GrayImage<'a> {
    pub width: u32,
    pub height: u32,
    pub pixels: &'a [u8],
}

/// The last few frames of a camera, kept to give the clouds made from them their intensity (a
/// cloud arrives after its frame). The oldest frame's buffer is reused, so steady state
/// allocates no pixels.
#[derive(Debug, Default)]
pub struct RecentFrames {
    frames: std::collections::VecDeque<KeptFrame>,
}

#[derive(Debug)]
struct KeptFrame {
    sequence: u64,
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

impl RecentFrames {
    /// Frames kept: a cloud is at most a few frames late.
    pub const KEPT: usize = 4;

    pub fn keep(&mut self, sequence: u64, (width, height): (u32, u32), pixels: &[u8]) {
        let mut buffer = if self.frames.len() >= Self::KEPT {
            self.frames
                .pop_front()
                .map(|f| f.pixels)
                .unwrap_or_default()
        } else {
            Vec::new()
        };
        buffer.clear();
        buffer.extend_from_slice(pixels);
        self.frames.push_back(KeptFrame {
            sequence,
            width,
            height,
            pixels: buffer,
        });
    }

    /// The frame of this sequence number, else the newest kept.
    pub fn frame(&self, sequence: u64) -> Option<GrayImage<'_>> {
        self.frames
            .iter()
            .find(|f| f.sequence == sequence)
            .or(self.frames.back())
            .map(|f| GrayImage {
                width: f.width,
                height: f.height,
                pixels: &f.pixels,
            })
    }
}

/// Where a cloud's points sit on its depth map (from the cloud's header), and how many of them
/// to take.
#[derive(Clone, Copy, Debug)]
pub struct CloudGrid {
    pub columns: u32,
    pub stride: u32,
    pub depth_width: u32,
    pub depth_height: u32,
    /// Take every `keep_every`-th point in both directions (1: every point); a recording's
    /// decimation on top of the service's.
    pub keep_every: u32,
}

impl CloudGrid {
    /// The grid of a cloud with `header`, taking every `keep_every`-th point.
    pub fn of(header: &CloudHeader, keep_every: u32) -> Self {
        Self {
            columns: header.columns,
            stride: header.stride,
            depth_width: header.width,
            depth_height: header.height,
            keep_every,
        }
    }
}

/// Appends the cloud's points with depth as x, y, z, intensity (little-endian f32,
/// [`POINT_STEP`] bytes each) to `out` and returns how many there were; points without depth
/// (NaN) are left out. Intensity is the frame's gray value at the point's pixel (0 without a
/// frame).
pub fn append_points_xyzi(
    xyz: &[f32],
    grid: CloudGrid,
    frame: Option<&GrayImage<'_>>,
    out: &mut Vec<u8>,
) -> usize {
    let columns = grid.columns.max(1) as usize;
    let stride = u64::from(grid.stride.max(1));
    let keep_every = grid.keep_every.max(1) as usize;
    let mut count = 0;
    for (index, point) in xyz.chunks_exact(3).enumerate() {
        let (column, row) = (index % columns, index / columns);
        if column % keep_every != 0 || row % keep_every != 0 {
            continue;
        }
        if !point.iter().all(|v| v.is_finite()) {
            continue;
        }
        let (column, row) = (column as u64, row as u64);
        let intensity = frame.map_or(0.0, |frame| {
            // The depth pixel of this point, then the frame pixel under it.
            let fx = column * stride * u64::from(frame.width) / u64::from(grid.depth_width.max(1));
            let fy = row * stride * u64::from(frame.height) / u64::from(grid.depth_height.max(1));
            let at = fy * u64::from(frame.width) + fx;
            frame
                .pixels
                .get(at as usize)
                .map_or(0.0, |&gray| f32::from(gray))
        });
        for value in [point[0], point[1], point[2], intensity] {
            out.extend_from_slice(&value.to_le_bytes());
        }
        count += 1;
    }
    count
}

/// The camera's pose in the body frame from the calibration's `body_from_camera`: translation
/// in metres and rotation as a unit quaternion (x, y, z, w).
pub fn camera_in_body(c: &Calibration) -> ([f64; 3], [f64; 4]) {
    let m = &c.body_from_camera;
    let rotation = glam::DMat3::from_cols(
        glam::DVec3::new(m[0], m[4], m[8]),
        glam::DVec3::new(m[1], m[5], m[9]),
        glam::DVec3::new(m[2], m[6], m[10]),
    );
    let q = glam::DQuat::from_mat3(&rotation).normalize();
    ([m[3], m[7], m[11]], [q.x, q.y, q.z, q.w])
}

/// Seconds and nanoseconds of a Unix-nanosecond stamp (seconds saturate past 2106).
pub fn split_ns(ns: u64) -> (u32, u32) {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    (sec, (ns % 1_000_000_000) as u32)
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // the values compared are copied through, not computed
mod tests {
    use super::*;

    pub(super) fn read_f32(bytes: &[u8], at: usize) -> f32 {
        f32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"))
    }

    #[test]
    fn points_without_depth_are_left_out_and_take_the_frame_gray() {
        // 2x2 points at stride 2 on a 4x4 depth map; the frame is 8x8 (twice the depth size).
        let nan = f32::NAN;
        let xyz = [
            0.0, 0.0, 1.0, //
            nan, nan, nan, //
            1.0, 2.0, 3.0, //
            4.0, 5.0, 6.0,
        ];
        let pixels: Vec<u8> = (0..64).map(|i| i as u8).collect();
        let frame = GrayImage {
            width: 8,
            height: 8,
            pixels: &pixels,
        };
        let mut grid = CloudGrid {
            columns: 2,
            stride: 2,
            depth_width: 4,
            depth_height: 4,
            keep_every: 1,
        };
        let mut data = Vec::new();
        assert_eq!(append_points_xyzi(&xyz, grid, Some(&frame), &mut data), 3);
        assert_eq!(data.len(), 3 * POINT_STEP as usize);
        // Point (column 0, row 1) = depth pixel (0, 2) = frame pixel (0, 4): gray 32.
        assert_eq!(read_f32(&data, 16 + 8), 3.0);
        assert_eq!(read_f32(&data, 16 + 12), 32.0);
        // Point (1, 1) = depth (2, 2) = frame (4, 4): gray 36.
        assert_eq!(read_f32(&data, 32 + 12), 36.0);
        // Without a frame the intensity is 0.
        data.clear();
        append_points_xyzi(&xyz, grid, None, &mut data);
        assert_eq!(read_f32(&data, 12), 0.0);
        // Every second point in both directions: only (0, 0) of the 2x2.
        grid.keep_every = 2;
        data.clear();
        assert_eq!(append_points_xyzi(&xyz, grid, None, &mut data), 1);
        assert_eq!(read_f32(&data, 8), 1.0);
    }

    #[test]
    fn recent_frames_find_a_cloud_its_frame_or_the_newest() {
        let mut frames = RecentFrames::default();
        assert!(frames.frame(0).is_none());
        for sequence in 0..6u8 {
            frames.keep(u64::from(sequence), (1, 1), &[sequence * 10]);
        }
        assert_eq!(frames.frame(3).map(|f| f.pixels[0]), Some(30));
        // Frame 1 is no longer kept: the newest stands in.
        assert_eq!(frames.frame(1).map(|f| f.pixels[0]), Some(50));
    }

    #[test]
    fn the_pose_carries_the_rotation_and_translation() {
        // 90 degrees about z, then 0.1 m along x.
        let c = Calibration {
            body_from_camera: [
                0.0, -1.0, 0.0, 0.1, //
                1.0, 0.0, 0.0, 0.0, //
                0.0, 0.0, 1.0, 0.0, //
                0.0, 0.0, 0.0, 1.0,
            ],
            ..Calibration::default()
        };
        let (t, q) = camera_in_body(&c);
        let half = std::f64::consts::FRAC_PI_4;
        assert!((q[2] - half.sin()).abs() < 1e-12 && (q[3] - half.cos()).abs() < 1e-12);
        assert_eq!(t, [0.1, 0.0, 0.0]);
    }

    #[test]
    fn stamps_split_into_seconds_and_nanoseconds() {
        assert_eq!(
            split_ns(1_700_000_000_123_456_789),
            (1_700_000_000, 123_456_789)
        );
    }
}
