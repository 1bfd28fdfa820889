//! Shared-memory message types of fisheye-depth, the API boundary between the service and every
//! client. This crate depends on nothing heavy (no inference runtime, no image decoding), so that a
//! subscriber builds in seconds. The streaming service fills it with the `#[repr(C)]` headers.

/// Version of the wire format; bumped on any layout change. Part of every type name.
pub const WIRE_VERSION: u32 = 1;

/// Prefix of every service this project publishes: `fisheye-depth/<camera>/<stream>`.
pub const SERVICE_PREFIX: &str = "fisheye-depth";

/// The service name of one stream of one camera.
pub fn service_name(camera: &str, stream: &str) -> String {
    format!("{SERVICE_PREFIX}/{camera}/{stream}")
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
    pub fn name(self) -> &'static str {
        match self {
            Self::Z => "z",
            Self::Range => "range",
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_follow_the_camera_stream_layout() {
        assert_eq!(service_name("cam0", "depth"), "fisheye-depth/cam0/depth");
    }

    #[test]
    fn depth_kind_round_trips_through_its_wire_value() {
        for kind in [DepthKind::Z, DepthKind::Range] {
            assert_eq!(DepthKind::from_wire(kind as u32), Some(kind));
        }
        assert_eq!(DepthKind::from_wire(7), None);
    }
}
