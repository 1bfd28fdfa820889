use fisheye_depth_wire::WireError;
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::ReceiveError;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;

/// What went wrong while subscribing to a fisheye-depth stream.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClientError {
    #[error("{what} name {name:?} is not a valid iceoryx2 name")]
    InvalidName { what: &'static str, name: String },
    #[error("cannot create the iceoryx2 node of the client")]
    Node(#[source] NodeCreationFailure),
    /// The service speaks another wire format: update the client (or the service).
    #[error(
        "{service:?} speaks wire version {}, this client reads version {expected}",
        found.map_or_else(|| "unknown".to_owned(), |v| v.to_string())
    )]
    WireVersionMismatch {
        service: String,
        expected: u32,
        found: Option<u32>,
    },
    #[error("cannot open {service:?}")]
    Open {
        service: String,
        #[source]
        source: PublishSubscribeOpenError,
    },
    #[error("cannot open the event service of {service:?}")]
    OpenEvent {
        service: String,
        #[source]
        source: EventOpenError,
    },
    #[error("cannot create a subscriber on {service:?}")]
    Subscriber {
        service: String,
        #[source]
        source: SubscriberCreateError,
    },
    #[error("cannot create a listener on {service:?}")]
    Listener {
        service: String,
        #[source]
        source: ListenerCreateError,
    },
    /// Holding more messages than the service allows; drop one before receiving the next.
    #[error("{service:?}: too many messages held at once (the service allows {max})")]
    TooManyHeld { service: String, max: usize },
    #[error("cannot receive from {service:?}")]
    Receive {
        service: String,
        #[source]
        source: ReceiveError,
    },
    #[error("cannot wait on {service:?}")]
    Wait {
        service: String,
        #[source]
        source: ListenerWaitError,
    },
    /// The listener's file descriptor could not be registered with the tokio reactor (or
    /// duplicated for it).
    #[cfg(feature = "tokio")]
    #[error("cannot register the listener of {service:?} with the tokio reactor")]
    Register {
        service: String,
        #[source]
        source: std::io::Error,
    },
    /// A message whose header disagrees with its payload; it was dropped.
    #[error("{service:?} sent an invalid message")]
    InvalidMessage {
        service: String,
        #[source]
        source: WireError,
    },
}

impl ClientError {
    /// One message was refused (its header disagreed with its payload) and dropped: the
    /// subscriber counts it and the next receive goes on. Every other error is about the
    /// subscription itself.
    pub fn is_invalid_message(&self) -> bool {
        matches!(self, Self::InvalidMessage { .. })
    }
}
