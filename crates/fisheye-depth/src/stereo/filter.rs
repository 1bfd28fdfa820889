//! The scale over time: a Kalman filter on ln(scale) with a random-walk model (the student's
//! scale drifts slowly from frame to frame), measurements weighted by their variance, gated
//! against outliers, and the last good scale kept (flagged stale) when a frame gives none.

use fisheye_depth_wire::{ScaleInfo, ScaleSource};

use super::ScaleMeasurement;

/// The filtered scale after a frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ScaleState {
    pub source: ScaleSource,
    /// Metric depth = `scale` x the student's depth (1 when `source` is `None`).
    pub scale: f64,
    /// Standard deviation of ln(scale).
    pub log_sigma: f64,
    /// The last accepted measurement's confidence, 0..1.
    pub confidence: f64,
    /// Points behind the last accepted measurement.
    pub points: usize,
    /// Frames since the last accepted measurement (0: this frame's was accepted).
    pub stale_frames: u32,
}

/// Filter settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterSettings {
    /// Random-walk standard deviation of ln(scale) per frame.
    pub drift_per_frame: f64,
    /// Measurements under this confidence are not used (measured on rendered pairs of the
    /// example rig: 0.29..0.34 in normal light, 0.11..0.15 in low light, 0.04 with the baseline's
    /// sign flipped; tests/integration/stereo.rs).
    pub min_confidence: f64,
    /// A measurement's ln(scale) standard deviation is at least this.
    pub min_log_sigma: f64,
    /// Measurements further than this many standard deviations from the state are outliers.
    pub gate_sigmas: f64,
    /// After this many outliers in a row the state restarts from the next measurement.
    pub max_rejections: u32,
}

impl ScaleState {
    /// The wire's form; `age_ns` is the capture time since the last accepted measurement.
    pub fn to_wire(&self, age_ns: u64) -> ScaleInfo {
        ScaleInfo {
            source: self.source as u32,
            flags: if self.stale_frames > 0 {
                ScaleInfo::STALE
            } else {
                0
            },
            factor: self.scale as f32,
            confidence: self.confidence as f32,
            log_sigma: self.log_sigma as f32,
            points: u32::try_from(self.points).unwrap_or(u32::MAX),
            age_ns,
        }
    }
}

impl Default for FilterSettings {
    fn default() -> Self {
        Self {
            drift_per_frame: 0.01,
            min_confidence: 0.08,
            min_log_sigma: 0.01,
            gate_sigmas: 4.0,
            max_rejections: 5,
        }
    }
}

/// The scale of one camera over time.
#[derive(Clone, Debug, Default)]
pub struct ScaleFilter {
    settings: FilterSettings,
    state: ScaleState,
    /// ln(scale) and its variance, once a measurement was accepted.
    estimate: Option<(f64, f64)>,
    rejections: u32,
}

impl ScaleFilter {
    pub fn new(settings: FilterSettings) -> Self {
        Self {
            settings,
            state: ScaleState {
                scale: 1.0,
                ..ScaleState::default()
            },
            estimate: None,
            rejections: 0,
        }
    }

    /// The state after this frame's measurement (`None`: the partner frame was missing, late
    /// or gave no scale).
    pub fn update(&mut self, measurement: Option<ScaleMeasurement>) -> ScaleState {
        let s = self.settings;
        if let Some((_, variance)) = &mut self.estimate {
            *variance += s.drift_per_frame * s.drift_per_frame;
        }
        let usable = measurement
            .filter(|m| m.confidence >= s.min_confidence && m.scale.is_finite() && m.scale > 0.0);
        let accepted = usable.and_then(|m| {
            let z = m.scale.ln();
            let r = m.log_sigma.max(s.min_log_sigma).powi(2);
            match self.estimate {
                None => {
                    self.estimate = Some((z, r));
                    Some(m)
                }
                Some((mean, variance)) => {
                    let outlier = (z - mean).abs() > s.gate_sigmas * (variance + r).sqrt();
                    if outlier && self.rejections < s.max_rejections {
                        self.rejections += 1;
                        return None;
                    }
                    let (mean, variance) = if outlier {
                        (z, r) // too many outliers in a row: the state was wrong
                    } else {
                        let gain = variance / (variance + r);
                        (mean + gain * (z - mean), (1.0 - gain) * variance)
                    };
                    self.estimate = Some((mean, variance));
                    Some(m)
                }
            }
        });
        match (accepted, self.estimate) {
            (Some(m), Some((mean, variance))) => {
                self.rejections = 0;
                self.state = ScaleState {
                    source: ScaleSource::Stereo,
                    scale: mean.exp(),
                    log_sigma: variance.sqrt(),
                    confidence: m.confidence,
                    points: m.points,
                    stale_frames: 0,
                };
            }
            (_, Some((mean, variance))) => {
                self.state.scale = mean.exp();
                self.state.log_sigma = variance.sqrt();
                self.state.stale_frames = self.state.stale_frames.saturating_add(1);
            }
            (_, None) => {}
        }
        self.state
    }

    pub fn state(&self) -> ScaleState {
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn measurement(scale: f64) -> ScaleMeasurement {
        ScaleMeasurement {
            scale,
            confidence: 0.5,
            points: 500,
            log_sigma: 0.02,
        }
    }

    #[test]
    fn no_measurement_no_scale() {
        let mut filter = ScaleFilter::new(FilterSettings::default());
        let state = filter.update(None);
        assert_eq!(state.source, ScaleSource::None);
        assert!((state.scale - 1.0).abs() < 1e-12);
    }

    #[test]
    fn it_converges_keeps_the_last_scale_and_rejects_an_outlier() {
        let mut filter = ScaleFilter::new(FilterSettings::default());
        for k in 0..20 {
            let noise = if k % 2 == 0 { 1.02 } else { 0.98 };
            filter.update(Some(measurement(2.5 * noise)));
        }
        let state = filter.state();
        assert_eq!(state.source, ScaleSource::Stereo);
        assert!((state.scale - 2.5).abs() < 0.03, "{state:?}");
        // A missing partner frame: the last scale, flagged stale.
        let stale = filter.update(None);
        assert_eq!(stale.stale_frames, 1);
        assert!((stale.scale - state.scale).abs() < 1e-12);
        assert!(stale.log_sigma > state.log_sigma);
        // One wild measurement is gated out.
        let after = filter.update(Some(measurement(9.0)));
        assert!((after.scale - state.scale).abs() < 0.05, "{after:?}");
        assert_eq!(after.stale_frames, 2);
        // An unsure one is not used.
        let unsure = filter.update(Some(ScaleMeasurement {
            confidence: 0.01,
            ..measurement(5.0)
        }));
        assert_eq!(unsure.stale_frames, 3);
    }

    #[test]
    fn a_lasting_change_is_followed() {
        let mut filter = ScaleFilter::new(FilterSettings::default());
        for _ in 0..10 {
            filter.update(Some(measurement(1.0)));
        }
        for _ in 0..12 {
            filter.update(Some(measurement(3.0)));
        }
        assert!(
            (filter.state().scale - 3.0).abs() < 0.1,
            "{:?}",
            filter.state()
        );
    }
}
