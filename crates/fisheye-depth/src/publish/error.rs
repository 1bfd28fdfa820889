//! Errors of the service side of the streams, one variant per failing step, each naming the
//! service it concerns.

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::node::NodeListFailure;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::notifier::NotifierNotifyError;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::{LoanError, SendError};
use iceoryx2::service::attribute::AttributeDefinitionError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PublishError {
    #[error("{what} name {name:?} is not a valid iceoryx2 name")]
    InvalidName { what: &'static str, name: String },
    #[error("camera {camera:?}: {field} = {found} must be in 1..={max}")]
    InvalidSpec {
        camera: String,
        field: &'static str,
        found: u32,
        max: u32,
    },
    #[error("cannot create the iceoryx2 node {node:?}")]
    Node {
        node: String,
        #[source]
        source: NodeCreationFailure,
    },
    #[error("cannot list the iceoryx2 nodes to remove dead ones")]
    NodeList(#[source] NodeListFailure),
    #[error("service attribute {key} = {value:?} is not a valid iceoryx2 attribute")]
    InvalidAttribute { key: &'static str, value: String },
    #[error("cannot define service attribute {key}")]
    Attribute {
        key: &'static str,
        #[source]
        source: AttributeDefinitionError,
    },
    #[error(
        "cannot create or open service {service:?} (an existing one with other sizes or \
         attributes is still held by its subscribers?)"
    )]
    Service {
        service: String,
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    #[error("cannot create or open event service {service:?}")]
    Event {
        service: String,
        #[source]
        source: EventOpenOrCreateError,
    },
    #[error(
        "camera {camera:?} is already published on {service:?} by another process (a second \
         fisheye-depth instance?)"
    )]
    AlreadyPublished { camera: String, service: String },
    #[error(
        "camera {camera:?}: its streams need {needed_bytes} bytes of shared memory but {dir} has \
         {available_bytes} free; lower [streams] max-subscribers / subscriber-buffer-size / \
         history-size or cloud resolution (cloud-stride), or enlarge {dir}"
    )]
    SharedMemoryTooSmall {
        camera: String,
        needed_bytes: usize,
        available_bytes: u64,
        dir: &'static str,
    },
    #[error("cannot create the publisher of {service:?}")]
    Publisher {
        service: String,
        #[source]
        source: PublisherCreateError,
    },
    #[error("cannot create the notifier of {service:?}")]
    Notifier {
        service: String,
        #[source]
        source: NotifierCreateError,
    },
    #[error("{service:?}: a payload of {found} elements, expected the stream's {expected}")]
    PayloadLength {
        service: String,
        expected: usize,
        found: usize,
    },
    #[error("cannot loan a sample from {service:?}")]
    Loan {
        service: String,
        #[source]
        source: LoanError,
    },
    #[error("cannot send on {service:?}")]
    Send {
        service: String,
        #[source]
        source: SendError,
    },
    #[error("cannot update the subscriber connections of {service:?}")]
    Connections {
        service: String,
        #[source]
        source: iceoryx2::port::update_connections::ConnectionFailure,
    },
    #[error("cannot notify the subscribers of {service:?}")]
    Notify {
        service: String,
        #[source]
        source: NotifierNotifyError,
    },
    #[error("calibration of camera {camera:?} is invalid")]
    Calibration {
        camera: String,
        #[source]
        source: fisheye_depth_wire::WireError,
    },
}
