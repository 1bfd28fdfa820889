//! The service side of the shared-memory streams: per camera a frame, depth, cloud and calibration
//! publish-subscribe service over iceoryx2, each paired with an event service that wakes the
//! subscribers (iceoryx2 publishing notifies no one).
//!
//! Invariants:
//! - Every size is fixed when a service is created: slice payloads are exactly the frame, depth
//!   and cloud size, with the `Static` allocation strategy, so nothing grows at run time.
//! - Latest frame wins: safe overflow is on, a slow subscriber loses its oldest sample, and the
//!   publisher never blocks on a subscriber.
//! - One publisher per service: a second instance of the service on the same camera is refused
//!   with [`PublishError::AlreadyPublished`].
//!
//! The client half (subscribers, reconnection, validation) is the `fisheye-depth-client` crate;
//! the inference worker uses its `FrameSubscriber::recv_latest` ([`StreamNode::frame_subscriber`]).

mod error;
mod publisher;
mod settings;

use std::time::Duration;

use fisheye_depth_wire::{
    attribute, Calibration, CloudHeader, DepthHeader, FrameHeader, PixelFormat, Stream,
    MAX_DIMENSION, WIRE_VERSION,
};
use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeState};
use iceoryx2::prelude::{
    ipc_threadsafe, AllocationStrategy, AttributeVerifier, CallbackProgression, NodeName,
    ServiceName, ZeroCopySend,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

pub use error::PublishError;
pub use publisher::{CalibrationPublisher, Loan, PlainElement, Stamped, StreamPublisher};
pub use settings::{CameraStreamSpec, SharedMemoryBudget, StreamSettings};

/// The iceoryx2 service flavour: inter-process, with ports that may move between threads (the
/// capture thread and the inference worker each own some). It shares memory layouts and names
/// with plain `ipc`, so clients of either kind see each other.
pub type Ipc = ipc_threadsafe::Service;

pub type FramePublisher = StreamPublisher<FrameHeader, u8>;
pub type DepthPublisher = StreamPublisher<DepthHeader, f32>;
pub type CloudPublisher = StreamPublisher<CloudHeader, f32>;

/// How long creating a service is retried while an old one of the same name is being torn down.
const SERVICE_RETRY_TIMEOUT: Duration = Duration::from_secs(2);

/// This process's iceoryx2 node: creates the services of each camera.
#[derive(Debug)]
pub struct StreamNode {
    node: Node<Ipc>,
    settings: StreamSettings,
    dead_nodes_removed: usize,
}

impl StreamNode {
    /// Creates the node after removing what crashed processes left behind (dead nodes' ports
    /// would otherwise count against `max_publishers` and keep their memory).
    pub fn new(settings: StreamSettings) -> Result<Self, PublishError> {
        quiet_iceoryx2_logging();
        let node_name =
            NodeName::new(&settings.node_name).map_err(|_| PublishError::InvalidName {
                what: "node",
                name: settings.node_name.clone(),
            })?;
        // An explicit default config: iceoryx2 then does not look for config files (and does not
        // warn on each start that it found none).
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&Config::default())
            .create::<Ipc>()
            .map_err(|source| PublishError::Node {
                node: settings.node_name.clone(),
                source,
            })?;
        let dead_nodes_removed = remove_dead_nodes(node.config())?;
        if dead_nodes_removed > 0 {
            tracing::info!(
                dead_nodes_removed,
                "removed the resources of dead iceoryx2 nodes"
            );
        }
        Ok(Self {
            node,
            settings,
            dead_nodes_removed,
        })
    }

    pub fn settings(&self) -> &StreamSettings {
        &self.settings
    }

    /// Dead nodes whose resources were removed at start.
    pub fn dead_nodes_removed(&self) -> usize {
        self.dead_nodes_removed
    }

    /// The inference worker's frame subscriber: `recv_latest(timeout)` waits (on the frame
    /// service's event, no polling) and returns the newest frame, dropping and counting older
    /// ones (`stats().skipped`; `stats().lost` counts frames overwritten before it looked).
    /// Validated like any client's; drop the previous frame before the next call.
    pub fn frame_subscriber(
        &self,
        camera: &str,
    ) -> Result<fisheye_depth_client::FrameSubscriber, fisheye_depth_client::ClientError> {
        fisheye_depth_client::Client::new(&self.settings.service_prefix)?.frames(camera)
    }

    pub fn service_name(&self, camera: &str, stream: Stream) -> String {
        fisheye_depth_wire::service_name_with_prefix(
            &self.settings.service_prefix,
            camera,
            stream.name(),
        )
    }

    /// Creates (or joins, when subscribers keep them alive across a restart) the four services of
    /// one camera and their publishers (the daemon running capture and inference in one process).
    pub fn camera(&self, spec: &CameraStreamSpec) -> Result<CameraPublishers, PublishError> {
        let capture = self.capture_publishers(spec)?;
        let depth = self.depth_publishers(spec)?;
        let budget = SharedMemoryBudget::new(&self.settings, spec);
        Ok(CameraPublishers {
            frame: capture.frame,
            calibration: capture.calibration,
            depth: depth.depth,
            cloud: depth.cloud,
            budget,
        })
    }

    /// The frame and calibration services of one camera: what a capture process publishes.
    pub fn capture_publishers(
        &self,
        spec: &CameraStreamSpec,
    ) -> Result<CapturePublishers, PublishError> {
        check_spec(spec)?;
        let budget = SharedMemoryBudget::new(&self.settings, spec);
        check_free_shared_memory(&spec.camera, budget.frame_bytes + budget.calibration_bytes)?;
        let common = common_attributes(spec);
        let frame_template = FrameHeader {
            width: spec.width,
            height: spec.height,
            stride_bytes: spec.width,
            pixel_format: PixelFormat::Gray8 as u32,
            ..FrameHeader::default()
        };
        let frame = self.data_publisher::<FrameHeader, u8>(
            spec,
            Stream::Frame,
            spec.frame_len(),
            &attributes(
                &common,
                &[(attribute::FORMAT, PixelFormat::Gray8.name().into())],
            ),
            frame_template,
        )?;
        let calibration = self.calibration_publisher(
            spec,
            &attributes(&common, &[(attribute::FORMAT, "calibration".into())]),
        )?;
        tracing::info!(
            camera = %spec.camera,
            frame_bytes = budget.frame_bytes,
            calibration_bytes = budget.calibration_bytes,
            "shared-memory budget of the frame and calibration streams"
        );
        Ok(CapturePublishers { frame, calibration })
    }

    /// The depth and cloud services of one camera: what an inference worker publishes.
    pub fn depth_publishers(
        &self,
        spec: &CameraStreamSpec,
    ) -> Result<DepthPublishers, PublishError> {
        check_spec(spec)?;
        let budget = SharedMemoryBudget::new(&self.settings, spec);
        check_free_shared_memory(&spec.camera, budget.depth_bytes + budget.cloud_bytes)?;
        let common = common_attributes(spec);
        let depth_kind = (attribute::DEPTH_KIND, spec.depth_kind.name().to_owned());
        let depth_template = DepthHeader {
            width: spec.width,
            height: spec.height,
            depth_kind: spec.depth_kind as u32,
            ..DepthHeader::default()
        };
        let depth = self.data_publisher::<DepthHeader, f32>(
            spec,
            Stream::Depth,
            spec.depth_len(),
            &attributes(
                &common,
                &[(attribute::FORMAT, "f32".into()), depth_kind.clone()],
            ),
            depth_template,
        )?;
        let cloud_template = CloudHeader {
            width: spec.width,
            height: spec.height,
            depth_kind: spec.depth_kind as u32,
            stride: spec.cloud_stride,
            columns: spec.cloud_columns(),
            rows: spec.cloud_rows(),
            ..CloudHeader::default()
        };
        let cloud = self.data_publisher::<CloudHeader, f32>(
            spec,
            Stream::Cloud,
            spec.cloud_len(),
            &attributes(
                &common,
                &[
                    (attribute::FORMAT, "xyz-f32".into()),
                    depth_kind,
                    (attribute::CLOUD_STRIDE, spec.cloud_stride.to_string()),
                ],
            ),
            cloud_template,
        )?;
        tracing::info!(
            camera = %spec.camera,
            depth_bytes = budget.depth_bytes,
            cloud_bytes = budget.cloud_bytes,
            "shared-memory budget of the depth and cloud streams"
        );
        Ok(DepthPublishers { depth, cloud })
    }

    fn verifier(pairs: &[(&'static str, String)]) -> Result<AttributeVerifier, PublishError> {
        let mut verifier = AttributeVerifier::new();
        for (key, value) in pairs {
            let invalid = |_| PublishError::InvalidAttribute {
                key,
                value: value.clone(),
            };
            let key_name = (*key).try_into().map_err(invalid)?;
            let value_name = value.as_str().try_into().map_err(invalid)?;
            verifier = verifier
                .require(&key_name, &value_name)
                .map_err(|source| PublishError::Attribute { key, source })?;
        }
        Ok(verifier)
    }

    fn data_publisher<H, T>(
        &self,
        spec: &CameraStreamSpec,
        stream: Stream,
        payload_len: usize,
        attributes: &[(&'static str, String)],
        template: H,
    ) -> Result<StreamPublisher<H, T>, PublishError>
    where
        H: publisher::Stamped + Copy + Default + core::fmt::Debug + ZeroCopySend + 'static,
        T: publisher::PlainElement,
    {
        let service_name = self.service_name(&spec.camera, stream);
        let name = Self::iceoryx_name(&service_name)?;
        let verifier = Self::verifier(attributes)?;
        let settings = &self.settings;
        let service: PortFactory<Ipc, [T], H> = retry_service(&service_name, || {
            self.node
                .service_builder(&name)
                .publish_subscribe::<[T]>()
                .user_header::<H>()
                .enable_safe_overflow(true)
                .max_publishers(settings.max_publishers)
                .max_subscribers(settings.max_subscribers)
                .subscriber_max_buffer_size(settings.subscriber_buffer_size)
                .subscriber_max_borrowed_samples(settings.subscriber_max_borrowed_samples)
                .history_size(settings.data_history_size)
                .max_nodes(settings.max_nodes)
                .open_or_create_with_attributes(&verifier)
        })?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(payload_len)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(settings.max_loaned_samples)
            .create()
            .map_err(|source| Self::publisher_error(spec, &service_name, source))?;
        let notifier = self.notifier(&name, &service_name)?;
        Ok(StreamPublisher::new(
            service_name,
            service,
            publisher,
            notifier,
            payload_len,
            template,
        ))
    }

    fn calibration_publisher(
        &self,
        spec: &CameraStreamSpec,
        attributes: &[(&'static str, String)],
    ) -> Result<CalibrationPublisher, PublishError> {
        let service_name = self.service_name(&spec.camera, Stream::Calibration);
        let name = Self::iceoryx_name(&service_name)?;
        let verifier = Self::verifier(attributes)?;
        let settings = &self.settings;
        let service = retry_service(&service_name, || {
            self.node
                .service_builder(&name)
                .publish_subscribe::<Calibration>()
                .enable_safe_overflow(true)
                .max_publishers(settings.max_publishers)
                .max_subscribers(settings.max_subscribers)
                .subscriber_max_buffer_size(settings.subscriber_buffer_size)
                .subscriber_max_borrowed_samples(settings.subscriber_max_borrowed_samples)
                .history_size(settings.calibration_history_size)
                .max_nodes(settings.max_nodes)
                .open_or_create_with_attributes(&verifier)
        })?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(settings.max_loaned_samples)
            .create()
            .map_err(|source| Self::publisher_error(spec, &service_name, source))?;
        let notifier = self.notifier(&name, &service_name)?;
        Ok(CalibrationPublisher::new(
            service_name,
            spec.camera.clone(),
            service,
            publisher,
            notifier,
        ))
    }

    fn publisher_error(
        spec: &CameraStreamSpec,
        service_name: &str,
        source: iceoryx2::port::publisher::PublisherCreateError,
    ) -> PublishError {
        if source == iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers
        {
            PublishError::AlreadyPublished {
                camera: spec.camera.clone(),
                service: service_name.to_owned(),
            }
        } else {
            PublishError::Publisher {
                service: service_name.to_owned(),
                source,
            }
        }
    }

    fn notifier(
        &self,
        name: &ServiceName,
        service_name: &str,
    ) -> Result<iceoryx2::port::notifier::Notifier<Ipc>, PublishError> {
        let settings = &self.settings;
        let event = self
            .node
            .service_builder(name)
            .event()
            .max_notifiers(settings.max_publishers + 1)
            // Every subscriber has a listener, and the service's own worker may listen too.
            .max_listeners(settings.max_subscribers + 1)
            .max_nodes(settings.max_nodes)
            .open_or_create()
            .map_err(|source| PublishError::Event {
                service: service_name.to_owned(),
                source,
            })?;
        event
            .notifier_builder()
            .create()
            .map_err(|source| PublishError::Notifier {
                service: service_name.to_owned(),
                source,
            })
    }

    fn iceoryx_name(service_name: &str) -> Result<ServiceName, PublishError> {
        ServiceName::new(service_name).map_err(|_| PublishError::InvalidName {
            what: "service",
            name: service_name.to_owned(),
        })
    }
}

/// The publishers of a capture process (or thread) for one camera.
#[derive(Debug)]
pub struct CapturePublishers {
    pub frame: FramePublisher,
    pub calibration: CalibrationPublisher,
}

/// The publishers of an inference worker for one camera.
#[derive(Debug)]
pub struct DepthPublishers {
    pub depth: DepthPublisher,
    pub cloud: CloudPublisher,
}

/// The publishers of one camera. The capture thread takes `frame` and `calibration`, the
/// inference worker `depth` and `cloud` (each is `Send`).
#[derive(Debug)]
pub struct CameraPublishers {
    pub frame: FramePublisher,
    pub depth: DepthPublisher,
    pub cloud: CloudPublisher,
    pub calibration: CalibrationPublisher,
    pub budget: SharedMemoryBudget,
}

fn common_attributes(spec: &CameraStreamSpec) -> [(&'static str, String); 3] {
    [
        (attribute::WIRE_VERSION, WIRE_VERSION.to_string()),
        (attribute::WIDTH, spec.width.to_string()),
        (attribute::HEIGHT, spec.height.to_string()),
    ]
}

/// Where iceoryx2 keeps its shared-memory segments on Linux.
const SHARED_MEMORY_DIR: &str = "/dev/shm";

/// Refuses to start when the shared-memory file system cannot hold `needed_bytes` more: iceoryx2
/// would otherwise fail deep inside service creation, or the process would die with SIGBUS
/// on first touch of a page that tmpfs cannot back.
fn check_free_shared_memory(camera: &str, needed_bytes: usize) -> Result<(), PublishError> {
    let Ok(stats) = rustix::fs::statvfs(SHARED_MEMORY_DIR) else {
        // No /dev/shm to ask (not Linux): iceoryx2 reports its own errors.
        return Ok(());
    };
    let available_bytes = stats.f_bavail.saturating_mul(stats.f_frsize);
    if (needed_bytes as u64) > available_bytes {
        return Err(PublishError::SharedMemoryTooSmall {
            camera: camera.to_owned(),
            needed_bytes,
            available_bytes,
            dir: SHARED_MEMORY_DIR,
        });
    }
    Ok(())
}

fn attributes(
    common: &[(&'static str, String)],
    extra: &[(&'static str, String)],
) -> Vec<(&'static str, String)> {
    common.iter().chain(extra).cloned().collect()
}

fn check_spec(spec: &CameraStreamSpec) -> Result<(), PublishError> {
    for (field, found) in [
        ("width", spec.width),
        ("height", spec.height),
        ("cloud_stride", spec.cloud_stride),
    ] {
        if !(1..=MAX_DIMENSION).contains(&found) {
            return Err(PublishError::InvalidSpec {
                camera: spec.camera.clone(),
                field,
                found,
                max: MAX_DIMENSION,
            });
        }
    }
    Ok(())
}

/// Opens or creates a service, retrying while an old one of the same name is still being torn
/// down by its last user (iceoryx2 reports that as a transient state).
fn retry_service<F, S>(service_name: &str, mut open_or_create: F) -> Result<S, PublishError>
where
    F: FnMut() -> Result<
        S,
        iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
    >,
{
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeCreateError, PublishSubscribeOpenError,
        PublishSubscribeOpenOrCreateError as E,
    };
    let start = std::time::Instant::now();
    loop {
        match open_or_create() {
            Ok(service) => return Ok(service),
            Err(
                E::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IsMarkedForDestruction
                    | PublishSubscribeOpenError::DoesNotExist,
                )
                | E::PublishSubscribeCreateError(
                    PublishSubscribeCreateError::AlreadyExists
                    | PublishSubscribeCreateError::IsBeingCreatedByAnotherInstance,
                )
                | E::SystemInFlux,
            ) if start.elapsed() < SERVICE_RETRY_TIMEOUT => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(source) => {
                return Err(PublishError::Service {
                    service: service_name.to_owned(),
                    source,
                })
            }
        }
    }
}

/// Removes the stale resources of every dead node (a crashed process of any iceoryx2 user on
/// this machine) and returns how many were removed.
fn remove_dead_nodes(config: &Config) -> Result<usize, PublishError> {
    let mut dead = Vec::new();
    Node::<Ipc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(PublishError::NodeList)?;
    let mut removed = 0;
    for view in dead {
        match view.try_remove_stale_resources() {
            Ok(()) => removed += 1,
            // Another process cleaning it up at the same time, or no permission: not ours to fix.
            Err(error) => tracing::debug!(?error, "could not remove a dead iceoryx2 node"),
        }
    }
    Ok(removed)
}

/// iceoryx2 logs to stderr at `Info` by default; keep its warnings and errors unless the user
/// asked for more with `IOX2_LOG_LEVEL`.
pub fn quiet_iceoryx2_logging() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
}
