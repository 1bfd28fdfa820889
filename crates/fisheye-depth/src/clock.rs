//! The clocks the service stamps and times with, in nanoseconds: one definition each.

/// CLOCK_MONOTONIC: system-wide, so latencies hold across processes (and V4L2 drivers stamp
/// frames with it).
pub fn monotonic_ns() -> u64 {
    let now = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    now.tv_sec as u64 * 1_000_000_000 + now.tv_nsec as u64
}

/// CLOCK_REALTIME since the Unix epoch.
pub fn realtime_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The CLOCK_REALTIME reading of an instant stamped with CLOCK_MONOTONIC (a V4L2 driver's
/// buffer stamp): now on the realtime clock, less how long ago the instant was. Both clocks are
/// read back to back, so the error is the gap between the two reads (well under a microsecond)
/// plus any realtime step (NTP) since the instant.
pub fn realtime_of_monotonic(monotonic_stamp_ns: u64) -> u64 {
    let (monotonic, realtime) = (monotonic_ns(), realtime_ns());
    realtime.saturating_sub(monotonic.saturating_sub(monotonic_stamp_ns))
}

/// The process's CPU time, all threads (CLOCK_PROCESS_CPUTIME_ID).
pub fn process_cpu_ns() -> u64 {
    let now = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
    now.tv_sec as u64 * 1_000_000_000 + now.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_monotonic_clock_does_not_go_back() {
        let a = super::monotonic_ns();
        let b = super::monotonic_ns();
        assert!(b >= a && a > 0);
        assert!(
            super::realtime_ns() > 1_600_000_000_000_000_000,
            "after 2020"
        );
    }

    #[test]
    fn a_monotonic_stamp_maps_to_the_realtime_of_that_instant() {
        let before = super::realtime_ns();
        let stamp = super::monotonic_ns();
        let after = super::realtime_ns();
        let mapped = super::realtime_of_monotonic(stamp);
        // Within the reads around the stamp (plus a millisecond for a slow scheduler).
        assert!(mapped + 1_000_000 >= before && mapped <= after + 1_000_000);
        // An instant 10 ms earlier maps 10 ms earlier.
        let earlier = super::realtime_of_monotonic(stamp - 10_000_000);
        assert!(mapped.abs_diff(earlier + 10_000_000) < 1_000_000);
    }
}
