//! Client SDK of fisheye-depth: zero-copy subscribers of the depth, point cloud, frame and
//! calibration streams a fisheye-depth service publishes over iceoryx2 shared memory.
//!
//! ```no_run
//! use std::time::Duration;
//! let client = fisheye_depth_client::Client::new(fisheye_depth_client::wire::SERVICE_PREFIX)?;
//! let mut depth = client.depth("cam0")?;
//! if let Some(message) = depth.recv(Duration::from_secs(1))? {
//!     let header = message.header();
//!     let metres: &[f32] = message.data(); // in shared memory, valid while `message` lives
//!     println!("{}x{} seq {} first {}", header.width, header.height, header.sequence, metres[0]);
//! }
//! # Ok::<(), fisheye_depth_client::ClientError>(())
//! ```
//!
//! A subscriber survives service restarts: when the service goes away it reopens it, and a new
//! publisher (its sequence numbers start again) is counted in [`SubscriberStats::publisher_changes`]
//! rather than as lost messages. Every header is validated against its payload before a message
//! is handed out.
//!
//! With the cargo feature `tokio`, `Subscriber::into_async` gives an `AsyncSubscriber`: the
//! same subscriber (validation, counters, reconnection) with `recv_async().await` and a
//! `futures_core::Stream` of messages, woken through tokio's reactor by the iceoryx2
//! event listener's file descriptor, so any number of subscribers share a runtime's threads. It
//! is `Send`; poll it inside a runtime with IO and time enabled.
//!
//! ```no_run
//! # #[cfg(feature = "tokio")]
//! # async fn depth() -> Result<(), fisheye_depth_client::ClientError> {
//! let client = fisheye_depth_client::Client::new(fisheye_depth_client::wire::SERVICE_PREFIX)?;
//! let mut depth = client.depth("cam0")?.into_async();
//! loop {
//!     let message = depth.recv_async().await?;
//!     println!("seq {} lost so far {}", message.header().sequence, depth.stats().lost);
//! }
//! # }
//! ```

#[cfg(feature = "tokio")]
mod async_subscriber;
mod error;
mod stream;
mod subscriber;

use std::sync::Arc;

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::prelude::ipc_threadsafe;

#[cfg(feature = "tokio")]
pub use async_subscriber::AsyncSubscriber;
pub use error::ClientError;
pub use fisheye_depth_wire as wire;
pub use stream::{CalibrationStream, CloudStream, DepthStream, FrameStream, StreamKind};
pub use subscriber::{Message, Subscriber, SubscriberStats};

/// The iceoryx2 service flavour (inter-process; ports may move between threads).
pub type Ipc = ipc_threadsafe::Service;

pub type DepthSubscriber = Subscriber<DepthStream>;
pub type CloudSubscriber = Subscriber<CloudStream>;
pub type FrameSubscriber = Subscriber<FrameStream>;
pub type CalibrationSubscriber = Subscriber<CalibrationStream>;
#[cfg(feature = "tokio")]
pub type AsyncDepthSubscriber = AsyncSubscriber<DepthStream>;
#[cfg(feature = "tokio")]
pub type AsyncCloudSubscriber = AsyncSubscriber<CloudStream>;
#[cfg(feature = "tokio")]
pub type AsyncFrameSubscriber = AsyncSubscriber<FrameStream>;
#[cfg(feature = "tokio")]
pub type AsyncCalibrationSubscriber = AsyncSubscriber<CalibrationStream>;

/// One process's connection to the fisheye-depth services under a service-name prefix.
#[derive(Clone, Debug)]
pub struct Client {
    node: Arc<Node<Ipc>>,
    prefix: String,
}

impl Client {
    /// A client of the services named `<prefix>/<camera>/<stream>`
    /// ([`wire::SERVICE_PREFIX`] for the default service).
    pub fn new(prefix: &str) -> Result<Self, ClientError> {
        quiet_iceoryx2_logging();
        // An explicit default config: iceoryx2 then reads no config file and does not warn that
        // it found none.
        let node = NodeBuilder::new()
            .config(&Config::default())
            .create::<Ipc>()
            .map_err(ClientError::Node)?;
        Ok(Self {
            node: Arc::new(node),
            prefix: prefix.to_owned(),
        })
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn depth(&self, camera: &str) -> Result<DepthSubscriber, ClientError> {
        self.subscribe(camera)
    }

    pub fn cloud(&self, camera: &str) -> Result<CloudSubscriber, ClientError> {
        self.subscribe(camera)
    }

    pub fn frames(&self, camera: &str) -> Result<FrameSubscriber, ClientError> {
        self.subscribe(camera)
    }

    /// The calibration stream; the service keeps the current calibration as history, so the
    /// first `recv` returns it at once.
    pub fn calibration(&self, camera: &str) -> Result<CalibrationSubscriber, ClientError> {
        self.subscribe(camera)
    }

    /// A subscriber of any stream kind. If the service is not running yet, the subscriber
    /// connects on a later `recv`.
    pub fn subscribe<K: StreamKind>(&self, camera: &str) -> Result<Subscriber<K>, ClientError> {
        let service_name = wire::service_name_with_prefix(&self.prefix, camera, K::STREAM.name());
        Subscriber::new(Arc::clone(&self.node), service_name, None)
    }

    /// A subscriber that queues at most `buffer_size` messages (at least 1, at most the service's
    /// `[streams] subscriber-buffer-size`) before it loses the oldest; [`Client::subscribe`]
    /// takes the service's maximum.
    pub fn subscribe_with_buffer<K: StreamKind>(
        &self,
        camera: &str,
        buffer_size: usize,
    ) -> Result<Subscriber<K>, ClientError> {
        let service_name = wire::service_name_with_prefix(&self.prefix, camera, K::STREAM.name());
        Subscriber::new(Arc::clone(&self.node), service_name, Some(buffer_size))
    }
}

/// The service name a client opens for one camera's depth under the default prefix.
pub fn depth_service(camera: &str) -> String {
    wire::service_name(camera, wire::Stream::Depth.name())
}

/// iceoryx2 logs at `Info` by default; keep warnings and errors unless `IOX2_LOG_LEVEL` says more.
pub fn quiet_iceoryx2_logging() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
}

#[cfg(test)]
mod tests {
    #[test]
    fn depth_service_is_under_the_camera() {
        assert_eq!(super::depth_service("cam1"), "fisheye-depth/cam1/depth");
    }

    fn assert_send<T: Send>() {}

    #[test]
    fn subscribers_move_between_threads() {
        assert_send::<super::DepthSubscriber>();
        assert_send::<super::Message<super::CloudStream>>();
    }

    #[cfg(feature = "tokio")]
    #[test]
    fn async_subscribers_move_between_threads() {
        assert_send::<super::AsyncDepthSubscriber>();
    }
}
