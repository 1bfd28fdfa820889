//! The worker's stereo stage (docs/stereo.md): the partner camera's frames, received from its own
//! frame service like any subscriber's and copied into a small ring, pair with this camera's
//! frames by timestamp as each frame is received; after the network, the pair's plane sweep measures the metric scale, the filter smooths it,
//! and the depth is multiplied by it in place before the cloud is made. A frame without a
//! partner frame close enough in time keeps the last good scale, flagged stale. The ring and
//! the sweep's buffers are sized at construction: nothing is allocated per frame.

use std::time::{Duration, Instant};

use fisheye_depth_client::FrameSubscriber;
use fisheye_depth_wire::{FrameHeader, ScaleInfo, ScaleSource};

use crate::calibration::RigCamera;
use crate::stereo::{PairSettings, ScaleFilter, StereoError, StereoScale};

/// Partner frames kept for pairing: at 30 Hz a quarter of a second.
const RING_FRAMES: usize = 8;
/// After this many paired frames in a row without an accepted measurement the stage warns (and
/// again at each doubling).
const UNSURE_WARNING_FRAMES: u64 = 30;
/// How long the stage waits for a partner frame not yet arrived (the partner's capture runs a
/// little behind this camera's).
const PARTNER_WAIT: Duration = Duration::from_millis(20);

/// Counters of the stage, for the worker's report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StereoReport {
    /// Frames that found a partner frame within the gap.
    pub paired: u64,
    /// Frames that found none (missing, late or too far in time).
    pub unpaired: u64,
    /// Frames whose measurement the filter accepted.
    pub accepted: u64,
    /// Frames sent without a metric scale (none known yet).
    pub unscaled: u64,
    /// Partner frames of the wrong size, or receive errors.
    pub bad_partner_frames: u64,
}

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
    partner: String,
    subscriber: FrameSubscriber,
    ring: Vec<PartnerFrame>,
    next_slot: usize,
    sweep: StereoScale,
    filter: ScaleFilter,
    max_gap_ns: u64,
    /// Capture time of the frame whose measurement was last accepted.
    last_accepted_ns: Option<u64>,
    /// Paired frames since the last accepted measurement.
    unsure_in_row: u64,
    pub report: StereoReport,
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
        let sweep = StereoScale::for_pair(camera, partner, settings.sweep)?;
        let pixels = partner.model.width() as usize * partner.model.height() as usize;
        let ring = (0..RING_FRAMES)
            .map(|_| PartnerFrame {
                stamp_ns: 0,
                filled: false,
                pixels: vec![0; pixels],
            })
            .collect();
        Ok(Self {
            partner: partner.name.clone(),
            subscriber,
            ring,
            next_slot: 0,
            sweep,
            filter: ScaleFilter::new(settings.filter),
            max_gap_ns: settings.max_pair_gap_ns,
            last_accepted_ns: None,
            unsure_in_row: 0,
            report: StereoReport::default(),
        })
    }

    pub fn partner(&self) -> &str {
        &self.partner
    }

    /// Finds the partner frame of `frame`, taking in what the partner sent meanwhile. Called
    /// when the frame is received, before the network runs: the partner's queue holds only its
    /// newest few frames, and the network takes several frame periods.
    pub fn pair(&mut self, frame: &FrameHeader) -> Option<Paired> {
        let slot = self.partner_frame(pair_stamp(frame));
        if slot.is_some() {
            self.report.paired += 1;
        } else {
            self.report.unpaired += 1;
        }
        slot.map(Paired)
    }

    /// Measures the scale of this frame's `depth` against its partner frame (from
    /// [`Self::pair`]), filters it, multiplies `depth` by the filtered scale once one is known,
    /// and returns what the headers carry.
    pub fn apply(
        &mut self,
        frame: &FrameHeader,
        paired: Option<Paired>,
        pixels: &[u8],
        depth: &mut [f32],
    ) -> ScaleInfo {
        let slot = paired.map(|Paired(slot)| slot);
        let measurement =
            slot.and_then(|slot| self.sweep.measure(depth, pixels, &self.ring[slot].pixels));
        let state = self.filter.update(measurement);
        let accepted = state.source != ScaleSource::None && state.stale_frames == 0;
        if accepted {
            self.unsure_in_row = 0;
        } else if slot.is_some() {
            self.unsure_in_row += 1;
            let n = self.unsure_in_row;
            if n >= UNSURE_WARNING_FRAMES
                && (n / UNSURE_WARNING_FRAMES).is_power_of_two()
                && n.is_multiple_of(UNSURE_WARNING_FRAMES)
            {
                tracing::warn!(
                    partner = %self.partner,
                    frames = n,
                    "no sure metric scale from the stereo partner for these frames in a row: \
                     the views do not agree at any scale (a blank or dark view, or a wrong \
                     extrinsic: check both cameras' body-from-camera); depth keeps the last \
                     good scale, flagged stale, or stays relative if there was none"
                );
            }
        }
        if state.source == ScaleSource::None {
            self.report.unscaled += 1;
            return state.to_wire(0);
        }
        if accepted {
            self.report.accepted += 1;
            self.last_accepted_ns = Some(frame.capture_timestamp_monotonic_ns);
        }
        let factor = state.scale as f32;
        for d in depth.iter_mut() {
            *d *= factor;
        }
        let age_ns = self.last_accepted_ns.map_or(0, |at| {
            frame.capture_timestamp_monotonic_ns.saturating_sub(at)
        });
        state.to_wire(age_ns)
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
            self.report.bad_partner_frames += 1;
            return;
        }
        slot.pixels.copy_from_slice(data);
        slot.stamp_ns = pair_stamp(header);
        slot.filled = true;
        self.next_slot = (self.next_slot + 1) % self.ring.len();
    }

    fn bad_partner(&mut self, error: &dyn std::error::Error) {
        self.report.bad_partner_frames += 1;
        if self.report.bad_partner_frames.is_power_of_two() {
            tracing::warn!(partner = %self.partner, error = %crate::errors::chain(error), "partner frame receive failed");
        }
    }
}
