//! The four stream kinds: their iceoryx2 payload and header types and how each is validated.

use core::fmt::Debug;

use fisheye_depth_wire::{Calibration, CloudHeader, DepthHeader, FrameHeader, Stream, WireError};
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::port::ReceiveError;
use iceoryx2::prelude::{AttributeVerifier, IceoryxSend, ServiceName, ZeroCopySend};
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use crate::Ipc;

/// A stream kind; implemented by [`FrameStream`], [`DepthStream`], [`CloudStream`] and
/// [`CalibrationStream`].
pub trait StreamKind: Send + 'static {
    /// `[u8]`, `[f32]` or [`Calibration`].
    type Payload: ?Sized + Debug + IceoryxSend + 'static;
    /// The user header (`()` for the calibration).
    type Header: Debug + ZeroCopySend + 'static;
    const STREAM: Stream;

    #[doc(hidden)]
    fn open(
        node: &iceoryx2::node::Node<Ipc>,
        name: &ServiceName,
        verifier: &AttributeVerifier,
    ) -> Result<PortFactory<Ipc, Self::Payload, Self::Header>, PublishSubscribeOpenError>;

    #[doc(hidden)]
    #[allow(clippy::type_complexity)]
    fn receive(
        subscriber: &IoxSubscriber<Ipc, Self::Payload, Self::Header>,
    ) -> Result<Option<Sample<Ipc, Self::Payload, Self::Header>>, ReceiveError>;

    /// Checks the header against the payload it came with.
    fn validate(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> Result<(), WireError>;

    /// The per-service message counter, if the stream has one.
    fn sequence(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> Option<u64>;

    #[doc(hidden)]
    fn header(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> &Self::Header;

    #[doc(hidden)]
    fn payload(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> &Self::Payload;
}

macro_rules! slice_stream {
    ($(#[$doc:meta])* $name:ident, $header:ty, $element:ty, $stream:expr) => {
        $(#[$doc])*
        #[derive(Debug)]
        pub struct $name;

        impl StreamKind for $name {
            type Payload = [$element];
            type Header = $header;
            const STREAM: Stream = $stream;

            fn open(
                node: &iceoryx2::node::Node<Ipc>,
                name: &ServiceName,
                verifier: &AttributeVerifier,
            ) -> Result<PortFactory<Ipc, Self::Payload, Self::Header>, PublishSubscribeOpenError>
            {
                node.service_builder(name)
                    .publish_subscribe::<[$element]>()
                    .user_header::<$header>()
                    .open_with_attributes(verifier)
            }

            fn receive(
                subscriber: &IoxSubscriber<Ipc, Self::Payload, Self::Header>,
            ) -> Result<Option<Sample<Ipc, Self::Payload, Self::Header>>, ReceiveError> {
                subscriber.receive()
            }

            fn validate(
                sample: &Sample<Ipc, Self::Payload, Self::Header>,
            ) -> Result<(), WireError> {
                sample.user_header().validate(sample.payload().len())
            }

            fn sequence(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> Option<u64> {
                Some(sample.user_header().sequence)
            }

            fn header(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> &Self::Header {
                sample.user_header()
            }

            fn payload(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> &Self::Payload {
                sample.payload()
            }
        }
    };
}

slice_stream!(
    /// Camera frames: [`FrameHeader`] and `[u8]` pixels.
    FrameStream, FrameHeader, u8, Stream::Frame
);
slice_stream!(
    /// Depth maps: [`DepthHeader`] and `[f32]` depth, row-major.
    DepthStream, DepthHeader, f32, Stream::Depth
);
slice_stream!(
    /// Point clouds: [`CloudHeader`] and `[f32]` xyz triples.
    CloudStream, CloudHeader, f32, Stream::Cloud
);

/// The camera calibration: a [`Calibration`] payload, no header.
#[derive(Debug)]
pub struct CalibrationStream;

impl StreamKind for CalibrationStream {
    type Payload = Calibration;
    type Header = ();
    const STREAM: Stream = Stream::Calibration;

    fn open(
        node: &iceoryx2::node::Node<Ipc>,
        name: &ServiceName,
        verifier: &AttributeVerifier,
    ) -> Result<PortFactory<Ipc, Self::Payload, Self::Header>, PublishSubscribeOpenError> {
        node.service_builder(name)
            .publish_subscribe::<Calibration>()
            .open_with_attributes(verifier)
    }

    fn receive(
        subscriber: &IoxSubscriber<Ipc, Self::Payload, Self::Header>,
    ) -> Result<Option<Sample<Ipc, Self::Payload, Self::Header>>, ReceiveError> {
        subscriber.receive()
    }

    fn validate(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> Result<(), WireError> {
        sample.payload().validate()
    }

    fn sequence(_sample: &Sample<Ipc, Self::Payload, Self::Header>) -> Option<u64> {
        None
    }

    fn header(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> &Self::Header {
        sample.user_header()
    }

    fn payload(sample: &Sample<Ipc, Self::Payload, Self::Header>) -> &Self::Payload {
        sample.payload()
    }
}
