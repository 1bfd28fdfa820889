//! The worker's stereo stage (docs/stereo.md): the partner camera's frames, received from its own
//! frame service like any subscriber's and copied into a small ring, pair with this camera's
//! frames by timestamp as each frame is received; after the network, the pair gives the depth
//! its metric scale (`stereo::ScaleTracker`) in place, before the cloud is made. A frame without
//! a partner frame close enough in time keeps the last good scale, flagged stale. The ring and
//! the sweep's buffers are sized at construction: nothing is allocated per frame.

use std::time::{Duration, Instant};

use fisheye_depth_client::FrameSubscriber;
use fisheye_depth_wire::{FrameHeader, ScaleInfo};

use crate::calibration::RigCamera;
use crate::stereo::{PairSettings, ScaleTracker, StereoError, StereoReport};

/// Partner frames kept for pairing: at 30 Hz a quarter of a second.
const RING_FRAMES: usize = 8;
/// How long the stage waits for a partner frame not yet arrived (the partner's capture runs a
/// little behind this camera's).
const PARTNER_WAIT: Duration = Duration::from_millis(20);

/// A partner frame found for a frame: its place in the ring, valid until the next
/// [`StereoStage::pair`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Paired(usize);

struct PartnerFrame {
    stamp_ns: u64,
    filled: bool,
    pixels: Vec<u8>,
}

/// One camera's stereo stage.
pub struct StereoStage {
    subscriber: FrameSubscriber,
    ring: Vec<PartnerFrame>,
    next_slot: usize,
    tracker: ScaleTracker,
    max_gap_ns: u64,
}

/// The time a frame pairs by: the source's own stamp (a recording's time, the driver's exposure
/// stamp, the synthetic clock), the capture stamp where the source has none.
fn pair_stamp(header: &FrameHeader) -> u64 {
    if header.source_timestamp_ns == 0 {
        header.capture_timestamp_monotonic_ns
    } else {
        header.source_timestamp_ns
    }
}

impl StereoStage {
    /// The stage of `camera` with `partner`'s frames from `subscriber`. Refused (with the
    /// reason) when the pair cannot give a scale: no pose, an implausible baseline, no overlap.
    pub fn new(
        camera: &RigCamera,
        partner: &RigCamera,
        subscriber: FrameSubscriber,
        settings: &PairSettings,
    ) -> Result<Self, StereoError> {
        let tracker = ScaleTracker::new(camera, partner, settings)?;
        let pixels = partner.model.width() as usize * partner.model.height() as usize;
        let ring = (0..RING_FRAMES)
            .map(|_| PartnerFrame {
                stamp_ns: 0,
                filled: false,
                pixels: vec![0; pixels],
            })
            .collect();
        Ok(Self {
            subscriber,
            ring,
            next_slot: 0,
            tracker,
            max_gap_ns: settings.max_pair_gap_ns,
        })
    }

    pub fn partner(&self) -> &str {
        self.tracker.partner()
    }

    pub fn report(&self) -> StereoReport {
        self.tracker.report
    }

    /// Finds the partner frame of `frame`, taking in what the partner sent meanwhile. Called
    /// when the frame is received, before the network runs: the partner's queue holds only its
    /// newest few frames, and the network takes several frame periods.
    pub fn pair(&mut self, frame: &FrameHeader) -> Option<Paired> {
        self.partner_frame(pair_stamp(frame)).map(Paired)
    }

    /// Gives `depth` its metric scale from the partner frame [`Self::pair`] found (or carries the
    /// last one over), and returns what the headers carry.
    pub fn apply(
        &mut self,
        frame: &FrameHeader,
        paired: Option<Paired>,
        pixels: &[u8],
        depth: &mut [f32],
    ) -> ScaleInfo {
        let partner = paired.map(|Paired(slot)| self.ring[slot].pixels.as_slice());
        let (_, info) =
            self.tracker
                .apply(frame.capture_timestamp_monotonic_ns, pixels, partner, depth);
        info
    }

    /// The ring slot of the partner frame nearest `stamp_ns` within the gap, receiving what the
    /// partner sent meanwhile and waiting a little for one not yet there.
    fn partner_frame(&mut self, stamp_ns: u64) -> Option<usize> {
        loop {
            match self.subscriber.try_recv() {
                Ok(Some(message)) => self.store(message.header(), message.data()),
                Ok(None) => break,
                Err(error) => {
                    self.bad_partner(&error);
                    break;
                }
            }
        }
        if let Some(slot) = self.nearest(stamp_ns) {
            return Some(slot);
        }
        let deadline = Instant::now() + PARTNER_WAIT;
        while let Some(remaining) = deadline.checked_duration_since(Instant::now()) {
            match self.subscriber.recv(remaining) {
                Ok(Some(message)) => {
                    let later = pair_stamp(message.header()) > stamp_ns + self.max_gap_ns;
                    self.store(message.header(), message.data());
                    if let Some(slot) = self.nearest(stamp_ns) {
                        return Some(slot);
                    }
                    if later {
                        return None;
                    }
                }
                Ok(None) => return None,
                Err(error) => {
                    self.bad_partner(&error);
                    return None;
                }
            }
        }
        None
    }

    fn nearest(&self, stamp_ns: u64) -> Option<usize> {
        self.ring
            .iter()
            .enumerate()
            .filter(|(_, f)| f.filled && f.stamp_ns.abs_diff(stamp_ns) <= self.max_gap_ns)
            .min_by_key(|(_, f)| f.stamp_ns.abs_diff(stamp_ns))
            .map(|(slot, _)| slot)
    }

    fn store(&mut self, header: &FrameHeader, data: &[u8]) {
        let slot = &mut self.ring[self.next_slot];
        if data.len() != slot.pixels.len() || header.stride_bytes != header.width {
            self.tracker.report.bad_partner_frames += 1;
            return;
        }
        slot.pixels.copy_from_slice(data);
        slot.stamp_ns = pair_stamp(header);
        slot.filled = true;
        self.next_slot = (self.next_slot + 1) % self.ring.len();
    }

    fn bad_partner(&mut self, error: &dyn std::error::Error) {
        let report = &mut self.tracker.report;
        report.bad_partner_frames += 1;
        if report.bad_partner_frames.is_power_of_two() {
            tracing::warn!(partner = %self.tracker.partner(), error = %crate::errors::chain(error), "partner frame receive failed");
        }
    }
}
