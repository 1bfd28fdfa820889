//! Live capture from V4L2 devices (the headset's fisheye cameras): a [`FrameSource`] that opens a
//! device by path, card name or bus, negotiates an 8-bit-convertible gray format at the camera's
//! calibration size, streams through memory-mapped driver buffers, copies each buffer once into
//! the caller's (loaned) buffer, and reconnects with back-off when the device goes away.
//!
//! The only module of the project that names the `v4l` crate is `device`; `convert`, `settings`
//! and `backoff` are pure and tested without a device.

mod backoff;
mod convert;
mod device;
mod error;
mod settings;

use std::time::{Duration, Instant};

pub use backoff::Backoff;
pub use convert::{
    convert_frame, fourcc_text, frames_across_gap, sequence_step, timeval_to_ns, ConvertError,
    FrameLayout, PixelFormat,
};
pub use device::{device_nodes, list_devices, DeviceInfo, DeviceListing, FormatInfo, SizeInfo};
pub use error::V4l2Error;
pub use settings::{
    choose_format, format_hz, is_device_path, DeviceSelector, FormatChoice, RateOffer, SizeOffer,
    V4l2Settings, BUFFER_COUNT_RANGE, DEFAULT_BUFFER_COUNT,
};

use super::{FrameMeta, FrameSource, Next, SourceError};
use device::Opened;

/// Exposure and gain are read back from the device every this many frames (automatic exposure
/// changes them; reading them every frame would cost ioctls and allocations in the v4l crate).
const CONTROL_REFRESH_FRAMES: u32 = 30;
/// The longest a `next_frame` call sleeps while the device is away, so the caller's stop flag
/// is seen promptly.
const RECONNECT_POLL: Duration = Duration::from_millis(200);
/// A device that times out this many frames in a row is reopened: a stalled driver (a USB
/// hiccup, a firmware reset) often says nothing else.
const TIMEOUTS_BEFORE_REOPEN: u32 = 3;

/// A live V4L2 camera.
pub struct V4l2Source {
    settings: V4l2Settings,
    width: u32,
    height: u32,
    opened: Option<Opened>,
    backoff: Backoff,
    next_try: Instant,
    lost_at: Option<Instant>,
    /// Set after a reconnection until the first frame, which logs the gap.
    resumed_after: Option<Duration>,
    reconnects: u64,
    frames_missed: u64,
    last_sequence: Option<u64>,
    last_driver_sequence: Option<u32>,
    last_timestamp_ns: Option<u64>,
    frames_since_refresh: u32,
    timeouts_in_a_row: u32,
    delivered: u64,
    max_frames: Option<u64>,
}

impl V4l2Source {
    /// Opens the device and starts streaming `width` x `height` frames (the camera's
    /// calibration size). The first open must succeed; later losses are reconnected.
    /// `max_frames` ends the stream after that many frames.
    pub fn open(
        settings: V4l2Settings,
        width: u32,
        height: u32,
        max_frames: Option<u64>,
    ) -> Result<Self, V4l2Error> {
        let opened = Opened::open(&settings, width, height)?;
        Ok(Self {
            backoff: Backoff::new(settings.reconnect_initial, settings.reconnect_max),
            settings,
            width,
            height,
            opened: Some(opened),
            next_try: Instant::now(),
            lost_at: None,
            resumed_after: None,
            reconnects: 0,
            frames_missed: 0,
            last_sequence: None,
            last_driver_sequence: None,
            last_timestamp_ns: None,
            frames_since_refresh: 0,
            timeouts_in_a_row: 0,
            delivered: 0,
            max_frames,
        })
    }

    /// Times the device came back after being lost.
    pub fn reconnects(&self) -> u64 {
        self.reconnects
    }

    /// Frames the driver dropped or that fell into reconnection gaps.
    pub fn frames_missed(&self) -> u64 {
        self.frames_missed
    }

    fn device_name(&self) -> String {
        self.settings.device.to_string()
    }

    fn disconnected(&self) -> V4l2Error {
        V4l2Error::Disconnected {
            device: self.device_name(),
            down_for_ms: self.lost_at.map_or(0, |at| at.elapsed().as_millis() as u64),
            tries: self.backoff.failures(),
        }
    }

    fn lose(&mut self, error: &V4l2Error) {
        self.opened = None;
        let now = Instant::now();
        self.lost_at = Some(now);
        self.next_try = now + self.backoff.next_delay();
        self.last_driver_sequence = None;
        tracing::warn!(device = %self.device_name(), %error, "V4L2 device lost; reconnecting");
    }

    /// While the device is away: waits (a bounded slice) for the next try, then tries.
    fn reconnect(&mut self) -> Result<(), V4l2Error> {
        let now = Instant::now();
        if now < self.next_try {
            std::thread::sleep((self.next_try - now).min(RECONNECT_POLL));
            if Instant::now() < self.next_try {
                return Err(self.disconnected());
            }
        }
        match Opened::open(&self.settings, self.width, self.height) {
            Ok(opened) => {
                self.opened = Some(opened);
                self.reconnects += 1;
                self.backoff.reset();
                self.resumed_after = self.lost_at.take().map(|at| at.elapsed());
                Ok(())
            }
            Err(error) => {
                let delay = self.backoff.next_delay();
                self.next_try = Instant::now() + delay;
                if error.is_device_lost() {
                    tracing::debug!(device = %self.device_name(), %error, "V4L2 device still away");
                } else {
                    tracing::warn!(device = %self.device_name(), %error, retry_in_ms = delay.as_millis() as u64, "V4L2 device is back but cannot be opened");
                }
                Err(self.disconnected())
            }
        }
    }
}

impl FrameSource for V4l2Source {
    fn width(&self) -> u32 {
        self.width
    }
    fn height(&self) -> u32 {
        self.height
    }

    fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
        if self.max_frames.is_some_and(|max| self.delivered >= max) {
            return Ok(Next::EndOfStream);
        }
        let expected = self.width as usize * self.height as usize;
        if pixels.len() != expected {
            return Err(SourceError::BufferSize {
                expected,
                found: pixels.len(),
                width: self.width,
                height: self.height,
            });
        }
        if self.opened.is_none() {
            self.reconnect()?;
        }
        let Some(opened) = self.opened.as_mut() else {
            return Err(self.disconnected().into());
        };
        let captured = match opened.capture(pixels) {
            Ok(captured) => captured,
            Err(error) if error.is_device_lost() => {
                self.lose(&error);
                return Err(self.disconnected().into());
            }
            Err(error @ V4l2Error::Timeout { .. }) => {
                self.timeouts_in_a_row += 1;
                if self.timeouts_in_a_row >= TIMEOUTS_BEFORE_REOPEN {
                    self.timeouts_in_a_row = 0;
                    self.lose(&error);
                    return Err(self.disconnected().into());
                }
                return Err(error.into());
            }
            Err(error) => return Err(error.into()),
        };
        self.timeouts_in_a_row = 0;
        self.frames_since_refresh += 1;
        if self.frames_since_refresh >= CONTROL_REFRESH_FRAMES {
            self.frames_since_refresh = 0;
            opened.refresh_controls();
        }
        let (interval_ns, exposure_us, gain) =
            (opened.interval_ns, opened.exposure_us, opened.gain_value);
        let timestamp_ns = captured.timestamp_ns.unwrap_or_else(monotonic_now_ns);
        let step = match (self.resumed_after, self.last_timestamp_ns, interval_ns) {
            (Some(_), Some(previous_ns), Some(interval_ns)) => {
                frames_across_gap(previous_ns, timestamp_ns, interval_ns)
            }
            (Some(_), _, _) => 1,
            (None, _, _) => sequence_step(self.last_driver_sequence, captured.driver_sequence),
        };
        if let Some(gap) = self.resumed_after.take() {
            tracing::info!(
                device = %self.device_name(),
                gap_ms = gap.as_millis() as u64,
                frames_missed = step - 1,
                reconnects = self.reconnects,
                "V4L2 device back; capture resumed"
            );
        }
        let sequence = self.last_sequence.map_or(0, |last| last + step);
        if self.last_sequence.is_some() {
            self.frames_missed += step - 1;
        }
        self.last_sequence = Some(sequence);
        self.last_driver_sequence = Some(captured.driver_sequence);
        self.last_timestamp_ns = Some(timestamp_ns);
        self.delivered += 1;
        Ok(Next::Frame(FrameMeta {
            sequence,
            timestamp_ns,
            exposure_us,
            gain,
        }))
    }

    fn is_live(&self) -> bool {
        true
    }
}

/// CLOCK_MONOTONIC now, for drivers that do not stamp frames with it.
fn monotonic_now_ns() -> u64 {
    let now = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    now.tv_sec as u64 * 1_000_000_000 + now.tv_nsec as u64
}
