//! Per-stage latency windows: a fixed ring of the most recent samples, so steady-state
//! bookkeeping allocates nothing.

use std::time::Duration;

/// Samples kept per stage.
const WINDOW: usize = 1024;

/// The most recent latencies of one stage, in nanoseconds.
#[derive(Clone, Debug)]
pub struct LatencyWindow {
    samples_ns: Vec<u64>,
    next: usize,
    filled: usize,
    scratch: Vec<u64>,
}

impl Default for LatencyWindow {
    fn default() -> Self {
        Self {
            samples_ns: vec![0; WINDOW],
            next: 0,
            filled: 0,
            scratch: Vec::with_capacity(WINDOW),
        }
    }
}

impl LatencyWindow {
    pub fn push(&mut self, duration: Duration) {
        self.push_ns(duration.as_nanos() as u64);
    }

    pub fn push_ns(&mut self, ns: u64) {
        self.samples_ns[self.next] = ns;
        self.next = (self.next + 1) % WINDOW;
        self.filled = (self.filled + 1).min(WINDOW);
    }

    pub fn len(&self) -> usize {
        self.filled
    }

    /// The samples in the window, in no particular order.
    pub fn samples_ns(&self) -> &[u64] {
        &self.samples_ns[..self.filled]
    }

    pub fn is_empty(&self) -> bool {
        self.filled == 0
    }

    /// The q-quantile (0..=1) of the window in milliseconds, `None` when empty.
    pub fn quantile_ms(&mut self, q: f64) -> Option<f64> {
        if self.filled == 0 {
            return None;
        }
        self.scratch.clear();
        self.scratch
            .extend_from_slice(&self.samples_ns[..self.filled]);
        let index = quantile_index(self.filled, q);
        let (_, value, _) = self.scratch.select_nth_unstable(index);
        Some(*value as f64 / 1e6)
    }
}

/// Where the q-quantile (0..=1, clamped) of `len` sorted samples lies: the nearest rank of
/// `(len - 1) q`, the one definition every percentile in the service uses. `len` must be > 0.
pub fn quantile_index(len: usize, q: f64) -> usize {
    ((len.saturating_sub(1)) as f64 * q.clamp(0.0, 1.0)).round() as usize
}

/// Latency windows of every stage of the pipeline.
#[derive(Clone, Debug, Default)]
pub struct StageStats {
    pub handoff: LatencyWindow,
    pub preprocess: LatencyWindow,
    pub inference: LatencyWindow,
    pub postprocess: LatencyWindow,
    /// The stereo stage's pairing: the partner's frames taken in and the one for this frame
    /// found (waiting for it when it is not there yet).
    pub pairing: LatencyWindow,
    /// The stereo stage's scale: the sweep, the filter, the depth scaled.
    pub scale: LatencyWindow,
    pub cloud: LatencyWindow,
    pub publish: LatencyWindow,
    /// Capture to the depth map sent (the cloud is made after it).
    pub end_to_end: LatencyWindow,
    /// Capture to the cloud sent.
    pub cloud_end_to_end: LatencyWindow,
}

impl StageStats {
    /// `name p50/p99 ms` for every stage with samples.
    pub fn summary(&mut self) -> String {
        let mut parts = Vec::new();
        for (name, window) in [
            ("handoff", &mut self.handoff),
            ("preprocess", &mut self.preprocess),
            ("inference", &mut self.inference),
            ("postprocess", &mut self.postprocess),
            ("pairing", &mut self.pairing),
            ("scale", &mut self.scale),
            ("cloud", &mut self.cloud),
            ("publish", &mut self.publish),
            ("end_to_end", &mut self.end_to_end),
            ("cloud_end_to_end", &mut self.cloud_end_to_end),
        ] {
            if let (Some(p50), Some(p99)) = (window.quantile_ms(0.5), window.quantile_ms(0.99)) {
                parts.push(format!("{name} {p50:.2}/{p99:.2}"));
            }
        }
        format!("p50/p99 ms: {}", parts.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_window() {
        let mut window = LatencyWindow::default();
        assert_eq!(window.quantile_ms(0.5), None);
        for ms in 1..=101u64 {
            window.push_ns(ms * 1_000_000);
        }
        assert_eq!(window.quantile_ms(0.5), Some(51.0));
        assert_eq!(window.quantile_ms(1.0), Some(101.0));
    }
}
