//! ROS 2 messages in CDR (little-endian, the encoding rosbag2 and Foxglove read from MCAP):
//! `sensor_msgs/msg/CameraInfo` (`equidistant`, which is OpenCV's fisheye model),
//! `sensor_msgs/msg/PointCloud2` and `tf2_msgs/msg/TFMessage`, with their `ros2msg` schemas
//! (dependencies included, so tools decode them without a ROS installation), and
//! `sensor_msgs/msg/Image` ([`image`], [`image_head_into`]; the replay decodes what these write).

use fisheye_depth_wire::Calibration;

use super::cdr::{self, CdrWriter};
use super::{append_points_xyzi, camera_in_body, CloudGrid, GrayImage, BODY_FRAME};

const SEPARATOR: &str =
    "================================================================================\n";

const HEADER_DEPENDENCIES: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\n\
string frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

/// A schema: its name and its `ros2msg` text.
pub struct Ros2Schema {
    pub name: &'static str,
    pub text: String,
}

pub fn image_schema() -> Ros2Schema {
    Ros2Schema {
        name: "sensor_msgs/msg/Image",
        text: format!(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n\
uint8 is_bigendian\nuint32 step\nuint8[] data\n{SEPARATOR}{HEADER_DEPENDENCIES}"
        ),
    }
}

/// `std_msgs/msg/String`: the depth scale's JSON in the ROS 2 profile (ROS 2 has no message for
/// a depth map's scale).
pub fn string_schema() -> Ros2Schema {
    Ros2Schema {
        name: "std_msgs/msg/String",
        text: "string data\n".to_owned(),
    }
}

/// A `std_msgs/msg/String` holding `text`.
pub fn string_message(text: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(text.len() + 9);
    CdrWriter::start(&mut out).string(text);
    out
}

pub fn compressed_image_schema() -> Ros2Schema {
    Ros2Schema {
        name: "sensor_msgs/msg/CompressedImage",
        text: format!(
            "std_msgs/Header header\nstring format\nuint8[] data\n{SEPARATOR}{HEADER_DEPENDENCIES}"
        ),
    }
}

pub fn camera_info_schema() -> Ros2Schema {
    Ros2Schema {
        name: "sensor_msgs/msg/CameraInfo",
        text: format!(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n\
float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n\
sensor_msgs/RegionOfInterest roi\n{SEPARATOR}{HEADER_DEPENDENCIES}{SEPARATOR}\
MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\n\
uint32 width\nbool do_rectify\n"
        ),
    }
}

pub fn point_cloud2_schema() -> Ros2Schema {
    Ros2Schema {
        name: "sensor_msgs/msg/PointCloud2",
        text: format!(
            "std_msgs/Header header\nuint32 height\nuint32 width\n\
sensor_msgs/PointField[] fields\nbool is_bigendian\nuint32 point_step\nuint32 row_step\n\
uint8[] data\nbool is_dense\n{SEPARATOR}{HEADER_DEPENDENCIES}{SEPARATOR}\
MSG: sensor_msgs/PointField\nuint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\n\
uint8 INT32=5\nuint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\nstring name\nuint32 offset\n\
uint8 datatype\nuint32 count\n"
        ),
    }
}

pub fn tf_message_schema() -> Ros2Schema {
    Ros2Schema {
        name: "tf2_msgs/msg/TFMessage",
        text: format!(
            "geometry_msgs/TransformStamped[] transforms\n{SEPARATOR}\
MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n\
geometry_msgs/Transform transform\n{SEPARATOR}{HEADER_DEPENDENCIES}{SEPARATOR}\
MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\n\
geometry_msgs/Quaternion rotation\n{SEPARATOR}\
MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n{SEPARATOR}\
MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
        ),
    }
}

/// `sensor_msgs/PointField` datatype of an f32.
const FLOAT32: u8 = 7;

/// Serializes a `sensor_msgs/msg/Image` as little-endian CDR.
#[allow(clippy::too_many_arguments)]
#[must_use]
pub fn image(
    timestamp_ns: u64,
    frame_id: &str,
    width: u32,
    height: u32,
    encoding: &str,
    big_endian: bool,
    step: u32,
    data: &[u8],
) -> Vec<u8> {
    let mut out = Vec::with_capacity(64 + data.len());
    image_head_into(
        &mut out,
        timestamp_ns,
        frame_id,
        (width, height),
        encoding,
        big_endian,
        step,
        data.len(),
    );
    out.extend_from_slice(data);
    out
}

/// Everything of a `sensor_msgs/msg/Image` in CDR up to its pixel bytes, into a cleared buffer:
/// the caller appends exactly `data_len` bytes (e.g. f32 values as they are converted, with no
/// intermediate byte buffer).
#[allow(clippy::too_many_arguments)]
pub fn image_head_into(
    out: &mut Vec<u8>,
    timestamp_ns: u64,
    frame_id: &str,
    (width, height): (u32, u32),
    encoding: &str,
    big_endian: bool,
    step: u32,
    data_len: usize,
) {
    let mut cdr = CdrWriter::start(out);
    cdr.header(timestamp_ns, frame_id);
    cdr.u32(height);
    cdr.u32(width);
    cdr.string(encoding);
    cdr.u8(u8::from(big_endian));
    cdr.u32(step);
    cdr.u32(data_len as u32);
}

/// A `sensor_msgs/msg/CompressedImage` in CDR into a cleared buffer, its data appended by
/// `fill` (`interop::compress` writes straight into it); `fill`'s error, if any.
pub fn compressed_image_into<E>(
    out: &mut Vec<u8>,
    timestamp_ns: u64,
    frame_id: &str,
    format: &str,
    fill: impl FnOnce(&mut Vec<u8>) -> Result<(), E>,
) -> Result<(), E> {
    let mut cdr = CdrWriter::start(out);
    cdr.header(timestamp_ns, frame_id);
    cdr.string(format);
    let data_len_at = cdr.u32_placeholder();
    let start = cdr.raw().len();
    fill(cdr.raw())?;
    let data_len = cdr.raw().len() - start;
    cdr.patch_u32(data_len_at, data_len as u32);
    Ok(())
}

/// The calibration as a `sensor_msgs/msg/CameraInfo` with the `equidistant` model (ROS's name
/// for OpenCV's fisheye model: D = k1..k4).
pub fn camera_info(c: &Calibration, camera: &str, timestamp_ns: u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(400 + cdr::HEADER_BYTES);
    let mut cdr = CdrWriter::start(&mut out);
    cdr.header(timestamp_ns, camera);
    cdr.u32(c.height);
    cdr.u32(c.width);
    cdr.string("equidistant");
    cdr.u32(4);
    cdr.f64s(&c.k);
    cdr.f64s(&[c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0]);
    cdr.f64s(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    cdr.f64s(&[
        c.fx_px, 0.0, c.cx_px, 0.0, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0,
    ]);
    cdr.u32(0); // binning_x
    cdr.u32(0); // binning_y
    for roi in [0, 0, 0, 0] {
        cdr.u32(roi); // x_offset, y_offset, height, width: the full image
    }
    cdr.u8(0); // do_rectify
    out
}

/// The cloud as an unorganised `sensor_msgs/msg/PointCloud2` (height 1; x, y, z, intensity as
/// float32) in the camera's frame, points without depth left out (`is_dense`).
pub fn point_cloud2(
    camera: &str,
    timestamp_ns: u64,
    xyz: &[f32],
    grid: CloudGrid,
    frame: Option<&GrayImage<'_>>,
) -> Vec<u8> {
    let mut out =
        Vec::with_capacity(128 + xyz.len() / 3 * super::POINT_STEP as usize + cdr::HEADER_BYTES);
    let mut cdr = CdrWriter::start(&mut out);
    cdr.header(timestamp_ns, camera);
    cdr.u32(1); // height
    let width_at = cdr.u32_placeholder();
    cdr.u32(4);
    for (name, offset) in [("x", 0), ("y", 4), ("z", 8), ("intensity", 12)] {
        cdr.string(name);
        cdr.u32(offset);
        cdr.u8(FLOAT32);
        cdr.u32(1);
    }
    cdr.u8(0); // is_bigendian
    cdr.u32(super::POINT_STEP);
    let row_step_at = cdr.u32_placeholder();
    let data_len_at = cdr.u32_placeholder();
    let count = append_points_xyzi(xyz, grid, frame, cdr.raw()) as u32;
    cdr.u8(1); // is_dense: no invalid points
    cdr.patch_u32(width_at, count);
    cdr.patch_u32(row_step_at, count * super::POINT_STEP);
    cdr.patch_u32(data_len_at, count * super::POINT_STEP);
    out
}

/// `body` -> each camera as one `tf2_msgs/msg/TFMessage` (for `/tf_static`).
pub fn tf_message(cameras: &[(&str, &Calibration)], timestamp_ns: u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(64 + cameras.len() * 128 + cdr::HEADER_BYTES);
    let mut cdr = CdrWriter::start(&mut out);
    cdr.u32(cameras.len() as u32);
    for (camera, calibration) in cameras {
        let (t, q) = camera_in_body(calibration);
        cdr.header(timestamp_ns, BODY_FRAME);
        cdr.string(camera);
        cdr.f64s(&t);
        cdr.f64s(&q);
    }
    out
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // the values compared are copied through, not computed
mod tests {
    use super::*;

    fn u32_at(bytes: &[u8], at: usize) -> u32 {
        u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"))
    }

    fn f64_at(bytes: &[u8], at: usize) -> f64 {
        f64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"))
    }

    #[test]
    fn a_compressed_image_counts_the_bytes_its_filler_wrote() {
        let mut out = Vec::new();
        compressed_image_into(&mut out, 3_000_000_004, "cam0", "jpeg", |data| {
            data.extend_from_slice(&[0xFF, 0xD8, 0xFF]);
            Ok::<(), ()>(())
        })
        .expect("filled");
        // Stamp, "cam0\0" padded to 24, "jpeg\0" (length 5 at 24) padded to 36, then the data.
        assert_eq!((u32_at(&out, 4), u32_at(&out, 8)), (3, 4));
        assert_eq!(u32_at(&out, 24), 5);
        assert_eq!(&out[28..33], b"jpeg\0");
        assert_eq!(u32_at(&out, 36), 3);
        assert_eq!(&out[40..], &[0xFF, 0xD8, 0xFF]);
        let failed = compressed_image_into(&mut out, 0, "cam0", "jpeg", |_| Err("no"));
        assert_eq!(failed, Err("no"));
    }

    #[test]
    fn camera_info_aligns_its_doubles_on_eight() {
        let c = Calibration {
            width: 640,
            height: 400,
            fx_px: 294.0,
            k: [0.1, 0.2, 0.3, 0.4],
            ..Calibration::default()
        };
        let bytes = camera_info(&c, "cam0", 1_000_000_002);
        // Encapsulation, stamp (1 s, 2 ns), "cam0\0" (length 5, then 3 bytes of padding).
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!((u32_at(&bytes, 4), u32_at(&bytes, 8)), (1, 2));
        assert_eq!(u32_at(&bytes, 12), 5);
        assert_eq!(&bytes[16..21], b"cam0\0");
        // height, width at 24 and 28 (body offsets 20, 24), then "equidistant\0" (4 + 12).
        assert_eq!((u32_at(&bytes, 24), u32_at(&bytes, 28)), (400, 640));
        assert_eq!(&bytes[36..48], b"equidistant\0");
        // d: length 4 at body offset 44, then the doubles from body offset 48 (on eight).
        assert_eq!(u32_at(&bytes, 48), 4);
        assert_eq!(f64_at(&bytes, 52), 0.1);
        assert_eq!(f64_at(&bytes, 52 + 24), 0.4);
        // k[0] = fx after the four coefficients.
        assert_eq!(f64_at(&bytes, 52 + 32), 294.0);
    }

    #[test]
    fn the_cloud_counts_only_points_with_depth() {
        let grid = CloudGrid {
            columns: 2,
            stride: 1,
            depth_width: 2,
            depth_height: 1,
            keep_every: 1,
        };
        let xyz = [1.0, 2.0, 3.0, f32::NAN, f32::NAN, f32::NAN];
        let bytes = point_cloud2("cam0", 0, &xyz, grid, None);
        // After the header (stamp 8, "cam0\0" 4 + 5 + pad 3): height 1, width 1.
        assert_eq!((u32_at(&bytes, 24), u32_at(&bytes, 28)), (1, 1));
        // One point of 16 bytes, then is_dense = 1 as the last byte.
        assert_eq!(*bytes.last().expect("is_dense"), 1);
        let data_len = u32_at(&bytes, bytes.len() - 1 - 16 - 4);
        assert_eq!(data_len, 16);
    }

    #[test]
    fn every_schema_names_its_dependencies() {
        for schema in [
            image_schema(),
            camera_info_schema(),
            point_cloud2_schema(),
            tf_message_schema(),
        ] {
            assert!(
                schema.text.contains("MSG: builtin_interfaces/Time"),
                "{}",
                schema.name
            );
        }
        assert!(tf_message_schema()
            .text
            .contains("MSG: geometry_msgs/Quaternion"));
    }
}
