//! Live capture from V4L2 devices (the headset's fisheye cameras): a [`FrameSource`] that opens a
//! device by path, card name or bus, negotiates an 8-bit-convertible gray format at the camera's
//! calibration size, streams through memory-mapped driver buffers, copies each buffer once into
//! the caller's (loaned) buffer, and reconnects with back-off when the device goes away.
//!
//! The only module of the project that names the `v4l` crate is `device`; `convert` and
//! `settings` are pure and tested without a device (as is the back-off, `capture::retry`).

mod convert;
mod device;
mod error;
mod settings;

use std::time::{Duration, Instant};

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

use super::retry::Backoff;
use super::{FrameMeta, FrameSource, Next, SourceError};
use device::{Camera, Opened};

/// Opens the device a settings value names; the tests substitute a scripted one.
type Opener = Box<dyn FnMut(&V4l2Settings, u32, u32) -> Result<Box<dyn Camera>, V4l2Error> + Send>;

fn open_device(
    settings: &V4l2Settings,
    width: u32,
    height: u32,
) -> Result<Box<dyn Camera>, V4l2Error> {
    Ok(Box::new(Opened::open(settings, width, height)?))
}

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
    opener: Opener,
    opened: Option<Box<dyn Camera>>,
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
        Self::with_opener(settings, width, height, max_frames, Box::new(open_device))
    }

    fn with_opener(
        settings: V4l2Settings,
        width: u32,
        height: u32,
        max_frames: Option<u64>,
        mut opener: Opener,
    ) -> Result<Self, V4l2Error> {
        let opened = opener(&settings, width, height)?;
        Ok(Self {
            opener,
            backoff: Backoff::from(settings.reconnect),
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
        tracing::warn!(device = %self.device_name(), error = %crate::errors::chain(&error), "V4L2 device lost; reconnecting");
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
        match (self.opener)(&self.settings, self.width, self.height) {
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
                    tracing::debug!(device = %self.device_name(), error = %crate::errors::chain(&error), "V4L2 device still away");
                } else {
                    tracing::warn!(device = %self.device_name(), error = %crate::errors::chain(&error), retry_in_ms = delay.as_millis() as u64, "V4L2 device is back but cannot be opened");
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
            (opened.interval_ns(), opened.exposure_us(), opened.gain());
        let timestamp_ns = captured
            .timestamp_ns
            .unwrap_or_else(crate::clock::monotonic_ns);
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

#[cfg(test)]
mod tests {
    use std::collections::VecDeque;
    use std::path::PathBuf;
    use std::sync::{Arc, Mutex};

    use super::device::Captured;
    use super::*;
    use crate::capture::retry::RetrySettings;

    const INTERVAL_NS: u64 = 33_333_333;

    /// What the scripted device does at each `capture`.
    #[derive(Clone, Copy, Debug)]
    enum Step {
        Frame {
            driver_sequence: u32,
            timestamp_ns: u64,
        },
        Timeout,
        Lost,
    }

    /// A device whose frames, timeouts and losses follow a script; `failing_opens` of the next
    /// open tries fail before one succeeds, and `opens` counts them all.
    #[derive(Default)]
    struct Script {
        steps: VecDeque<Step>,
        failing_opens: u32,
        opens: u32,
    }

    struct ScriptedCamera(Arc<Mutex<Script>>);

    fn path() -> PathBuf {
        PathBuf::from("/dev/video7")
    }

    impl Camera for ScriptedCamera {
        fn capture(&mut self, pixels: &mut [u8]) -> Result<Captured, V4l2Error> {
            let step = self.0.lock().expect("script").steps.pop_front();
            match step {
                Some(Step::Frame {
                    driver_sequence,
                    timestamp_ns,
                }) => {
                    pixels.fill(driver_sequence as u8);
                    Ok(Captured {
                        timestamp_ns: Some(timestamp_ns),
                        driver_sequence,
                    })
                }
                Some(Step::Timeout) => Err(V4l2Error::Timeout {
                    path: path(),
                    timeout_ms: 1,
                }),
                Some(Step::Lost) | None => Err(V4l2Error::from_io(
                    path(),
                    "VIDIOC_DQBUF",
                    std::io::Error::from_raw_os_error(19),
                )),
            }
        }
        fn refresh_controls(&mut self) {}
        fn interval_ns(&self) -> Option<u64> {
            Some(INTERVAL_NS)
        }
        fn exposure_us(&self) -> Option<f32> {
            Some(4000.0)
        }
        fn gain(&self) -> Option<f32> {
            None
        }
    }

    fn scripted_source(script: &Arc<Mutex<Script>>, max_frames: Option<u64>) -> V4l2Source {
        let mut settings = V4l2Settings::new(DeviceSelector::Path(path()));
        // Millisecond back-off keeps the test's real sleeps short.
        settings.reconnect = RetrySettings {
            initial: Duration::from_millis(1),
            max: Duration::from_millis(2),
        };
        let shared = Arc::clone(script);
        let opener: Opener = Box::new(move |_, _, _| {
            let mut script = shared.lock().expect("script");
            script.opens += 1;
            if script.failing_opens > 0 {
                script.failing_opens -= 1;
                return Err(V4l2Error::NotFound {
                    device: "/dev/video7".to_owned(),
                });
            }
            Ok(Box::new(ScriptedCamera(Arc::clone(&shared))) as Box<dyn Camera>)
        });
        V4l2Source::with_opener(settings, 4, 2, max_frames, opener).expect("opens")
    }

    fn frame(driver_sequence: u32, index: u64) -> Step {
        Step::Frame {
            driver_sequence,
            timestamp_ns: 1_000_000_000 + index * INTERVAL_NS,
        }
    }

    /// Asks until a frame comes, counting the reconnecting answers (bounded, never timed).
    fn next(source: &mut V4l2Source, pixels: &mut [u8]) -> (FrameMeta, u32) {
        for waits in 0..1000 {
            match source.next_frame(pixels) {
                Ok(Next::Frame(meta)) => return (meta, waits),
                Err(error) if error.is_reconnecting() => {}
                other => panic!("unexpected {other:?}"),
            }
        }
        panic!("no frame after 1000 tries");
    }

    #[test]
    fn a_lost_device_is_reopened_and_the_gap_counted() {
        let script = Arc::new(Mutex::new(Script::default()));
        script.lock().expect("script").steps = VecDeque::from([
            frame(10, 0),
            frame(11, 1),
            // The driver dropped frame 12.
            frame(13, 3),
            Step::Lost,
        ]);
        let mut source = scripted_source(&script, None);
        let mut pixels = vec![0; 8];
        let sequences: Vec<u64> = (0..3)
            .map(|_| next(&mut source, &mut pixels).0.sequence)
            .collect();
        assert_eq!(sequences, [0, 1, 3]);
        assert_eq!(pixels, [13; 8]);
        assert_eq!(source.frames_missed(), 1);

        // Lost: the next call says so; two tries fail, the third opens a new stream whose
        // driver counter restarted and whose first frame comes 10 intervals after the last.
        {
            let mut script = script.lock().expect("script");
            script.failing_opens = 2;
        }
        let lost = source.next_frame(&mut pixels).expect_err("lost");
        assert!(lost.is_reconnecting(), "{lost}");
        script
            .lock()
            .expect("script")
            .steps
            .extend([frame(0, 13), frame(1, 14)]);
        let (meta, _) = next(&mut source, &mut pixels);
        assert_eq!(meta.sequence, 13);
        assert_eq!(meta.timestamp_ns, 1_000_000_000 + 13 * INTERVAL_NS);
        assert_eq!(meta.exposure_us, Some(4000.0));
        assert_eq!(next(&mut source, &mut pixels).0.sequence, 14);
        assert_eq!(source.reconnects(), 1);
        assert_eq!(source.frames_missed(), 1 + 9);
        // First open, two failures, the successful reopen.
        assert_eq!(script.lock().expect("script").opens, 4);
    }

    #[test]
    fn repeated_timeouts_reopen_a_stalled_device() {
        let script = Arc::new(Mutex::new(Script::default()));
        script.lock().expect("script").steps =
            VecDeque::from([frame(0, 0), Step::Timeout, Step::Timeout, Step::Timeout]);
        let mut source = scripted_source(&script, None);
        let mut pixels = vec![0; 8];
        next(&mut source, &mut pixels);
        for _ in 0..2 {
            let error = source.next_frame(&mut pixels).expect_err("timeout");
            assert!(!error.is_reconnecting(), "{error}");
        }
        let error = source.next_frame(&mut pixels).expect_err("reopening");
        assert!(error.is_reconnecting(), "{error}");
        script.lock().expect("script").steps.push_back(frame(0, 4));
        assert_eq!(next(&mut source, &mut pixels).0.sequence, 4);
        assert_eq!(source.reconnects(), 1);
    }

    #[test]
    fn max_frames_ends_the_stream_and_buffers_are_checked() {
        let script = Arc::new(Mutex::new(Script::default()));
        script.lock().expect("script").steps = VecDeque::from([frame(0, 0), frame(1, 1)]);
        let mut source = scripted_source(&script, Some(1));
        let mut pixels = vec![0; 8];
        assert!(matches!(
            source.next_frame(&mut [0; 3]),
            Err(SourceError::BufferSize { expected: 8, .. })
        ));
        next(&mut source, &mut pixels);
        assert_eq!(
            source.next_frame(&mut pixels).expect("end"),
            Next::EndOfStream
        );
        assert!(source.is_live());
    }
}
