//! Foxglove's schemas (`foxglove.RawImage`, `PointCloud`, `CameraCalibration`,
//! `FrameTransform`, protobuf) built from the service's messages. Foxglove's Image and 3D panels
//! show them without set-up. [`encode`] serializes them; [`raw_image_bytes`] writes a
//! `foxglove.RawImage` straight from borrowed pixels (no copy into a message first).

use fisheye_depth_wire::Calibration;
use foxglove::schemas::{
    packed_element_field::NumericType, CameraCalibration, FrameTransform, PackedElementField,
    PointCloud, Pose, Quaternion, RawImage, Timestamp, Vector3,
};
use foxglove::Encode;

use super::protobuf::ProtobufWriter;
use super::{append_points_xyzi, camera_in_body, split_ns, CloudGrid, GrayImage, BODY_FRAME};

/// A Foxglove message that could not be serialized.
#[derive(Debug, thiserror::Error)]
#[error("cannot encode a Foxglove message: {0}")]
pub struct EncodeError(String);

impl EncodeError {
    pub fn new(reason: impl Into<String>) -> Self {
        Self(reason.into())
    }
}

/// `message` in protobuf.
pub fn encode<T: Encode>(message: &T) -> Result<Vec<u8>, EncodeError> {
    let mut payload = Vec::with_capacity(message.encoded_len().unwrap_or(256));
    message
        .encode(&mut payload)
        .map_err(|error| EncodeError(error.to_string()))?;
    Ok(payload)
}

/// A `foxglove.RawImage` in protobuf, written from borrowed pixels (width, height and step as
/// fixed32, as the schema declares them). The data field comes last, so that a payload cut
/// anywhere is missing pixels (the replay's tests rely on it).
#[must_use]
pub fn raw_image_bytes(
    timestamp_ns: u64,
    frame_id: &str,
    width: u32,
    height: u32,
    encoding: &str,
    step: u32,
    data: &[u8],
) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() + 64);
    raw_image_head_into(
        &mut out,
        timestamp_ns,
        frame_id,
        (width, height),
        encoding,
        step,
        data.len(),
    );
    out.extend_from_slice(data);
    out
}

/// Everything of a `foxglove.RawImage` up to its pixel bytes, into a cleared buffer: the caller
/// appends exactly `data_len` bytes.
pub fn raw_image_head_into(
    out: &mut Vec<u8>,
    timestamp_ns: u64,
    frame_id: &str,
    (width, height): (u32, u32),
    encoding: &str,
    step: u32,
    data_len: usize,
) {
    let (sec, nsec) = split_ns(timestamp_ns);
    let mut timestamp = Vec::with_capacity(12);
    let mut stamp = ProtobufWriter::new(&mut timestamp);
    stamp.varint_field(1, u64::from(sec));
    stamp.varint_field(2, u64::from(nsec));
    out.clear();
    let mut message = ProtobufWriter::new(out);
    message.bytes_field(7, frame_id.as_bytes());
    message.bytes_field(1, &timestamp);
    message.fixed32_field(2, width);
    message.fixed32_field(3, height);
    message.bytes_field(4, encoding.as_bytes());
    message.fixed32_field(5, step);
    message.bytes_field_head(6, data_len);
}

pub fn timestamp(ns: u64) -> Timestamp {
    let (sec, nsec) = split_ns(ns);
    Timestamp::new(sec, nsec)
}

/// An image (`mono8` frame, `32FC1` depth, `rgb8` colour-mapped depth) of `camera`.
pub fn raw_image(
    camera: &str,
    timestamp_ns: u64,
    (width, height): (u32, u32),
    encoding: &str,
    step: u32,
    data: Vec<u8>,
) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(timestamp_ns)),
        frame_id: camera.to_owned(),
        width,
        height,
        encoding: encoding.to_owned(),
        step,
        data: data.into(),
    }
}

/// The cloud as a `foxglove.PointCloud` (x, y, z, intensity as f32) in the camera's frame,
/// points without depth left out.
pub fn point_cloud(
    camera: &str,
    timestamp_ns: u64,
    xyz: &[f32],
    grid: CloudGrid,
    frame: Option<&GrayImage<'_>>,
) -> PointCloud {
    let mut data = Vec::with_capacity(xyz.len() / 3 * super::POINT_STEP as usize);
    append_points_xyzi(xyz, grid, frame, &mut data);
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.to_owned(),
        offset,
        r#type: NumericType::Float32 as i32,
    };
    PointCloud {
        timestamp: Some(timestamp(timestamp_ns)),
        frame_id: camera.to_owned(),
        pose: Some(Pose {
            position: Some(Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.0,
            }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
        point_stride: super::POINT_STEP,
        fields: vec![
            field("x", 0),
            field("y", 4),
            field("z", 8),
            field("intensity", 12),
        ],
        data: data.into(),
    }
}

/// The calibration as a `foxglove.CameraCalibration` with OpenCV's fisheye model
/// (`kannala_brandt`, D = k1..k4).
pub fn camera_calibration(c: &Calibration, camera: &str, timestamp_ns: u64) -> CameraCalibration {
    CameraCalibration {
        timestamp: Some(timestamp(timestamp_ns)),
        frame_id: camera.to_owned(),
        width: c.width,
        height: c.height,
        distortion_model: "kannala_brandt".to_owned(),
        d: c.k.to_vec(),
        k: vec![c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            c.fx_px, 0.0, c.cx_px, 0.0, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

/// `body` -> camera: the calibration's `body_from_camera` as a `foxglove.FrameTransform`.
pub fn body_to_camera(c: &Calibration, camera: &str, timestamp_ns: u64) -> FrameTransform {
    let (t, q) = camera_in_body(c);
    FrameTransform {
        timestamp: Some(timestamp(timestamp_ns)),
        parent_frame_id: BODY_FRAME.to_owned(),
        child_frame_id: camera.to_owned(),
        translation: Some(Vector3 {
            x: t[0],
            y: t[1],
            z: t[2],
        }),
        rotation: Some(Quaternion {
            x: q[0],
            y: q[1],
            z: q[2],
            w: q[3],
        }),
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // the values compared are copied through, not computed
mod tests {
    use super::*;

    #[test]
    fn calibration_is_opencv_fisheye() {
        let c = Calibration {
            fx_px: 200.0,
            fy_px: 201.0,
            cx_px: 320.0,
            cy_px: 200.0,
            k: [0.1, -0.01, 0.001, -0.0001],
            ..Calibration::default()
        };
        let m = camera_calibration(&c, "cam0", 0);
        assert_eq!(m.distortion_model, "kannala_brandt");
        assert_eq!(m.d, c.k);
        assert_eq!(m.k[0], 200.0);
        assert_eq!(m.k[4], 201.0);
        assert_eq!(m.k[5], 200.0);
        assert_eq!(m.p[2], 320.0);
    }

    #[test]
    fn the_transform_hangs_the_camera_from_the_body() {
        let t = body_to_camera(&Calibration::default(), "cam1", 7);
        assert_eq!(
            (t.parent_frame_id.as_str(), t.child_frame_id.as_str()),
            ("body", "cam1")
        );
        assert_eq!(t.rotation.expect("rotation").w, 1.0);
    }

    #[test]
    fn the_cloud_declares_its_four_fields() {
        let grid = CloudGrid {
            columns: 1,
            stride: 1,
            depth_width: 1,
            depth_height: 1,
            keep_every: 1,
        };
        let cloud = point_cloud("cam0", 5, &[1.0, 2.0, 3.0], grid, None);
        let names: Vec<_> = cloud.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["x", "y", "z", "intensity"]);
        assert_eq!((cloud.point_stride, cloud.data.len()), (16, 16));
    }
}
