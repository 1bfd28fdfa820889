//! What the streaming services are sized by.

use fisheye_depth_wire::{CloudHeader, DepthHeader, DepthKind, FrameHeader, SERVICE_PREFIX};

/// Sizes and names of the shared-memory services. Every count is fixed when a service is created:
/// iceoryx2 preallocates all of it (see [`SharedMemoryBudget`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StreamSettings {
    /// Services are named `<service_prefix>/<camera>/<stream>`.
    pub service_prefix: String,
    /// iceoryx2 node name of this process (shown by `iox2 node list`).
    pub node_name: String,
    /// Subscribers one data service accepts at once.
    pub max_subscribers: usize,
    /// Samples a subscriber's queue holds; when it is full the oldest is overwritten.
    pub subscriber_buffer_size: usize,
    /// Samples a subscriber may hold (borrow) at once.
    pub subscriber_max_borrowed_samples: usize,
    /// Samples the publisher may have loaned at once.
    pub max_loaned_samples: usize,
    /// Samples a late subscriber of frame, depth and cloud gets at once.
    pub data_history_size: usize,
    /// Samples a late subscriber of the calibration gets at once (1: the current calibration).
    pub calibration_history_size: usize,
    /// Publishers per service: 1, so that a second service instance on a camera is refused.
    pub max_publishers: usize,
    /// Processes that may open one service.
    pub max_nodes: usize,
}

impl Default for StreamSettings {
    fn default() -> Self {
        Self {
            service_prefix: SERVICE_PREFIX.to_owned(),
            node_name: "fisheye-depth".to_owned(),
            max_subscribers: 8,
            subscriber_buffer_size: 2,
            subscriber_max_borrowed_samples: 2,
            max_loaned_samples: 2,
            data_history_size: 0,
            calibration_history_size: 1,
            max_publishers: 1,
            max_nodes: 16,
        }
    }
}

impl StreamSettings {
    /// Default settings under another service prefix (tests use a unique one each).
    pub fn with_prefix(prefix: &str) -> Self {
        Self {
            service_prefix: prefix.to_owned(),
            ..Self::default()
        }
    }

    /// The samples one publisher's data segment preallocates (iceoryx2's rule: every subscriber's
    /// queue and borrows, the history and the publisher's own loans).
    pub fn preallocated_samples(&self, history_size: usize) -> usize {
        self.max_subscribers * (self.subscriber_buffer_size + self.subscriber_max_borrowed_samples)
            + history_size
            + self.max_loaned_samples
    }
}

/// The geometry of one camera's streams.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraStreamSpec {
    pub camera: String,
    /// Frame and depth size in pixels (the depth map has the frame's size).
    pub width: u32,
    pub height: u32,
    pub depth_kind: DepthKind,
    /// Cloud decimation: one point every `cloud_stride` pixels (1 = every pixel).
    pub cloud_stride: u32,
}

impl CameraStreamSpec {
    pub fn frame_len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    pub fn depth_len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    pub fn cloud_columns(&self) -> u32 {
        self.width.div_ceil(self.cloud_stride.max(1))
    }

    pub fn cloud_rows(&self) -> u32 {
        self.height.div_ceil(self.cloud_stride.max(1))
    }

    pub fn cloud_len(&self) -> usize {
        CloudHeader::payload_len_for(self.width, self.height, self.cloud_stride)
    }
}

/// Bytes of shared memory the data segments of one camera's publishers take, estimated from
/// iceoryx2's preallocation rule (samples x (user header + payload)); iceoryx2's own management
/// structures (a few KiB per service) are left out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SharedMemoryBudget {
    pub frame_bytes: usize,
    pub depth_bytes: usize,
    pub cloud_bytes: usize,
    pub calibration_bytes: usize,
}

impl SharedMemoryBudget {
    pub fn new(settings: &StreamSettings, spec: &CameraStreamSpec) -> Self {
        let data_samples = settings.preallocated_samples(settings.data_history_size);
        let chunk = |header: usize, payload: usize| (header + payload).next_multiple_of(8);
        Self {
            frame_bytes: data_samples * chunk(size_of::<FrameHeader>(), spec.frame_len()),
            depth_bytes: data_samples * chunk(size_of::<DepthHeader>(), spec.depth_len() * 4),
            cloud_bytes: data_samples * chunk(size_of::<CloudHeader>(), spec.cloud_len() * 4),
            calibration_bytes: settings.preallocated_samples(settings.calibration_history_size)
                * chunk(0, size_of::<fisheye_depth_wire::Calibration>()),
        }
    }

    pub fn total_bytes(&self) -> usize {
        self.frame_bytes + self.depth_bytes + self.cloud_bytes + self.calibration_bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_follows_the_preallocation_rule() {
        let settings = StreamSettings::default();
        // 8 x (2 + 2) + 0 + 2
        assert_eq!(settings.preallocated_samples(0), 34);
        let spec = CameraStreamSpec {
            camera: "cam0".into(),
            width: 640,
            height: 400,
            depth_kind: DepthKind::Z,
            cloud_stride: 1,
        };
        let budget = SharedMemoryBudget::new(&settings, &spec);
        assert_eq!(budget.frame_bytes, 34 * (64 + 256_000));
        assert_eq!(budget.depth_bytes, 34 * (160 + 1_024_000));
        assert_eq!(budget.cloud_bytes, 34 * (176 + 3_072_000));
        assert!(budget.total_bytes() > 140_000_000);
    }
}
