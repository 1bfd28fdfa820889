//! Lock-step between one capture loop and one inference worker of the same process: the capture
//! loop sends the next frame only when the worker asks for one, so every frame becomes a depth
//! map and none is produced only to be skipped. The frames themselves still go through the frame
//! service (zero-copy, other readers see them); only the go-ahead travels here.
//!
//! Used by `bench` (and `run --every-frame` on a recording), never for a live camera: a camera
//! does not wait, so the daemon's default stays latest-frame-wins.
//!
//! The capture side prepares the next frame (renders, decodes or copies it into its loaned
//! sample) while the worker is busy, then waits; when the worker asks, the frame is stamped and
//! sent at once. So the hand-off measures the wake-up, not a queue, and the source's work
//! overlaps the model's instead of competing with it flat out.

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};

#[derive(Debug, Default)]
struct Counts {
    /// Frames the worker has asked for, in total (asking again before taking one is a no-op).
    wanted: u64,
    /// Frames the worker has received.
    taken: u64,
    /// Frames the capture loop has sent.
    released: u64,
    /// The worker is gone: the capture loop must not wait any more.
    closed: bool,
}

#[derive(Debug, Default)]
struct Shared {
    counts: Mutex<Counts>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Counts> {
        // The counts stay consistent whatever panicked while holding the lock.
        self.counts.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// A new lock-step pair: the half for the capture loop and the half for the worker.
pub fn lock_step() -> (CaptureGate, WorkerGate) {
    let shared = Arc::new(Shared::default());
    (
        CaptureGate {
            shared: Arc::clone(&shared),
        },
        WorkerGate { shared },
    )
}

/// The capture loop's half: waits for the worker's go-ahead before each frame is sent.
#[derive(Debug)]
pub struct CaptureGate {
    shared: Arc<Shared>,
}

impl CaptureGate {
    /// Blocks until the worker wants a frame that has not been sent yet; `false` when the
    /// worker is gone (its gate dropped or closed).
    pub fn wait_until_wanted(&self) -> bool {
        let mut counts = self.shared.lock();
        while !counts.closed && counts.released >= counts.wanted {
            counts = self
                .shared
                .changed
                .wait(counts)
                .unwrap_or_else(PoisonError::into_inner);
        }
        !counts.closed
    }

    /// A frame was sent (after `wait_until_wanted`).
    pub fn released(&self) {
        self.shared.lock().released += 1;
    }

    /// Frames sent under the gate.
    pub fn released_count(&self) -> u64 {
        self.shared.lock().released
    }
}

/// The worker's half: asks for each frame and says when it took one. Dropping it (the worker
/// ends or panics) releases a waiting capture loop.
#[derive(Debug)]
pub struct WorkerGate {
    shared: Arc<Shared>,
}

impl WorkerGate {
    /// The worker is ready for its next frame. Idempotent until a frame is taken, so a receive
    /// that timed out can ask again without a second frame being sent.
    pub fn want_next(&self) {
        let mut counts = self.shared.lock();
        let next = counts.taken + 1;
        if counts.wanted < next {
            counts.wanted = next;
            drop(counts);
            self.shared.changed.notify_all();
        }
    }

    /// The worker received a frame.
    pub fn took(&self) {
        self.shared.lock().taken += 1;
    }

    /// No more frames will be taken: a waiting capture loop returns.
    pub fn close(&self) {
        self.shared.lock().closed = true;
        self.shared.changed.notify_all();
    }
}

impl Drop for WorkerGate {
    fn drop(&mut self) {
        self.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_frame_per_request_and_asking_twice_is_one_request() {
        let (capture, worker) = lock_step();
        worker.want_next();
        worker.want_next();
        assert!(capture.wait_until_wanted());
        capture.released();
        // Not taken yet: asking again wants nothing new.
        worker.want_next();
        {
            let counts = capture.shared.lock();
            assert_eq!((counts.wanted, counts.released), (1, 1));
        }
        worker.took();
        worker.want_next();
        assert!(capture.wait_until_wanted());
        capture.released();
        assert_eq!(capture.released_count(), 2);
    }

    #[test]
    fn a_waiting_capture_loop_is_released_when_the_worker_goes() {
        let (capture, worker) = lock_step();
        let waiter = std::thread::spawn(move || capture.wait_until_wanted());
        drop(worker);
        assert!(!waiter.join().expect("no panic"), "closed, not wanted");
    }

    #[test]
    fn a_request_from_another_thread_wakes_the_capture_loop() {
        let (capture, worker) = lock_step();
        let waiter = std::thread::spawn(move || {
            let wanted = capture.wait_until_wanted();
            capture.released();
            wanted
        });
        worker.want_next();
        assert!(waiter.join().expect("no panic"));
    }
}
