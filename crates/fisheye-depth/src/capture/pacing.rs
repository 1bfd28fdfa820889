//! Pacing of replayed frames: at the recording's own speed (`realtime`), as fast as the
//! consumer takes them (`max`), and optionally starting over at the end (`loop`).
//!
//! [`Paced`] wraps any [`FrameSource`] and keeps no per-frame allocations: it only compares
//! timestamps and sleeps. It is the one definition of pacing: the capture loop reads every
//! source through it (`Paced::next_frame_unless_stopped`), and [`Schedule`] is its rule for when
//! a frame is due.

use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::{FrameMeta, FrameSource, Next, SourceError};

/// How fast frames are delivered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PacingSpeed {
    /// Sleep so that frames come out at their recorded times relative to the first (or at
    /// [`Pacing::rate_hz`] where set).
    Realtime,
    /// No sleeping.
    Max,
}

/// Pacing of a replay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pacing {
    pub speed: PacingSpeed,
    /// A fixed rate that replaces the recorded timestamps for `realtime` pacing.
    pub rate_hz: Option<f64>,
    /// Start over from the first frame at the end of the recording.
    pub looping: bool,
}

impl Pacing {
    /// `speed`, looping or not, on the source's own timestamps.
    pub fn new(speed: PacingSpeed, looping: bool) -> Self {
        Self {
            speed,
            rate_hz: None,
            looping,
        }
    }
}

impl Default for Pacing {
    fn default() -> Self {
        Self::new(PacingSpeed::Realtime, false)
    }
}

/// A pacing name that is not one of `realtime`, `max`, `loop`, `realtime-loop`, `max-loop`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("pacing `{found}` is not one of realtime, max, loop (= realtime-loop), max-loop")]
pub struct PacingParseError {
    pub found: String,
}

impl FromStr for Pacing {
    type Err = PacingParseError;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        let (speed, looping) = match name {
            "realtime" => (PacingSpeed::Realtime, false),
            "max" => (PacingSpeed::Max, false),
            "loop" | "realtime-loop" => (PacingSpeed::Realtime, true),
            "max-loop" => (PacingSpeed::Max, true),
            _ => {
                return Err(PacingParseError {
                    found: name.to_owned(),
                })
            }
        };
        Ok(Self::new(speed, looping))
    }
}

/// Where pacing gets the time and how it waits; tests substitute a simulated clock.
pub trait Clock: Send {
    fn now(&self) -> Instant;
    fn sleep(&mut self, duration: Duration);
}

/// The system's monotonic clock and `thread::sleep`.
#[derive(Clone, Copy, Debug, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now(&self) -> Instant {
        Instant::now()
    }

    fn sleep(&mut self, duration: Duration) {
        std::thread::sleep(duration);
    }
}

/// The slowest and fastest rate a replay may be played at or a camera asked for
/// (`--rate-hz`, `rate-hz`, `frame-rate-hz`): slower would sleep for minutes a frame, faster
/// is no camera.
pub const MIN_RATE_HZ: f64 = 0.1;
pub const MAX_RATE_HZ: f64 = 1000.0;
/// The range above, as error messages word it.
pub const RATE_RANGE: &str = "a rate in 0.1..=1000 Hz";

/// Whether `rate_hz` lies in [`MIN_RATE_HZ`]..=[`MAX_RATE_HZ`] (NaN does not).
pub fn valid_rate_hz(rate_hz: f64) -> bool {
    (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz)
}

/// A wait longer than this (a gap in the recording) is not slept through: the schedule is
/// re-anchored at the late frame instead, with a warning. It is the period of the slowest
/// rate ([`MIN_RATE_HZ`]), so a slow but steady replay is still paced.
pub const MAX_WAIT: Duration = Duration::from_secs(10);

/// The longest single sleep of pacing: a stop flag is looked at between slices, so SIGINT
/// never waits for a frame that is due later.
pub const SLEEP_SLICE: Duration = Duration::from_millis(50);

/// Sleeps `wait` in slices of at most [`SLEEP_SLICE`], returning early once `stop` is set;
/// `false` when it did.
pub fn sleep_unless_stopped(wait: Duration, stop: &AtomicBool) -> bool {
    let until = Instant::now().checked_add(wait);
    loop {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        let now = Instant::now();
        let left = until.map_or(SLEEP_SLICE, |until| until.saturating_duration_since(now));
        if left.is_zero() {
            return true;
        }
        std::thread::sleep(left.min(SLEEP_SLICE));
    }
}

/// Realtime pacing by timestamps, `Paced`'s rule (and so the capture loop's): each frame is due at its
/// timestamp's distance from the anchor (the first frame, or the last re-anchored one); a frame
/// due more than [`MAX_WAIT`] ahead (a gap in the recording) becomes the new anchor and goes out
/// at once, and so does a frame stamped before the anchor.
#[derive(Clone, Debug, Default)]
pub struct Schedule {
    anchor: Option<(Instant, u64)>,
    /// The anchor this schedule shares with others (a stereo pair), adopted at its first frame.
    shared: Option<SharedAnchor>,
    adopted: bool,
}

/// One anchor for the schedules of cameras that play in step (a stereo pair): the first of them
/// to pace a frame sets it and the others adopt it, so frames with the same timestamp go out
/// together whatever each camera's start-up took. A rewind or a gap re-anchors a schedule on
/// its own.
#[derive(Clone, Debug, Default)]
pub struct SharedAnchor(Arc<Mutex<Option<(Instant, u64)>>>);

impl SharedAnchor {
    fn adopt(&self, now: Instant, timestamp_ns: u64) -> (Instant, u64) {
        let mut anchor = self
            .0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        *anchor.get_or_insert((now, timestamp_ns))
    }
}

impl Schedule {
    /// A schedule that adopts `shared` at its first frame.
    pub fn shared(shared: SharedAnchor) -> Self {
        Self {
            shared: Some(shared),
            ..Self::default()
        }
    }

    /// Starts over: the next frame becomes the anchor (after a rewind).
    pub fn reset(&mut self) {
        self.anchor = None;
    }

    /// How long after `now` the frame stamped `timestamp_ns` is due; `None`: at once.
    pub fn wait_for(&mut self, timestamp_ns: u64, now: Instant) -> Option<Duration> {
        if self.anchor.is_none() && !self.adopted {
            if let Some(shared) = &self.shared {
                self.adopted = true;
                self.anchor = Some(shared.adopt(now, timestamp_ns));
            }
        }
        let Some((anchor_instant, anchor_timestamp_ns)) = self.anchor else {
            self.anchor = Some((now, timestamp_ns));
            return None;
        };
        let offset = Duration::from_nanos(timestamp_ns.saturating_sub(anchor_timestamp_ns));
        let wait = anchor_instant
            .checked_add(offset)
            .map_or(Duration::MAX, |due| due.saturating_duration_since(now));
        if wait > MAX_WAIT {
            tracing::warn!(
                wait_ms = wait.as_millis() as u64,
                timestamp_ns,
                "gap in the recording's timestamps; delivering the next frame now"
            );
            self.anchor = Some((now, timestamp_ns));
            return None;
        }
        (!wait.is_zero()).then_some(wait)
    }
}

/// Frame period used to space loops when neither a rate nor two timestamps give one (30 Hz; also
/// `MemoryLoop`'s).
pub(crate) const FALLBACK_PERIOD_NS: u64 = 33_333_333;

/// A source delivered at a chosen pace. Timestamps and sequence numbers keep increasing across
/// loops, so consumers see one continuous stream.
#[derive(Debug)]
pub struct Paced<S, C = SystemClock> {
    inner: S,
    pacing: Pacing,
    clock: C,
    /// When each frame is due (realtime pacing).
    schedule: Schedule,
    /// Frames delivered since the start or the last rewind (the clock of `rate_hz` pacing).
    frames_delivered: u64,
    /// How long the last frame waited for its due time.
    last_wait: Duration,
    /// Added to the inner source's timestamps and sequence numbers after each loop.
    loop_timestamp_offset_ns: u64,
    loop_sequence_offset: u64,
    first_timestamp_ns: Option<u64>,
    last_timestamp_ns: u64,
    last_sequence: u64,
    frames_this_pass: u64,
    loops_completed: u64,
}

impl<S: FrameSource> Paced<S, SystemClock> {
    pub fn new(inner: S, pacing: Pacing) -> Self {
        Self::with_clock(inner, pacing, SystemClock)
    }
}

impl<S: FrameSource, C: Clock> Paced<S, C> {
    pub fn with_clock(inner: S, pacing: Pacing, clock: C) -> Self {
        Self {
            inner,
            pacing,
            clock,
            schedule: Schedule::default(),
            frames_delivered: 0,
            last_wait: Duration::ZERO,
            loop_timestamp_offset_ns: 0,
            loop_sequence_offset: 0,
            first_timestamp_ns: None,
            last_timestamp_ns: 0,
            last_sequence: 0,
            frames_this_pass: 0,
            loops_completed: 0,
        }
    }

    /// Paces in step with every other source given the same `anchor` (a stereo pair).
    #[must_use]
    pub fn with_shared_anchor(mut self, anchor: SharedAnchor) -> Self {
        self.schedule = Schedule::shared(anchor);
        self
    }

    /// How many times the recording has been started over.
    pub fn loops_completed(&self) -> u64 {
        self.loops_completed
    }

    pub fn inner(&self) -> &S {
        &self.inner
    }

    pub fn into_inner(self) -> S {
        self.inner
    }

    fn period_ns(&self) -> u64 {
        if let Some(rate_hz) = self.pacing.rate_hz.filter(|rate| valid_rate_hz(*rate)) {
            return (1e9 / rate_hz).round().max(1.0) as u64;
        }
        match self.first_timestamp_ns {
            Some(first) if self.frames_this_pass > 1 && self.last_timestamp_ns > first => {
                (self.last_timestamp_ns - first) / (self.frames_this_pass - 1)
            }
            _ => FALLBACK_PERIOD_NS,
        }
    }

    /// Starts the recording over; `false` where looping is off, the pass had no frames, or the
    /// source cannot start over (logged: the stream then ends).
    fn start_next_loop(&mut self) -> bool {
        if !self.pacing.looping || self.frames_this_pass == 0 {
            return false;
        }
        let period_ns = self.period_ns();
        let duration_ns = self
            .first_timestamp_ns
            .map_or(0, |first| self.last_timestamp_ns.saturating_sub(first));
        if let Err(error) = self.inner.rewind() {
            tracing::warn!(
                error = %crate::errors::chain(&error),
                "cannot start the source over; it ends here"
            );
            return false;
        }
        self.loop_timestamp_offset_ns = self
            .loop_timestamp_offset_ns
            .saturating_add(duration_ns)
            .saturating_add(period_ns);
        self.loop_sequence_offset = self
            .loop_sequence_offset
            .saturating_add(self.last_sequence + 1);
        self.first_timestamp_ns = None;
        self.frames_this_pass = 0;
        self.loops_completed += 1;
        true
    }

    /// How long the last frame waited for its due time (the rest of a `next_frame` call was
    /// the source's own work).
    pub fn last_wait(&self) -> Duration {
        self.last_wait
    }

    /// How long after now the frame with this (adjusted) timestamp is due; `None`: at once (or
    /// not paced: `max`, or a live camera, which keeps its own time). [`Schedule`] decides, on
    /// the timestamps or, with `rate_hz`, on the frame count.
    fn due_in(&mut self, timestamp_ns: u64) -> Option<Duration> {
        if self.pacing.speed != PacingSpeed::Realtime || self.inner.is_live() {
            return None;
        }
        let pace_ns = match self.pacing.rate_hz.filter(|rate| valid_rate_hz(*rate)) {
            Some(rate_hz) => (self.frames_delivered as f64 * 1e9 / rate_hz) as u64,
            None => timestamp_ns,
        };
        self.frames_delivered += 1;
        self.schedule.wait_for(pace_ns, self.clock.now())
    }

    /// The next frame, looped and restamped; a frame that is not due yet is held with `sleep`
    /// (given the clock and the wait) before it is returned.
    fn next_paced(
        &mut self,
        pixels: &mut [u8],
        sleep: impl FnOnce(&mut C, Duration),
    ) -> Result<Next, SourceError> {
        let meta = loop {
            match self.inner.next_frame(pixels)? {
                Next::Frame(meta) => break meta,
                Next::EndOfStream => {
                    if !self.start_next_loop() {
                        return Ok(Next::EndOfStream);
                    }
                }
            }
        };
        self.first_timestamp_ns.get_or_insert(meta.timestamp_ns);
        self.last_timestamp_ns = meta.timestamp_ns;
        self.last_sequence = meta.sequence;
        self.frames_this_pass += 1;
        let paced = FrameMeta {
            sequence: meta.sequence.saturating_add(self.loop_sequence_offset),
            timestamp_ns: meta
                .timestamp_ns
                .saturating_add(self.loop_timestamp_offset_ns),
            ..meta
        };
        self.last_wait = Duration::ZERO;
        if let Some(wait) = self.due_in(paced.timestamp_ns) {
            let started = self.clock.now();
            sleep(&mut self.clock, wait);
            self.last_wait = self.clock.now().saturating_duration_since(started);
        }
        Ok(Next::Frame(paced))
    }
}

impl<S: FrameSource> Paced<S, SystemClock> {
    /// [`FrameSource::next_frame`], its wait sliced so that it ends once `stop` is set (the
    /// frame is still returned; the caller then sees `stop`). The capture loop reads its frames
    /// this way.
    pub fn next_frame_unless_stopped(
        &mut self,
        pixels: &mut [u8],
        stop: &AtomicBool,
    ) -> Result<Next, SourceError> {
        self.next_paced(pixels, |_, wait| {
            sleep_unless_stopped(wait, stop);
        })
    }
}

impl<S: FrameSource, C: Clock> FrameSource for Paced<S, C> {
    fn width(&self) -> u32 {
        self.inner.width()
    }

    fn height(&self) -> u32 {
        self.inner.height()
    }

    fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
        self.next_paced(pixels, Clock::sleep)
    }

    fn is_live(&self) -> bool {
        self.inner.is_live()
    }

    fn rewind(&mut self) -> Result<(), SourceError> {
        self.inner.rewind()?;
        self.schedule.reset();
        self.frames_delivered = 0;
        self.loop_timestamp_offset_ns = 0;
        self.loop_sequence_offset = 0;
        self.first_timestamp_ns = None;
        self.frames_this_pass = 0;
        Ok(())
    }
}

/// Lets a boxed source (as [`crate::capture::replay::open_replay`] returns) be wrapped.
impl<T: FrameSource + ?Sized> FrameSource for Box<T> {
    fn width(&self) -> u32 {
        (**self).width()
    }

    fn height(&self) -> u32 {
        (**self).height()
    }

    fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
        (**self).next_frame(pixels)
    }

    fn rewind(&mut self) -> Result<(), SourceError> {
        (**self).rewind()
    }

    // Without this a boxed V4L2 source would take the default (`false`) and be paced and
    // restamped like a replay.
    fn is_live(&self) -> bool {
        (**self).is_live()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A source of `count` 1x1 frames stamped `first + i * step`.
    struct Counting {
        count: u64,
        next: u64,
        first_ns: u64,
        step_ns: u64,
    }

    impl FrameSource for Counting {
        fn width(&self) -> u32 {
            1
        }
        fn height(&self) -> u32 {
            1
        }
        fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
            if self.next == self.count {
                return Ok(Next::EndOfStream);
            }
            pixels[0] = self.next as u8;
            let meta = FrameMeta {
                sequence: self.next,
                timestamp_ns: self.first_ns + self.next * self.step_ns,
                ..FrameMeta::default()
            };
            self.next += 1;
            Ok(Next::Frame(meta))
        }
        fn rewind(&mut self) -> Result<(), SourceError> {
            self.next = 0;
            Ok(())
        }
    }

    /// Simulated time: sleeping advances it, and every requested sleep is recorded.
    struct SimulatedClock {
        now: Instant,
        sleeps: Vec<Duration>,
    }

    impl Clock for SimulatedClock {
        fn now(&self) -> Instant {
            self.now
        }
        fn sleep(&mut self, duration: Duration) {
            self.sleeps.push(duration);
            self.now += duration;
        }
    }

    fn counting(count: u64) -> Counting {
        Counting {
            count,
            next: 0,
            first_ns: 1_000_000_000,
            step_ns: 50_000_000,
        }
    }

    fn clock() -> SimulatedClock {
        SimulatedClock {
            now: Instant::now(),
            sleeps: Vec::new(),
        }
    }

    fn drain<S: FrameSource, C: Clock>(source: &mut Paced<S, C>, limit: usize) -> Vec<FrameMeta> {
        let mut pixel = [0_u8];
        let mut metas = Vec::new();
        while metas.len() < limit {
            match source.next_frame(&mut pixel).unwrap() {
                Next::Frame(meta) => metas.push(meta),
                Next::EndOfStream => break,
            }
        }
        metas
    }

    #[test]
    fn realtime_sleeps_the_recorded_gaps() {
        let mut paced = Paced::with_clock(counting(3), Pacing::default(), clock());
        assert_eq!(drain(&mut paced, 10).len(), 3);
        assert_eq!(paced.clock.sleeps, vec![Duration::from_millis(50); 2]);
    }

    #[test]
    fn a_configured_rate_replaces_the_timestamps() {
        let pacing = Pacing {
            rate_hz: Some(10.0),
            ..Pacing::default()
        };
        let mut paced = Paced::with_clock(counting(3), pacing, clock());
        drain(&mut paced, 10);
        assert_eq!(paced.clock.sleeps, vec![Duration::from_millis(100); 2]);
    }

    #[test]
    fn max_never_sleeps_and_loop_keeps_time_increasing() {
        let pacing: Pacing = "max-loop".parse().unwrap();
        let mut paced = Paced::with_clock(counting(3), pacing, clock());
        let metas = drain(&mut paced, 7);
        assert!(paced.clock.sleeps.is_empty());
        let sequences: Vec<u64> = metas.iter().map(|meta| meta.sequence).collect();
        assert_eq!(sequences, [0, 1, 2, 3, 4, 5, 6]);
        for pair in metas.windows(2) {
            assert_eq!(pair[1].timestamp_ns - pair[0].timestamp_ns, 50_000_000);
        }
        assert_eq!(paced.loops_completed(), 2);
    }

    #[test]
    fn a_long_gap_is_not_slept_through() {
        let mut source = counting(3);
        source.step_ns = 60_000_000_000;
        let mut paced = Paced::with_clock(source, Pacing::default(), clock());
        drain(&mut paced, 10);
        assert!(paced.clock.sleeps.is_empty());
    }

    #[test]
    fn the_capture_schedule_caps_gaps_and_lets_early_frames_go() {
        let start = Instant::now();
        let mut schedule = Schedule::default();
        assert_eq!(
            schedule.wait_for(1_000, start),
            None,
            "the first frame anchors"
        );
        let second = 1_000 + 50_000_000;
        assert_eq!(
            schedule.wait_for(second, start),
            Some(Duration::from_millis(50))
        );
        // An hour ahead: not slept through, re-anchored there.
        let late = second + 3_600_000_000_000;
        assert_eq!(schedule.wait_for(late, start), None);
        assert_eq!(
            schedule.wait_for(late + 10_000_000, start),
            Some(Duration::from_millis(10))
        );
        // A timestamp before the anchor, or a u64::MAX one, never overflows.
        assert_eq!(schedule.wait_for(0, start), None);
        assert_eq!(schedule.wait_for(u64::MAX, start), None);
        schedule.reset();
        assert_eq!(schedule.wait_for(5, start), None);
    }

    #[test]
    fn schedules_sharing_an_anchor_play_in_step() {
        let start = Instant::now();
        let anchor = SharedAnchor::default();
        let (mut first, mut second) = (Schedule::shared(anchor.clone()), Schedule::shared(anchor));
        assert_eq!(
            first.wait_for(0, start),
            None,
            "the first frame sets the anchor"
        );
        // The second camera started 40 ms later: its frame 0 is overdue, goes at once, and its
        // frame at 100 ms is due when the first camera's is, not 40 ms after.
        let later = start + Duration::from_millis(40);
        assert_eq!(second.wait_for(0, later), None);
        assert_eq!(
            second.wait_for(100_000_000, later),
            Some(Duration::from_millis(60))
        );
        assert_eq!(
            first.wait_for(100_000_000, later),
            Some(Duration::from_millis(60))
        );
    }

    #[test]
    fn a_pacing_sleep_ends_when_the_stop_flag_is_set() {
        let stop = AtomicBool::new(true);
        // Returns at its first look at the flag: an hour-long wait is not slept.
        assert!(!sleep_unless_stopped(Duration::from_secs(3600), &stop));
        assert!(!sleep_unless_stopped(Duration::MAX, &stop));
        let running = AtomicBool::new(false);
        assert!(sleep_unless_stopped(Duration::from_millis(1), &running));
    }

    #[test]
    fn rates_are_bounded() {
        for good in [MIN_RATE_HZ, 30.0, MAX_RATE_HZ] {
            assert!(valid_rate_hz(good), "{good}");
        }
        for bad in [0.0, 1e-300, 0.09, 1000.5, f64::NAN, f64::INFINITY, -1.0] {
            assert!(!valid_rate_hz(bad), "{bad}");
        }
    }

    #[test]
    fn names_parse() {
        assert_eq!("max".parse::<Pacing>().unwrap().speed, PacingSpeed::Max);
        assert!("loop".parse::<Pacing>().unwrap().looping);
        assert!("fast".parse::<Pacing>().is_err());
    }

    /// The capture loop's entry: a frame due seconds ahead is returned at once when `stop` is
    /// set, and its wait is not counted as the source's time.
    #[test]
    fn a_stopped_wait_returns_the_frame_without_waiting_it_out() {
        let source = Counting {
            step_ns: 5_000_000_000,
            ..counting(2)
        };
        let mut paced = Paced::new(source, Pacing::new(PacingSpeed::Realtime, false));
        let stop = AtomicBool::new(false);
        let mut pixels = [0u8; 1];
        assert!(matches!(
            paced.next_frame_unless_stopped(&mut pixels, &stop),
            Ok(Next::Frame(_))
        ));
        assert_eq!(paced.last_wait(), Duration::ZERO);
        stop.store(true, Ordering::Relaxed);
        assert!(matches!(
            paced.next_frame_unless_stopped(&mut pixels, &stop),
            Ok(Next::Frame(meta)) if meta.sequence == 1
        ));
        // The frame was due 5 s later; a stopped wait gives up at its first check.
        assert!(
            paced.last_wait() < Duration::from_secs(4),
            "{:?}",
            paced.last_wait()
        );
    }
}
