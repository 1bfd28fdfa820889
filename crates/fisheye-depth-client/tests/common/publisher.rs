//! A depth publisher made of bare iceoryx2 calls, for the SDK's own tests (the service's
//! publisher lives in the root crate, which the SDK must not depend on). It opens the service as
//! the service does (payload and header types, the wire-version attribute, an event service
//! notified after each send) and lets a test pick each message's sequence number and size, so
//! gaps and invalid headers are easy to make.

use fisheye_depth_client::wire::{attribute, DepthHeader, Stream, WIRE_VERSION};
use fisheye_depth_client::Ipc;
use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::{AttributeVerifier, ServiceName};
use iceoryx2::service::port_factory::event::PortFactory as EventPortFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

pub const CAMERA: &str = "cam0";
pub const WIDTH: u32 = 8;
pub const HEIGHT: u32 = 4;
/// Messages a subscriber may queue before it loses the oldest.
pub const BUFFER: usize = 8;

/// A service prefix no other test (or test run) uses.
pub fn unique_prefix(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!(
        "fisheye-depth-client-test-{test}-{}-{nanos}",
        std::process::id()
    )
}

/// Fields drop in order: the ports, then the services, then the node.
pub struct DepthPublisher {
    notifier: Notifier<Ipc>,
    publisher: Publisher<Ipc, [f32], DepthHeader>,
    _event: EventPortFactory<Ipc>,
    _service: PortFactory<Ipc, [f32], DepthHeader>,
    _node: Node<Ipc>,
}

impl DepthPublisher {
    pub fn new(prefix: &str) -> Self {
        let node = NodeBuilder::new()
            .config(&Config::default())
            .create::<Ipc>()
            .expect("node");
        let service_name = fisheye_depth_client::wire::service_name_with_prefix(
            prefix,
            CAMERA,
            Stream::Depth.name(),
        );
        let name = ServiceName::new(&service_name).expect("service name");
        let key = attribute::WIRE_VERSION.try_into().expect("key");
        let value = WIRE_VERSION.to_string().as_str().try_into().expect("value");
        let verifier = AttributeVerifier::new()
            .require(&key, &value)
            .expect("attribute");
        let service = node
            .service_builder(&name)
            .publish_subscribe::<[f32]>()
            .user_header::<DepthHeader>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(BUFFER)
            .open_or_create_with_attributes(&verifier)
            .expect("service");
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len((WIDTH * HEIGHT) as usize)
            .create()
            .expect("publisher");
        let event = node
            .service_builder(&name)
            .event()
            .open_or_create()
            .expect("event service");
        let notifier = event.notifier_builder().create().expect("notifier");
        Self {
            notifier,
            publisher,
            _event: event,
            _service: service,
            _node: node,
        }
    }

    /// Sends a depth map of `value` with this sequence number and notifies.
    pub fn send(&self, sequence: u64, value: f32) {
        self.send_with_width(sequence, value, WIDTH);
    }

    /// As `send`, with a header that claims `width` (another width than `WIDTH` is invalid: the
    /// header disagrees with the payload's length).
    pub fn send_with_width(&self, sequence: u64, value: f32, width: u32) {
        let mut sample = self
            .publisher
            .loan_slice((WIDTH * HEIGHT) as usize)
            .expect("loan");
        *sample.user_header_mut() = DepthHeader {
            sequence,
            width,
            height: HEIGHT,
            ..DepthHeader::default()
        };
        sample.payload_mut().fill(value);
        sample.send().expect("send");
        self.notifier.notify().expect("notify");
    }
}
