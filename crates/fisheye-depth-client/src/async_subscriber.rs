//! The async form of [`Subscriber`] (cargo feature `tokio`): the same subscriber, woken through
//! tokio's reactor by the file descriptor of its iceoryx2 event listener instead of a blocking
//! wait on it.

use core::fmt;
use core::future::{poll_fn, Future as _};
use core::pin::Pin;
use core::task::{ready, Context, Poll};
use std::os::fd::{BorrowedFd, OwnedFd};
use std::time::Duration;

use futures_core::Stream;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::FileDescriptorBased;
use tokio::io::unix::AsyncFd;
use tokio::io::Interest;
use tokio::time::{sleep, Instant, Sleep};

use crate::stream::StreamKind;
use crate::subscriber::{Message, Subscriber, SubscriberStats, WAIT_SLICE};
use crate::{ClientError, Ipc};

/// A [`Subscriber`] for async code: [`recv_async`](Self::recv_async) and a [`Stream`] of
/// messages, with the same validation, loss counting and reconnection (it wraps one).
///
/// It sleeps until the publisher's notification makes the listener's file descriptor readable
/// (registered with tokio's reactor, no thread of its own, no polling of the data path). A
/// tokio timer wakes it every 100 ms while the stream is quiet, to notice a publisher that went
/// away, and every 50 ms while disconnected, to open the service again; both as the blocking
/// [`Subscriber::recv`] does.
///
/// It must be polled inside a tokio runtime with the IO and time drivers enabled
/// (`Builder::enable_all`, `#[tokio::main]`); it is `Send`, so any runtime flavour will do.
/// Receiving is cancel-safe: a future dropped before it completed has taken no message.
pub struct AsyncSubscriber<K: StreamKind> {
    inner: Subscriber<K>,
    /// The current connection's listener, registered with the reactor; made on first poll.
    readiness: Option<Readiness>,
    /// The liveness / reconnect timer; made on first poll (it needs the runtime).
    timer: Option<Pin<Box<Sleep>>>,
}

/// A duplicate of one connection's listener descriptor, registered with the reactor. Owning a
/// duplicate keeps the registration independent of the listener: the listener may close its
/// descriptor first (on a reconnection) without the number being reused under the registration.
struct Readiness {
    connection_id: u64,
    fd: AsyncFd<OwnedFd>,
}

impl<K: StreamKind> AsyncSubscriber<K> {
    pub(crate) fn new(inner: Subscriber<K>) -> Self {
        Self {
            inner,
            readiness: None,
            timer: None,
        }
    }

    /// The next message, waiting as long as it takes (wrap it in `tokio::time::timeout` for a
    /// bound). An [`ClientError::InvalidMessage`] is one refused message: the next call goes on.
    pub async fn recv_async(&mut self) -> Result<Message<K>, ClientError> {
        poll_fn(|cx| self.poll_recv(cx)).await
    }

    /// The newest message, waiting for one if none is queued: older queued messages are dropped
    /// and counted in [`SubscriberStats::skipped`]. Drop the previous message before calling.
    pub async fn recv_latest_async(&mut self) -> Result<Message<K>, ClientError> {
        let next = self.recv_async().await?;
        self.inner.skip_to_newest(next)
    }

    /// The next message, if one is waiting; never waits (see [`Subscriber::try_recv`]).
    pub fn try_recv(&mut self) -> Result<Option<Message<K>>, ClientError> {
        self.inner.try_recv()
    }

    /// Polls for the next message: what [`recv_async`](Self::recv_async) and the [`Stream`]
    /// implementation run. On `Pending` the task is woken by the listener or the timer.
    pub fn poll_recv(&mut self, cx: &mut Context<'_>) -> Poll<Result<Message<K>, ClientError>> {
        loop {
            self.inner.clear_wakeups()?;
            if let Some(message) = self.inner.try_recv()? {
                return Poll::Ready(Ok(message));
            }
            if self.poll_listener(cx)?.is_ready() {
                // A notification: something may be queued now (the loop takes it).
                self.inner.drop_connection_if_publisher_gone();
                continue;
            }
            let tick = self.tick();
            let timer = self.timer.get_or_insert_with(|| Box::pin(sleep(tick)));
            ready!(timer.as_mut().poll(cx));
            if self.inner.is_connected() {
                self.inner.drop_connection_if_publisher_gone();
            }
            let tick = self.tick();
            if let Some(timer) = &mut self.timer {
                timer.as_mut().reset(Instant::now() + tick);
            }
        }
    }

    /// When the timer should wake a quiet subscriber next: after a wait slice while connected
    /// (to check on the publisher), when the next reconnection is due while not.
    fn tick(&self) -> Duration {
        if self.inner.is_connected() {
            WAIT_SLICE
        } else {
            self.inner.reconnect_due_in()
        }
    }

    /// Ready (and the readiness consumed) when the current connection's listener was notified;
    /// `Pending` with the task registered for the next notification, or while disconnected.
    fn poll_listener(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), ClientError>> {
        let Some((connection_id, listener)) = self.inner.listener() else {
            self.readiness = None;
            return Poll::Pending;
        };
        let readiness = match &mut self.readiness {
            Some(readiness) if readiness.connection_id == connection_id => readiness,
            stale => {
                // The registration of the previous connection goes before the new one is made.
                *stale = None;
                let fd = register(listener).map_err(|source| ClientError::Register {
                    service: self.inner.service_name().to_owned(),
                    source,
                })?;
                stale.insert(Readiness { connection_id, fd })
            }
        };
        match ready!(readiness.fd.poll_read_ready(cx)) {
            Ok(mut guard) => {
                // Cleared before the caller drains the listener and the queue, so a notification
                // that comes in the meantime wakes the task again.
                guard.clear_ready();
                Poll::Ready(Ok(()))
            }
            Err(source) => Poll::Ready(Err(ClientError::Register {
                service: self.inner.service_name().to_owned(),
                source,
            })),
        }
    }

    pub fn service_name(&self) -> &str {
        self.inner.service_name()
    }

    pub fn stats(&self) -> SubscriberStats {
        self.inner.stats()
    }

    /// Whether the service is open now (it may not be running yet, or be restarting).
    pub fn is_connected(&self) -> bool {
        self.inner.is_connected()
    }

    /// The blocking subscriber again, with its counters and connection.
    pub fn into_blocking(self) -> Subscriber<K> {
        self.inner
    }
}

/// Duplicates the listener's descriptor and registers the duplicate with the reactor.
fn register(listener: &Listener<Ipc>) -> std::io::Result<AsyncFd<OwnedFd>> {
    // SAFETY: the descriptor belongs to `listener`, which is borrowed for this whole function,
    // so it stays open while it is borrowed here; it is only duplicated, never closed or kept.
    #[allow(unsafe_code)]
    let borrowed = unsafe { BorrowedFd::borrow_raw(listener.file_descriptor().native_handle()) };
    let owned = borrowed.try_clone_to_owned()?;
    // SAFETY: `OwnedFd` owns the duplicate, so it stays open and the same descriptor for as long
    // as the `AsyncFd` (which owns it) lives.
    #[allow(unsafe_code)]
    let registered = unsafe { AsyncFd::register_with_interest(owned, Interest::READABLE) };
    registered.map_err(|error| error.into_parts().1)
}

impl<K: StreamKind> Subscriber<K> {
    /// This subscriber in its async form, with its counters and connection (cargo feature
    /// `tokio`).
    pub fn into_async(self) -> AsyncSubscriber<K> {
        AsyncSubscriber::new(self)
    }
}

// Nothing of it is ever pinned in place (the timer is boxed; `poll_recv` takes `&mut self`); the
// iceoryx2 types it holds are not `Unpin` for a generic payload only through `PhantomData`.
impl<K: StreamKind> Unpin for AsyncSubscriber<K> {}

impl<K: StreamKind> From<Subscriber<K>> for AsyncSubscriber<K> {
    fn from(subscriber: Subscriber<K>) -> Self {
        subscriber.into_async()
    }
}

/// The messages, one item per [`AsyncSubscriber::recv_async`]; it never ends. An item that is
/// an [`ClientError::InvalidMessage`] is one refused message and the stream goes on.
impl<K: StreamKind> Stream for AsyncSubscriber<K> {
    type Item = Result<Message<K>, ClientError>;

    fn poll_next(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        self.get_mut().poll_recv(cx).map(Some)
    }
}

impl<K: StreamKind> fmt::Debug for AsyncSubscriber<K> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("AsyncSubscriber")
            .field("inner", &self.inner)
            .field("registered", &self.readiness.is_some())
            .finish_non_exhaustive()
    }
}
