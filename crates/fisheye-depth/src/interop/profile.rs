//! The two message sets the service writes for other tools (`record`'s profiles), one call per
//! stream whatever the profile.

use fisheye_depth_wire::Calibration;

use foxglove::schemas::{CameraCalibration, FrameTransform, PointCloud, RawImage};
use foxglove::Encode;

use super::foxglove::{self as fox, EncodeError};
use super::{ros2, CloudGrid, GrayImage};

/// The encoding of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Profile {
    /// `foxglove.RawImage`, `foxglove.PointCloud`, `foxglove.CameraCalibration`
    /// (`kannala_brandt`) and `foxglove.FrameTransform`, protobuf.
    Foxglove,
    /// `sensor_msgs/msg/Image`, `sensor_msgs/msg/PointCloud2`, `sensor_msgs/msg/CameraInfo`
    /// (`equidistant`) and `tf2_msgs/msg/TFMessage` on `/tf_static`, CDR.
    Ros2,
}

/// A message schema as MCAP stores it.
pub struct Schema {
    pub name: String,
    pub data: Vec<u8>,
}

/// The schemas of a profile's messages and their encodings (MCAP's names).
pub struct ProfileSchemas {
    pub message_encoding: &'static str,
    pub schema_encoding: &'static str,
    pub image: Schema,
    pub points: Schema,
    pub calibration: Schema,
    pub transform: Schema,
}

fn foxglove_schema<T: Encode>() -> Result<Schema, EncodeError> {
    let schema = T::get_schema()
        .ok_or_else(|| EncodeError::new("a Foxglove schema without a definition"))?;
    Ok(Schema {
        name: schema.name,
        data: schema.data.into_owned(),
    })
}

impl Profile {
    /// The schemas of the messages the methods below write.
    pub fn schemas(self) -> Result<ProfileSchemas, EncodeError> {
        Ok(match self {
            Self::Foxglove => ProfileSchemas {
                message_encoding: "protobuf",
                schema_encoding: "protobuf",
                image: foxglove_schema::<RawImage>()?,
                points: foxglove_schema::<PointCloud>()?,
                calibration: foxglove_schema::<CameraCalibration>()?,
                transform: foxglove_schema::<FrameTransform>()?,
            },
            Self::Ros2 => {
                let schema = |s: ros2::Ros2Schema| Schema {
                    name: s.name.to_owned(),
                    data: s.text.into_bytes(),
                };
                ProfileSchemas {
                    message_encoding: "cdr",
                    schema_encoding: "ros2msg",
                    image: schema(ros2::image_schema()),
                    points: schema(ros2::point_cloud2_schema()),
                    calibration: schema(ros2::camera_info_schema()),
                    transform: schema(ros2::tf_message_schema()),
                }
            }
        })
    }

    /// An image of `camera` (e.g. a `mono8` frame) from borrowed pixels.
    pub fn image(
        self,
        camera: &str,
        timestamp_ns: u64,
        (width, height): (u32, u32),
        encoding: &str,
        step: u32,
        data: &[u8],
    ) -> Vec<u8> {
        match self {
            Self::Foxglove => {
                fox::raw_image_bytes(timestamp_ns, camera, width, height, encoding, step, data)
            }
            Self::Ros2 => ros2::image(
                timestamp_ns,
                camera,
                width,
                height,
                encoding,
                false,
                step,
                data,
            ),
        }
    }

    /// A depth map as a `32FC1` image (little-endian f32), the values written straight into
    /// the payload.
    pub fn depth_image(
        self,
        camera: &str,
        timestamp_ns: u64,
        (width, height): (u32, u32),
        depth: &[f32],
    ) -> Vec<u8> {
        let data_len = depth.len() * 4;
        let mut out = Vec::with_capacity(64 + data_len);
        let size = (width, height);
        match self {
            Self::Foxglove => fox::raw_image_head_into(
                &mut out,
                timestamp_ns,
                camera,
                size,
                "32FC1",
                width * 4,
                data_len,
            ),
            Self::Ros2 => ros2::image_head_into(
                &mut out,
                timestamp_ns,
                camera,
                size,
                "32FC1",
                false,
                width * 4,
                data_len,
            ),
        }
        for value in depth {
            out.extend_from_slice(&value.to_le_bytes());
        }
        out
    }

    /// The camera's calibration (`CameraCalibration` or `CameraInfo`).
    pub fn calibration(
        self,
        c: &Calibration,
        camera: &str,
        timestamp_ns: u64,
    ) -> Result<Vec<u8>, EncodeError> {
        match self {
            Self::Foxglove => fox::encode(&fox::camera_calibration(c, camera, timestamp_ns)),
            Self::Ros2 => Ok(ros2::camera_info(c, camera, timestamp_ns)),
        }
    }

    /// The body -> camera transform (`FrameTransform` or a `TFMessage` for `/tf_static`).
    pub fn transform(
        self,
        c: &Calibration,
        camera: &str,
        timestamp_ns: u64,
    ) -> Result<Vec<u8>, EncodeError> {
        match self {
            Self::Foxglove => fox::encode(&fox::body_to_camera(c, camera, timestamp_ns)),
            Self::Ros2 => Ok(ros2::tf_message(&[(camera, c)], timestamp_ns)),
        }
    }

    /// A cloud in the camera's frame (`PointCloud` or `PointCloud2`), with the frame's gray
    /// values as intensity where `frame` is given.
    pub fn cloud(
        self,
        camera: &str,
        timestamp_ns: u64,
        xyz: &[f32],
        grid: CloudGrid,
        frame: Option<&GrayImage<'_>>,
    ) -> Result<Vec<u8>, EncodeError> {
        match self {
            Self::Foxglove => {
                fox::encode(&fox::point_cloud(camera, timestamp_ns, xyz, grid, frame))
            }
            Self::Ros2 => Ok(ros2::point_cloud2(camera, timestamp_ns, xyz, grid, frame)),
        }
    }
}
