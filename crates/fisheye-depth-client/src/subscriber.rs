//! A subscriber of one stream that validates, counts losses and reconnects.

use core::fmt;
use std::sync::Arc;
use std::time::{Duration, Instant};

use fisheye_depth_wire::{attribute, WIRE_VERSION};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::port::ReceiveError;
use iceoryx2::prelude::{AttributeVerifier, MessagingPattern, PortFactory as _, ServiceName};
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::Service as _;

use crate::stream::StreamKind;
use crate::{ClientError, Ipc};

/// How often a disconnected subscriber tries to open the service again.
const RECONNECT_INTERVAL: Duration = Duration::from_millis(50);
/// Longest single sleep on the listener: a bound on how late a missed wake-up (or a publisher
/// that went away) is noticed.
pub(crate) const WAIT_SLICE: Duration = Duration::from_millis(100);
/// How often a stalled subscriber removes dead nodes, so a crashed publisher is seen as gone.
const DEAD_NODE_CHECK_INTERVAL: Duration = Duration::from_millis(500);
/// A stream is stalled (and its publisher worth checking on) after this long without a message,
/// or after four of its usual gaps if it is slower (a depth stream can be ~1 fps): a stream that
/// delivers is alive, and listing nodes costs thousands of allocations.
const STALL_BEFORE_DEAD_NODE_CHECK: Duration = Duration::from_secs(2);
const STALL_GAPS: u32 = 4;

/// Counters of one subscriber since it was created.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SubscriberStats {
    /// Messages handed out.
    pub received: u64,
    /// Messages that never reached this subscriber (gaps in the sequence numbers): it was slower
    /// than the publisher and the oldest were overwritten.
    pub lost: u64,
    /// Messages `recv_latest` passed over to return the newest.
    pub skipped: u64,
    /// Messages refused because their header disagreed with their payload.
    pub invalid: u64,
    /// Times the service was opened again after it went away.
    pub reconnects: u64,
    /// Times a new publisher (a restarted service) started sending.
    pub publisher_changes: u64,
}

/// A received message, zero-copy: header and data lie in shared memory and stay valid (and
/// unchanged) while this value lives. Drop it soon: the service lends each subscriber only a few.
pub struct Message<K: StreamKind> {
    sample: Sample<Ipc, K::Payload, K::Header>,
}

impl<K: StreamKind> Message<K> {
    pub fn header(&self) -> &K::Header {
        K::header(&self.sample)
    }

    /// The payload: `&[u8]` pixels, `&[f32]` depth or xyz, or the `&Calibration`.
    pub fn data(&self) -> &K::Payload {
        K::payload(&self.sample)
    }
}

impl<K: StreamKind> fmt::Debug for Message<K> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Message")
            .field("header", self.header())
            .finish_non_exhaustive()
    }
}

struct Connection<K: StreamKind> {
    service: PortFactory<Ipc, K::Payload, K::Header>,
    subscriber: IoxSubscriber<Ipc, K::Payload, K::Header>,
    listener: Listener<Ipc>,
    max_borrowed: usize,
    /// Whether a publisher was seen on this connection (so its absence means it went away).
    had_publisher: bool,
}

/// A subscriber of one stream of one camera (see [`crate::Client`]).
pub struct Subscriber<K: StreamKind> {
    node: Arc<Node<Ipc>>,
    service_name: String,
    name: ServiceName,
    connection: Option<Connection<K>>,
    last_connect_attempt: Option<Instant>,
    last_dead_node_check: Instant,
    last_message: Option<Instant>,
    /// Running mean of the time between messages.
    usual_gap: Duration,
    last_sequence: Option<u64>,
    last_origin: Option<u128>,
    ever_connected: bool,
    /// Counts the connections made, so that a waiter bound to one connection's listener (the
    /// async subscriber's registration) notices that it was replaced.
    connection_id: u64,
    stats: SubscriberStats,
    /// Messages this subscriber queues before the oldest is lost (`None`: the service's maximum,
    /// `[streams] subscriber-buffer-size`).
    buffer_size: Option<usize>,
}

impl<K: StreamKind> Subscriber<K> {
    pub(crate) fn new(
        node: Arc<Node<Ipc>>,
        service_name: String,
        buffer_size: Option<usize>,
    ) -> Result<Self, ClientError> {
        let name = ServiceName::new(&service_name).map_err(|_| ClientError::InvalidName {
            what: "service",
            name: service_name.clone(),
        })?;
        let mut subscriber = Self {
            node,
            service_name,
            name,
            connection: None,
            last_connect_attempt: None,
            last_dead_node_check: Instant::now(),
            last_message: None,
            usual_gap: Duration::ZERO,
            last_sequence: None,
            last_origin: None,
            ever_connected: false,
            connection_id: 0,
            stats: SubscriberStats::default(),
            buffer_size,
        };
        subscriber.connection = subscriber.connect()?;
        Ok(subscriber)
    }

    pub fn service_name(&self) -> &str {
        &self.service_name
    }

    pub fn stats(&self) -> SubscriberStats {
        self.stats
    }

    /// Whether the service is open now (it may not be running yet, or be restarting).
    pub fn is_connected(&self) -> bool {
        self.connection.is_some()
    }

    /// The next message, if one is waiting; never blocks.
    pub fn try_recv(&mut self) -> Result<Option<Message<K>>, ClientError> {
        if self.connection.is_none() {
            self.reconnect_if_due()?;
        }
        self.take()
    }

    /// The next message, waiting up to `timeout` for one; `None` when none came.
    pub fn recv(&mut self, timeout: Duration) -> Result<Option<Message<K>>, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.clear_wakeups()?;
            if let Some(message) = self.try_recv()? {
                return Ok(Some(message));
            }
            let Some(remaining) = deadline.checked_duration_since(Instant::now()) else {
                return Ok(None);
            };
            if remaining.is_zero() {
                return Ok(None);
            }
            self.wait(remaining.min(WAIT_SLICE))?;
        }
    }

    /// The newest message, waiting up to `timeout` for one: older waiting messages are dropped
    /// and counted in [`SubscriberStats::skipped`]. Drop the previous message before calling.
    pub fn recv_latest(&mut self, timeout: Duration) -> Result<Option<Message<K>>, ClientError> {
        let Some(newest) = self.recv(timeout)? else {
            return Ok(None);
        };
        self.skip_to_newest(newest).map(Some)
    }

    /// Drains the queue behind `newest`, keeping the last message; the older one is dropped
    /// before the next receive, so at most two are borrowed at once.
    pub(crate) fn skip_to_newest(
        &mut self,
        mut newest: Message<K>,
    ) -> Result<Message<K>, ClientError> {
        while let Some(next) = self.take()? {
            newest = next;
            self.stats.skipped += 1;
        }
        Ok(newest)
    }

    /// The listener of the current connection and which connection it is (see
    /// `connection_id`); `None` while disconnected.
    #[cfg_attr(not(feature = "tokio"), allow(dead_code))]
    pub(crate) fn listener(&self) -> Option<(u64, &Listener<Ipc>)> {
        self.connection
            .as_ref()
            .map(|connection| (self.connection_id, &connection.listener))
    }

    /// How long until a disconnected subscriber tries to open the service again.
    #[cfg_attr(not(feature = "tokio"), allow(dead_code))]
    pub(crate) fn reconnect_due_in(&self) -> Duration {
        self.last_connect_attempt.map_or(Duration::ZERO, |at| {
            RECONNECT_INTERVAL.saturating_sub(at.elapsed())
        })
    }

    /// Consumes the listener's pending notifications, so that the next wait sleeps until a new
    /// one.
    pub(crate) fn clear_wakeups(&mut self) -> Result<(), ClientError> {
        if let Some(connection) = &self.connection {
            connection
                .listener
                .try_wait(|_| {})
                .map_err(|source| ClientError::Wait {
                    service: self.service_name.clone(),
                    source,
                })?;
        }
        Ok(())
    }

    fn wait(&mut self, duration: Duration) -> Result<(), ClientError> {
        match &self.connection {
            Some(connection) => {
                connection
                    .listener
                    .timed_wait(|_| {}, duration)
                    .map_err(|source| ClientError::Wait {
                        service: self.service_name.clone(),
                        source,
                    })?;
                self.drop_connection_if_publisher_gone();
            }
            None => std::thread::sleep(duration.min(RECONNECT_INTERVAL)),
        }
        Ok(())
    }

    /// Receives one message and validates it.
    fn take(&mut self) -> Result<Option<Message<K>>, ClientError> {
        let Some(connection) = &self.connection else {
            return Ok(None);
        };
        let sample = match K::receive(&connection.subscriber) {
            Ok(Some(sample)) => sample,
            Ok(None) => return Ok(None),
            Err(ReceiveError::ExceedsMaxBorrows) => {
                return Err(ClientError::TooManyHeld {
                    service: self.service_name.clone(),
                    max: connection.max_borrowed,
                })
            }
            Err(source) => {
                // A broken connection: open the service again on the next call.
                self.connection = None;
                return Err(ClientError::Receive {
                    service: self.service_name.clone(),
                    source,
                });
            }
        };
        if let Err(source) = K::validate(&sample) {
            self.stats.invalid += 1;
            return Err(ClientError::InvalidMessage {
                service: self.service_name.clone(),
                source,
            });
        }
        self.count(&sample);
        Ok(Some(Message { sample }))
    }

    fn count(&mut self, sample: &Sample<Ipc, K::Payload, K::Header>) {
        self.stats.received += 1;
        let now = Instant::now();
        if let Some(previous) = self.last_message {
            let gap = now - previous;
            self.usual_gap = if self.usual_gap.is_zero() {
                gap
            } else {
                (self.usual_gap * 7 + gap) / 8
            };
        }
        self.last_message = Some(now);
        let origin = sample.origin().value();
        if self.last_origin.is_some_and(|last| last != origin) {
            self.stats.publisher_changes += 1;
            self.last_sequence = None;
        }
        self.last_origin = Some(origin);
        if let Some(sequence) = K::sequence(sample) {
            if let Some(last) = self.last_sequence {
                if sequence > last {
                    self.stats.lost += sequence - last - 1;
                }
            }
            self.last_sequence = Some(sequence);
        }
    }

    /// A publisher that went away (ended, or crashed and was cleaned up) leaves a service that
    /// only its subscribers keep alive; letting go of it lets a restarted service create it anew
    /// (possibly with other sizes).
    pub(crate) fn drop_connection_if_publisher_gone(&mut self) {
        let stall = STALL_BEFORE_DEAD_NODE_CHECK.max(self.usual_gap * STALL_GAPS);
        let stalled = self.last_message.is_none_or(|at| at.elapsed() >= stall);
        if stalled && self.last_dead_node_check.elapsed() >= DEAD_NODE_CHECK_INTERVAL {
            self.last_dead_node_check = Instant::now();
            // Removes a crashed publisher's port, so it stops counting as connected.
            let _ = self.node.try_cleanup_dead_nodes();
        }
        let Some(connection) = &mut self.connection else {
            return;
        };
        let publishers = connection.service.dynamic_config().number_of_publishers();
        if publishers > 0 {
            connection.had_publisher = true;
        } else if connection.had_publisher && !connection.subscriber.has_samples().unwrap_or(false)
        {
            self.connection = None;
        }
    }

    fn reconnect_if_due(&mut self) -> Result<(), ClientError> {
        if self
            .last_connect_attempt
            .is_some_and(|at| at.elapsed() < RECONNECT_INTERVAL)
        {
            return Ok(());
        }
        self.connection = self.connect()?;
        Ok(())
    }

    /// Opens the service, `None` when it is not (yet, or no longer) there.
    fn connect(&mut self) -> Result<Option<Connection<K>>, ClientError> {
        self.last_connect_attempt = Some(Instant::now());
        let verifier = Self::verifier()?;
        let service = match K::open(&self.node, &self.name, &verifier) {
            Ok(service) => service,
            Err(
                PublishSubscribeOpenError::DoesNotExist
                | PublishSubscribeOpenError::IsMarkedForDestruction
                | PublishSubscribeOpenError::HangsInCreation
                | PublishSubscribeOpenError::ServiceInCorruptedState,
            ) => return Ok(None),
            Err(
                source @ (PublishSubscribeOpenError::IncompatibleTypes
                | PublishSubscribeOpenError::IncompatibleAttributes),
            ) => return Err(self.mismatch_error(source)),
            Err(source) => {
                return Err(ClientError::Open {
                    service: self.service_name.clone(),
                    source,
                })
            }
        };
        let event = match self.node.service_builder(&self.name).event().open() {
            Ok(event) => event,
            Err(EventOpenError::DoesNotExist | EventOpenError::IsMarkedForDestruction) => {
                return Ok(None)
            }
            Err(source) => {
                return Err(ClientError::OpenEvent {
                    service: self.service_name.clone(),
                    source,
                })
            }
        };
        let listener =
            event
                .listener_builder()
                .create()
                .map_err(|source| ClientError::Listener {
                    service: self.service_name.clone(),
                    source,
                })?;
        // Never more than the service allows (iceoryx2 refuses that).
        let service_max = service.static_config().subscriber_max_buffer_size();
        let buffer_size = self
            .buffer_size
            .map_or(service_max, |n| n.clamp(1, service_max));
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer_size)
            .create()
            .map_err(|source| ClientError::Subscriber {
                service: self.service_name.clone(),
                source,
            })?;
        let max_borrowed = service.static_config().subscriber_max_borrowed_samples();
        // A publisher there at connection time counts as seen: a subscriber that always finds a
        // message waiting (and so never waits, where the count is read) would otherwise never
        // notice that it went away.
        let had_publisher = service.dynamic_config().number_of_publishers() > 0;
        if self.ever_connected {
            self.stats.reconnects += 1;
        }
        self.ever_connected = true;
        self.connection_id += 1;
        Ok(Some(Connection {
            service,
            subscriber,
            listener,
            max_borrowed,
            had_publisher,
        }))
    }

    fn verifier() -> Result<AttributeVerifier, ClientError> {
        let invalid = |_| ClientError::InvalidName {
            what: "attribute",
            name: attribute::WIRE_VERSION.to_owned(),
        };
        let key = attribute::WIRE_VERSION.try_into().map_err(invalid)?;
        let value = WIRE_VERSION
            .to_string()
            .as_str()
            .try_into()
            .map_err(invalid)?;
        AttributeVerifier::new()
            .require(&key, &value)
            .map_err(|_| ClientError::InvalidName {
                what: "attribute",
                name: attribute::WIRE_VERSION.to_owned(),
            })
    }

    /// Reads the wire version the existing service declares, to say which side is out of date.
    fn mismatch_error(&self, source: PublishSubscribeOpenError) -> ClientError {
        let found = Ipc::details(
            &self.name,
            self.node.config(),
            MessagingPattern::PublishSubscribe,
        )
        .ok()
        .flatten()
        .and_then(|details| {
            let key = attribute::WIRE_VERSION.try_into().ok()?;
            let value = details.static_details.attributes().key_value(&key, 0)?;
            value.to_string().parse::<u32>().ok()
        });
        match found {
            Some(found) if found == WIRE_VERSION => ClientError::Open {
                service: self.service_name.clone(),
                source,
            },
            found => ClientError::WireVersionMismatch {
                service: self.service_name.clone(),
                expected: WIRE_VERSION,
                found,
            },
        }
    }
}

impl<K: StreamKind> fmt::Debug for Subscriber<K> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Subscriber")
            .field("service_name", &self.service_name)
            .field("connected", &self.connection.is_some())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}
