//! One camera's metric scale over its frames: each frame's depth measured against its partner
//! frame (when one was found), the measurement filtered, the depth multiplied by the filtered
//! scale, and a warning when the partner keeps giving no sure measurement. The daemon's worker
//! (with partner frames from shared memory) and `infer` (from the same recording) share it.

use fisheye_depth_wire::{ScaleInfo, ScaleSource};

use super::{PairSettings, ScaleFilter, ScaleState, StereoError, StereoScale};
use crate::calibration::RigCamera;

/// After this many paired frames in a row without an accepted measurement the tracker warns
/// (and again at each doubling).
const UNSURE_WARNING_FRAMES: u64 = 30;

/// Counters of one camera's scale.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StereoReport {
    /// Frames that had a partner frame within the gap.
    pub paired: u64,
    /// Frames that had none (missing, late or too far in time).
    pub unpaired: u64,
    /// Frames whose measurement the filter accepted.
    pub accepted: u64,
    /// Frames left without a metric scale (none known yet).
    pub unscaled: u64,
    /// Partner frames of the wrong size, or receive errors (the daemon's stage counts them).
    pub bad_partner_frames: u64,
}

/// The scale of one camera from its partner.
pub struct ScaleTracker {
    partner: String,
    sweep: StereoScale,
    filter: ScaleFilter,
    /// Capture time of the frame whose measurement was last accepted.
    last_accepted_ns: Option<u64>,
    /// Paired frames since the last accepted measurement.
    unsure_in_row: u64,
    pub report: StereoReport,
}

impl ScaleTracker {
    /// The tracker of `camera` against `partner`; refused (with the reason) when the pair
    /// cannot give a scale: no pose, an implausible baseline, no overlap.
    pub fn new(
        camera: &RigCamera,
        partner: &RigCamera,
        settings: &PairSettings,
    ) -> Result<Self, StereoError> {
        Ok(Self {
            partner: partner.name.clone(),
            sweep: StereoScale::for_pair(camera, partner, settings.sweep)?,
            filter: ScaleFilter::new(settings.filter),
            last_accepted_ns: None,
            unsure_in_row: 0,
            report: StereoReport::default(),
        })
    }

    pub fn partner(&self) -> &str {
        &self.partner
    }

    /// Measures this frame's `depth` (of `pixels`, captured at `capture_ns`) against
    /// `partner_pixels` (`None`: no partner frame), filters, multiplies `depth` by the filtered
    /// scale once one is known, and returns the state and what the wire headers carry.
    pub fn apply(
        &mut self,
        capture_ns: u64,
        pixels: &[u8],
        partner_pixels: Option<&[u8]>,
        depth: &mut [f32],
    ) -> (ScaleState, ScaleInfo) {
        if partner_pixels.is_some() {
            self.report.paired += 1;
        } else {
            self.report.unpaired += 1;
        }
        let measurement = partner_pixels.and_then(|p| self.sweep.measure(depth, pixels, p));
        let state = self.filter.update(measurement);
        let accepted = state.source != ScaleSource::None && state.stale_frames == 0;
        if accepted {
            self.unsure_in_row = 0;
            self.report.accepted += 1;
            self.last_accepted_ns = Some(capture_ns);
        } else if partner_pixels.is_some() {
            self.unsure_in_row += 1;
            self.warn_if_unsure_long();
        }
        if state.source == ScaleSource::None {
            self.report.unscaled += 1;
            return (state, state.to_wire(0));
        }
        let factor = state.scale as f32;
        for d in depth.iter_mut() {
            *d *= factor;
        }
        let age_ns = self
            .last_accepted_ns
            .map_or(0, |at| capture_ns.saturating_sub(at));
        (state, state.to_wire(age_ns))
    }

    fn warn_if_unsure_long(&self) {
        let n = self.unsure_in_row;
        if n >= UNSURE_WARNING_FRAMES
            && n.is_multiple_of(UNSURE_WARNING_FRAMES)
            && (n / UNSURE_WARNING_FRAMES).is_power_of_two()
        {
            tracing::warn!(
                partner = %self.partner,
                frames = n,
                "no sure metric scale from the stereo partner for these frames in a row: the \
                 views do not agree at any scale (a blank or dark view, or a wrong extrinsic: \
                 check both cameras' body-from-camera); depth keeps the last good scale, \
                 flagged stale, or stays relative if there was none"
            );
        }
    }
}
