//! Client SDK of fisheye-depth. Depends on the wire crate (and, with the streaming service, on
//! iceoryx2) only. The streaming service adds the subscribers.

pub use fisheye_depth_wire as wire;

/// The service names a client opens for one camera.
pub fn depth_service(camera: &str) -> String {
    wire::service_name(camera, "depth")
}

#[cfg(test)]
mod tests {
    #[test]
    fn depth_service_is_under_the_camera() {
        assert_eq!(super::depth_service("cam1"), "fisheye-depth/cam1/depth");
    }
}
