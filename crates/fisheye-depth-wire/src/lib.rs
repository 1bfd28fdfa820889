//! Shared-memory message types of fisheye-depth, the API boundary between the service and every
//! client. This crate depends on nothing heavy (no inference runtime, no image decoding, not even
//! the whole of iceoryx2), so that a subscriber builds in seconds.
//!
//! Every data message is an iceoryx2 sample: a `#[repr(C)]` user header ([`FrameHeader`],
//! [`DepthHeader`], [`CloudHeader`]) and a slice payload (`[u8]` pixels, `[f32]` depth, `[f32]`
//! xyz points). The calibration is a fixed-size payload ([`Calibration`]). Each type carries an
//! explicit, versioned cross-language type name, so C, C++ and Python clients open the same
//! services. The layout is pinned by the tests at the bottom; docs/wire.md describes it.

mod headers;
mod validate;

pub use headers::{
    Calibration, CloudHeader, DepthHeader, FrameHeader, PixelFormat, PointFormat, ScaleInfo,
    WireBytes, CAMERA_NAME_LEN, MODEL_ID_LEN,
};
pub use validate::{validate, Validate, WireError, MAX_DIMENSION};

/// Version of the wire format; bumped on any layout change. Part of every type name.
pub const WIRE_VERSION: u32 = 4;

/// Default prefix of every service this project publishes: `fisheye-depth/<camera>/<stream>`.
pub const SERVICE_PREFIX: &str = "fisheye-depth";

/// Service attribute keys, set by the service at creation and checked by openers.
pub mod attribute {
    pub const WIRE_VERSION: &str = "fisheye-depth.wire-version";
    pub const WIDTH: &str = "fisheye-depth.width";
    pub const HEIGHT: &str = "fisheye-depth.height";
    /// `gray8` for frames; `f32` for depth; `xyz-f32` for clouds; `calibration` for calibration.
    pub const FORMAT: &str = "fisheye-depth.format";
    /// `z` or `range` ([`crate::DepthKind::name`]), on the depth and cloud services.
    pub const DEPTH_KIND: &str = "fisheye-depth.depth-kind";
    /// The decimation of the cloud service.
    pub const CLOUD_STRIDE: &str = "fisheye-depth.cloud-stride";
}

/// The four streams each camera publishes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stream {
    Frame,
    Depth,
    Cloud,
    Calibration,
}

impl Stream {
    pub const ALL: [Self; 4] = [Self::Frame, Self::Depth, Self::Cloud, Self::Calibration];

    pub fn name(self) -> &'static str {
        match self {
            Self::Frame => "frame",
            Self::Depth => "depth",
            Self::Cloud => "cloud",
            Self::Calibration => "calibration",
        }
    }
}

/// The service name of one stream of one camera under the default prefix.
pub fn service_name(camera: &str, stream: &str) -> String {
    service_name_with_prefix(SERVICE_PREFIX, camera, stream)
}

/// The service name `<prefix>/<camera>/<stream>`. The event service that announces new samples
/// has the same name (iceoryx2 keeps event and publish-subscribe names apart).
pub fn service_name_with_prefix(prefix: &str, camera: &str, stream: &str) -> String {
    format!("{prefix}/{camera}/{stream}")
}

/// What a depth value measures.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum DepthKind {
    /// Distance along the optical axis (z), as the paper's student predicts.
    #[default]
    Z = 0,
    /// Euclidean distance from the camera centre along the pixel's ray.
    Range = 1,
}

impl DepthKind {
    pub const ALL: [DepthKind; 2] = [DepthKind::Z, DepthKind::Range];

    /// The name in configs (`model.depth-kind`) and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Z => "z",
            Self::Range => "range",
        }
    }

    /// The kind of a [`DepthKind::name`], `None` for another name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|kind| kind.name() == name)
    }

    /// The kind from its wire value, `None` for an unknown value.
    pub fn from_wire(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::Z),
            1 => Some(Self::Range),
            _ => None,
        }
    }
}

/// Where the metric scale of a depth map comes from ([`ScaleInfo::source`]).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum ScaleSource {
    /// No scale: the depth is up to the student's unknown scale (`scale_units_per_m` 0).
    #[default]
    None = 0,
    /// From the stereo partner camera (docs/stereo.md): metric.
    Stereo = 1,
}

impl ScaleSource {
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Stereo => "stereo",
        }
    }

    /// The source from its wire value, `None` for an unknown value.
    pub fn from_wire(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::None),
            1 => Some(Self::Stereo),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_follow_the_camera_stream_layout() {
        assert_eq!(service_name("cam0", "depth"), "fisheye-depth/cam0/depth");
        assert_eq!(
            service_name_with_prefix("test-1", "cam0", Stream::Cloud.name()),
            "test-1/cam0/cloud"
        );
    }

    #[test]
    fn depth_kind_round_trips_through_its_wire_value() {
        for kind in [DepthKind::Z, DepthKind::Range] {
            assert_eq!(DepthKind::from_wire(kind as u32), Some(kind));
        }
        assert_eq!(DepthKind::from_wire(7), None);
    }
}
