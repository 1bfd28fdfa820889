//! systemd's service notification protocol (sd_notify(3)), spoken directly: one datagram per
//! state change to the socket in `NOTIFY_SOCKET` (a path, or `@name` in the abstract namespace).
//! `READY=1` once the pipeline runs, `WATCHDOG=1` while it makes progress, `STOPPING=1` at the end.
//! Outside systemd (`NOTIFY_SOCKET` unset) nothing is sent.

use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::{Duration, Instant};

use fisheye_depth::pipeline::Progress;

/// The notification socket of the service manager.
pub struct Notifier {
    socket: UnixDatagram,
    address: SocketAddr,
}

impl Notifier {
    /// The notifier systemd asked for, if any; an unusable `NOTIFY_SOCKET` is logged and ignored
    /// (the daemon still runs; systemd then reports the missing readiness itself).
    pub fn from_env() -> Option<Self> {
        let target = std::env::var_os("NOTIFY_SOCKET")?;
        let target = target.to_string_lossy().into_owned();
        match Self::connect(&target) {
            Ok(notifier) => Some(notifier),
            Err(error) => {
                tracing::warn!(socket = %target, error = %fisheye_depth::errors::chain(&error), "cannot use NOTIFY_SOCKET");
                None
            }
        }
    }

    fn connect(target: &str) -> std::io::Result<Self> {
        let address = match target.strip_prefix('@') {
            Some(name) => {
                use std::os::linux::net::SocketAddrExt;
                SocketAddr::from_abstract_name(name.as_bytes())?
            }
            None => SocketAddr::from_pathname(target)?,
        };
        Ok(Self {
            socket: UnixDatagram::unbound()?,
            address,
        })
    }

    /// Sends one state line; a failure is logged, never fatal.
    pub fn notify(&self, state: &str) {
        if let Err(error) = self.socket.send_to_addr(state.as_bytes(), &self.address) {
            tracing::warn!(error = %fisheye_depth::errors::chain(&error), state, "cannot notify the service manager");
        }
    }
}

/// systemd's watchdog, fed by the pipeline's progress rather than by a timer: a ping is due each
/// half of `WATCHDOG_USEC` only if every watched thread got at least one more frame through since
/// the last ping. A stalled camera or worker therefore stops the pings and systemd restarts the
/// service.
pub struct Watchdog {
    interval: Duration,
    last_ping: Instant,
    watched: Vec<Progress>,
    counts: Vec<u64>,
}

impl Watchdog {
    /// The watchdog systemd asked for (`WATCHDOG_USEC`, and `WATCHDOG_PID` naming this process
    /// where set); `None` without one or without anything to watch.
    pub fn from_env(watched: Vec<Progress>) -> Option<Self> {
        let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.trim().parse().ok()?;
        if let Ok(pid) = std::env::var("WATCHDOG_PID") {
            if pid.trim().parse::<u32>().ok() != Some(std::process::id()) {
                return None;
            }
        }
        if usec == 0 || watched.is_empty() {
            return None;
        }
        Some(Self::new(Duration::from_micros(usec), watched))
    }

    fn new(timeout: Duration, watched: Vec<Progress>) -> Self {
        let counts = watched.iter().map(Progress::count).collect();
        Self {
            interval: timeout / 2,
            last_ping: Instant::now(),
            watched,
            counts,
        }
    }

    /// Whether a ping is due now: half the timeout has passed and every watched thread moved on.
    pub fn due(&mut self) -> bool {
        if self.last_ping.elapsed() < self.interval {
            return false;
        }
        let counts: Vec<u64> = self.watched.iter().map(Progress::count).collect();
        let moved = counts
            .iter()
            .zip(&self.counts)
            .all(|(now, then)| now > then);
        if moved {
            self.counts = counts;
            self.last_ping = Instant::now();
        }
        moved
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watchdog_is_fed_only_when_every_watched_thread_moved() {
        let (a, b) = (Progress::default(), Progress::default());
        let mut watchdog = Watchdog::new(Duration::ZERO, vec![a.clone(), b.clone()]);
        assert!(!watchdog.due(), "nothing moved yet");
        a.tick();
        assert!(!watchdog.due(), "only one camera moved");
        b.tick();
        assert!(watchdog.due());
        assert!(!watchdog.due(), "no progress since the last ping");
    }

    #[test]
    fn a_notifier_sends_its_state_to_the_socket() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("notify");
        let manager = UnixDatagram::bind(&path).expect("bind");
        let notifier = Notifier::connect(path.to_str().expect("utf-8")).expect("connect");
        notifier.notify("READY=1");
        let mut buffer = [0u8; 64];
        let n = manager.recv(&mut buffer).expect("recv");
        assert_eq!(&buffer[..n], b"READY=1");
    }
}
