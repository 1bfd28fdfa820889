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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_follow_the_camera_stream_layout() {
        assert_eq!(service_name("cam0", "depth"), "fisheye-depth/cam0/depth");
    }
}
