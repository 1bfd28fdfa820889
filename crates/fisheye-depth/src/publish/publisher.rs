//! Typed publishers that loan a sample of the exact stream size, let the caller fill it in place,
//! then send it and wake the subscribers.

use core::fmt;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use fisheye_depth_wire::{Calibration, CloudHeader, DepthHeader, FrameHeader};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections as _;
use iceoryx2::prelude::{PortFactory as _, ZeroCopySend};
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::{Ipc, PublishError};

/// A header whose per-service message counter the publisher stamps at send time.
pub trait Stamped {
    fn set_sequence(&mut self, sequence: u64);
}

impl Stamped for FrameHeader {
    fn set_sequence(&mut self, sequence: u64) {
        self.sequence = sequence;
    }
}

impl Stamped for DepthHeader {
    fn set_sequence(&mut self, sequence: u64) {
        self.sequence = sequence;
    }
}

impl Stamped for CloudHeader {
    fn set_sequence(&mut self, sequence: u64) {
        self.sequence = sequence;
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u8 {}
    impl Sealed for f32 {}
}

/// Payload elements for which every bit pattern is a valid value (`u8`, `f32`; sealed).
pub trait PlainElement: sealed::Sealed + Copy + fmt::Debug + ZeroCopySend + 'static {}
impl PlainElement for u8 {}
impl PlainElement for f32 {}

/// Publisher of one data stream (frame, depth or cloud) of one camera.
pub struct StreamPublisher<H: fmt::Debug + ZeroCopySend + 'static, T: PlainElement> {
    service_name: String,
    // Held so the service lives as long as its publisher.
    service: PortFactory<Ipc, [T], H>,
    publisher: Publisher<Ipc, [T], H>,
    notifier: Notifier<Ipc>,
    payload_len: usize,
    template: H,
    next_sequence: AtomicU64,
}

impl<H, T> StreamPublisher<H, T>
where
    H: Stamped + Copy + Default + fmt::Debug + ZeroCopySend + 'static,
    T: PlainElement,
{
    pub(super) fn new(
        service_name: String,
        service: PortFactory<Ipc, [T], H>,
        publisher: Publisher<Ipc, [T], H>,
        notifier: Notifier<Ipc>,
        payload_len: usize,
        template: H,
    ) -> Self {
        Self {
            service_name,
            service,
            publisher,
            notifier,
            payload_len,
            template,
            next_sequence: AtomicU64::new(0),
        }
    }

    pub fn service_name(&self) -> &str {
        &self.service_name
    }

    /// Elements of every payload of this stream (bytes of a frame, `f32` of depth and cloud).
    pub fn payload_len(&self) -> usize {
        self.payload_len
    }

    /// Subscribers connected now.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Loans a sample in shared memory. Its header is filled with this stream's sizes and format
    /// (set the timing fields); its payload holds stale bytes of an earlier message, and the caller
    /// writes every element. Fails when `max_loaned_samples` are already out.
    pub fn loan(&self) -> Result<Loan<'_, H, T>, PublishError> {
        let uninit = self
            .publisher
            .loan_slice_uninit(self.payload_len)
            .map_err(|source| PublishError::Loan {
                service: self.service_name.clone(),
                source,
            })?;
        #[allow(unsafe_code)]
        // SAFETY: the payload lies in a shared-memory mapping, which is always initialised memory
        // (zero-filled by the kernel, or an earlier sample's values), and `T` is `u8` or `f32`
        // (sealed `PlainElement`), for which every bit pattern is a valid value.
        let mut sample = unsafe { uninit.assume_init() };
        *sample.user_header_mut() = self.template;
        Ok(Loan {
            sample,
            publisher: self,
        })
    }

    /// Copies `payload` into a loan with `header` and sends it (tests and tools; the pipeline
    /// fills loans in place).
    /// A payload of another length than the stream's is refused, not cut or padded.
    pub fn send_copy(&self, header: &H, payload: &[T]) -> Result<u64, PublishError> {
        if payload.len() != self.payload_len {
            return Err(PublishError::PayloadLength {
                service: self.service_name.clone(),
                expected: self.payload_len,
                found: payload.len(),
            });
        }
        let mut loan = self.loan()?;
        *loan.header_mut() = *header;
        loan.payload_mut().copy_from_slice(payload);
        loan.send()
    }
}

impl<H: fmt::Debug + ZeroCopySend + 'static, T: PlainElement> fmt::Debug for StreamPublisher<H, T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("StreamPublisher")
            .field("service_name", &self.service_name)
            .field("payload_len", &self.payload_len)
            .field("next_sequence", &self.next_sequence)
            .finish_non_exhaustive()
    }
}

/// A loaned sample being filled in place; [`Loan::send`] publishes it, dropping it returns it.
pub struct Loan<'p, H: fmt::Debug + ZeroCopySend + 'static, T: PlainElement> {
    sample: SampleMut<Ipc, [T], H>,
    publisher: &'p StreamPublisher<H, T>,
}

impl<H, T> Loan<'_, H, T>
where
    H: Stamped + Copy + Default + fmt::Debug + ZeroCopySend + 'static,
    T: PlainElement,
{
    pub fn header(&self) -> &H {
        self.sample.user_header()
    }

    pub fn header_mut(&mut self) -> &mut H {
        self.sample.user_header_mut()
    }

    pub fn payload(&self) -> &[T] {
        self.sample.payload()
    }

    pub fn payload_mut(&mut self) -> &mut [T] {
        self.sample.payload_mut()
    }

    /// Stamps the sequence number, sends, and wakes the subscribers. Returns the sequence number.
    pub fn send(mut self) -> Result<u64, PublishError> {
        let publisher = self.publisher;
        let sequence = publisher.next_sequence.fetch_add(1, Ordering::Relaxed);
        self.sample.user_header_mut().set_sequence(sequence);
        self.sample.send().map_err(|source| PublishError::Send {
            service: publisher.service_name.clone(),
            source,
        })?;
        publisher
            .notifier
            .notify()
            .map_err(|source| PublishError::Notify {
                service: publisher.service_name.clone(),
                source,
            })?;
        Ok(sequence)
    }
}

/// Publisher of one camera's calibration; the service keeps the last one as history, so a
/// subscriber that comes later gets it at once.
pub struct CalibrationPublisher {
    service_name: String,
    camera: String,
    service: PortFactory<Ipc, Calibration, ()>,
    publisher: Publisher<Ipc, Calibration, ()>,
    notifier: Notifier<Ipc>,
    known_subscribers: AtomicUsize,
}

impl CalibrationPublisher {
    pub(super) fn new(
        service_name: String,
        camera: String,
        service: PortFactory<Ipc, Calibration, ()>,
        publisher: Publisher<Ipc, Calibration, ()>,
        notifier: Notifier<Ipc>,
    ) -> Self {
        Self {
            service_name,
            camera,
            service,
            publisher,
            notifier,
            known_subscribers: AtomicUsize::new(0),
        }
    }

    pub fn service_name(&self) -> &str {
        &self.service_name
    }

    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Hands the history (the current calibration) to subscribers that connected since the last
    /// call and wakes them. Call it regularly, e.g. once per captured frame: iceoryx2 delivers
    /// history only when the publisher updates its connections, which otherwise happens only on
    /// the next send.
    pub fn deliver_history(&self) -> Result<(), PublishError> {
        let subscribers = self.subscriber_count();
        let previous = self.known_subscribers.swap(subscribers, Ordering::Relaxed);
        self.publisher
            .update_connections()
            .map_err(|source| PublishError::Connections {
                service: self.service_name.clone(),
                source,
            })?;
        if subscribers != previous {
            self.notifier
                .notify()
                .map_err(|source| PublishError::Notify {
                    service: self.service_name.clone(),
                    source,
                })?;
        }
        Ok(())
    }

    /// Validates and publishes `calibration` (at start, and again if it changes).
    pub fn publish(&self, calibration: &Calibration) -> Result<(), PublishError> {
        calibration
            .validate()
            .map_err(|source| PublishError::Calibration {
                camera: self.camera.clone(),
                source,
            })?;
        self.publisher
            .send_copy(*calibration)
            .map_err(|source| PublishError::Send {
                service: self.service_name.clone(),
                source,
            })?;
        self.notifier
            .notify()
            .map_err(|source| PublishError::Notify {
                service: self.service_name.clone(),
                source,
            })?;
        Ok(())
    }
}

impl fmt::Debug for CalibrationPublisher {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CalibrationPublisher")
            .field("service_name", &self.service_name)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::super::CameraPublishers;

    fn assert_send<T: Send>() {}

    #[test]
    fn publishers_move_between_threads() {
        assert_send::<CameraPublishers>();
    }
}
