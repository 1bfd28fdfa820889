//! Per-topic rate limits of `bridge` and `gateway`: at most `hz` messages a second of a topic,
//! chosen by their capture time (so a replay at full speed is thinned like a live camera), the
//! rest not encoded at all.

/// At most `hz` messages a second, by capture time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateLimit {
    /// Minimum gap between two messages let through, in ns; 0 lets every message through.
    interval_ns: u64,
    last_ns: Option<u64>,
}

/// A message is let through this early (as a share of the interval), so that 10 Hz of a
/// jittery 30 Hz camera is every third frame, not every fourth.
const SLACK: f64 = 0.1;

impl RateLimit {
    /// `hz` <= 0 (or not finite): no limit.
    #[must_use]
    pub fn new(hz: f64) -> Self {
        let interval_ns = if hz.is_finite() && hz > 0.0 {
            // At least 1 ns: a limit above 1 GHz is no limit in practice.
            ((1e9 / hz) * (1.0 - SLACK)).max(1.0) as u64
        } else {
            0
        };
        Self {
            interval_ns,
            last_ns: None,
        }
    }

    /// Whether the message captured at `timestamp_ns` goes out (and is counted as the last).
    /// A timestamp that goes back (a replay restarted) starts the limit over.
    pub fn admit(&mut self, timestamp_ns: u64) -> bool {
        if self.interval_ns == 0 {
            return true;
        }
        let due = match self.last_ns {
            None => true,
            Some(last) => timestamp_ns < last || timestamp_ns - last >= self.interval_ns,
        };
        if due {
            self.last_ns = Some(timestamp_ns);
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn admitted(hz: f64, period_ns: u64, count: u64) -> usize {
        let mut limit = RateLimit::new(hz);
        (0..count)
            .filter(|i| limit.admit(1_000 + i * period_ns))
            .count()
    }

    #[test]
    fn a_third_of_30_hz_is_every_third_frame() {
        let mut limit = RateLimit::new(10.0);
        let pattern: Vec<bool> = (0..9).map(|i| limit.admit(i * 33_333_333)).collect();
        assert_eq!(
            pattern,
            [true, false, false, true, false, false, true, false, false]
        );
    }

    #[test]
    fn no_limit_lets_everything_through() {
        assert_eq!(admitted(0.0, 1, 100), 100);
        assert_eq!(admitted(f64::NAN, 1, 100), 100);
        assert_eq!(admitted(-5.0, 1, 100), 100);
    }

    #[test]
    fn never_more_than_the_limit_over_a_second() {
        for hz in [1.0, 5.0, 10.0, 15.0, 29.0] {
            for period_ms in [10, 33, 40, 50] {
                let count = 1000 / period_ms;
                let got = admitted(hz, period_ms * 1_000_000, count);
                // The first message, then one per interval (1.1x the rate at most).
                assert!(
                    got as f64 <= 1.0 + hz * 1.1,
                    "{hz} Hz of a {period_ms} ms camera let {got} through"
                );
            }
        }
    }

    #[test]
    fn a_timestamp_going_back_starts_over() {
        let mut limit = RateLimit::new(1.0);
        assert!(limit.admit(10_000_000_000));
        assert!(!limit.admit(10_100_000_000));
        assert!(limit.admit(5_000_000_000));
    }
}
