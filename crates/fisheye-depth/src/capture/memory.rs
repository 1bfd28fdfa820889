//! A source that keeps the first frames of another in memory and then plays them in a loop, so
//! that rendering or decoding is paid once, not per frame: `bench` fills it before timing
//! starts (it measures the pipeline, not the renderer), and the daemon's synthetic camera fills
//! it on its first pass (rendering a 640x400 frame costs ~40 ms, more than a 30 fps camera's
//! period, and would take the cores the model needs).
//!
//! Sequence numbers and timestamps keep increasing across loops, so consumers and `realtime`
//! pacing see one continuous stream. All memory is reserved at construction; a frame in steady
//! state is one copy of its pixels.

use super::pacing::FALLBACK_PERIOD_NS;
use super::{FrameMeta, FrameSource, Next, SourceError};

/// The first `capacity` frames of `inner` (fewer if it ends first), then the same in a loop.
pub struct MemoryLoop {
    /// The source still being stored; `None` once the store is complete.
    inner: Option<Box<dyn FrameSource>>,
    width: u32,
    height: u32,
    frame_bytes: usize,
    capacity: usize,
    pixels: Vec<u8>,
    metas: Vec<FrameMeta>,
    /// The stored frame played next (once the store is complete).
    next: usize,
    /// Completed loops over the stored frames.
    loops: u64,
}

impl MemoryLoop {
    /// Reserves memory for `capacity` frames (at least one) of `inner`.
    pub fn new(inner: Box<dyn FrameSource>, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        let (width, height) = (inner.width(), inner.height());
        let frame_bytes = width as usize * height as usize;
        Self {
            inner: Some(inner),
            width,
            height,
            frame_bytes,
            capacity,
            pixels: vec![0; frame_bytes * capacity],
            metas: Vec::with_capacity(capacity),
            next: 0,
            loops: 0,
        }
    }

    /// Frames stored so far.
    pub fn stored(&self) -> usize {
        self.metas.len()
    }

    /// Reads the rest of the frames to store now (before timing starts, say); returns how many
    /// are stored. Playback then starts at the first frame.
    pub fn fill(&mut self) -> Result<usize, SourceError> {
        while self.inner.is_some() {
            self.store_next()?;
        }
        self.next = 0;
        self.loops = 0;
        Ok(self.stored())
    }

    /// Stores the next frame of the inner source; `None` when the store is complete.
    fn store_next(&mut self) -> Result<Option<FrameMeta>, SourceError> {
        let Some(inner) = self.inner.as_mut() else {
            return Ok(None);
        };
        let index = self.metas.len();
        let slot = &mut self.pixels[index * self.frame_bytes..(index + 1) * self.frame_bytes];
        match inner.next_frame(slot)? {
            Next::Frame(meta) => {
                self.metas.push(meta);
                if self.metas.len() == self.capacity {
                    self.inner = None;
                }
                Ok(Some(meta))
            }
            Next::EndOfStream => {
                self.inner = None;
                Ok(None)
            }
        }
    }

    /// How far the sequence numbers and timestamps of one loop move on.
    fn loop_span(&self) -> (u64, u64) {
        let (Some(first), Some(last)) = (self.metas.first(), self.metas.last()) else {
            return (0, 0);
        };
        let frames = self.metas.len() as u64;
        let duration_ns = last.timestamp_ns.saturating_sub(first.timestamp_ns);
        let period_ns = if frames > 1 && duration_ns > 0 {
            duration_ns / (frames - 1)
        } else {
            FALLBACK_PERIOD_NS
        };
        (
            last.sequence.saturating_sub(first.sequence) + 1,
            duration_ns + period_ns,
        )
    }
}

impl FrameSource for MemoryLoop {
    fn width(&self) -> u32 {
        self.width
    }

    fn height(&self) -> u32 {
        self.height
    }

    fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
        if pixels.len() != self.frame_bytes {
            return Err(SourceError::BufferSize {
                expected: self.frame_bytes,
                found: pixels.len(),
                width: self.width,
                height: self.height,
            });
        }
        // First pass: frames come from the inner source as they are stored.
        if self.inner.is_some() {
            if let Some(meta) = self.store_next()? {
                let index = self.metas.len() - 1;
                pixels.copy_from_slice(
                    &self.pixels[index * self.frame_bytes..(index + 1) * self.frame_bytes],
                );
                // Played from memory from the next loop on.
                self.next = (index + 1) % self.capacity;
                self.loops = u64::from(self.inner.is_none());
                return Ok(Next::Frame(meta));
            }
            self.next = 0;
            self.loops = 1;
        }
        if self.metas.is_empty() {
            return Ok(Next::EndOfStream);
        }
        let index = self.next;
        pixels.copy_from_slice(
            &self.pixels[index * self.frame_bytes..(index + 1) * self.frame_bytes],
        );
        let (sequence_span, duration_ns) = self.loop_span();
        let stored = self.metas[index];
        let meta = FrameMeta {
            sequence: stored
                .sequence
                .saturating_add(self.loops.saturating_mul(sequence_span)),
            timestamp_ns: stored
                .timestamp_ns
                .saturating_add(self.loops.saturating_mul(duration_ns)),
            ..stored
        };
        self.next += 1;
        if self.next == self.metas.len() {
            self.next = 0;
            self.loops += 1;
        }
        Ok(Next::Frame(meta))
    }

    /// Plays from the first stored frame again (a store still being filled starts over).
    fn rewind(&mut self) -> Result<(), SourceError> {
        if let Some(inner) = self.inner.as_mut() {
            inner.rewind()?;
            self.metas.clear();
        }
        self.next = 0;
        self.loops = 0;
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// `count` 2x1 frames whose pixels are their index, stamped 10 ms apart; counts reads.
    struct Counting {
        count: u64,
        next: u64,
        reads: std::sync::Arc<std::sync::atomic::AtomicU64>,
    }

    impl FrameSource for Counting {
        fn width(&self) -> u32 {
            2
        }
        fn height(&self) -> u32 {
            1
        }
        fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
            if self.next == self.count {
                return Ok(Next::EndOfStream);
            }
            self.reads
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            pixels.fill(self.next as u8);
            let meta = FrameMeta {
                sequence: self.next,
                timestamp_ns: 5 + self.next * 10_000_000,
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

    fn source(
        count: u64,
    ) -> (
        Box<dyn FrameSource>,
        std::sync::Arc<std::sync::atomic::AtomicU64>,
    ) {
        let reads = std::sync::Arc::default();
        let source = Counting {
            count,
            next: 0,
            reads: std::sync::Arc::clone(&reads),
        };
        (Box::new(source), reads)
    }

    fn play(source: &mut MemoryLoop, frames: usize) -> Vec<(u8, u64, u64)> {
        let mut pixels = [0_u8; 2];
        (0..frames)
            .map(|_| match source.next_frame(&mut pixels).unwrap() {
                Next::Frame(meta) => (pixels[0], meta.sequence, meta.timestamp_ns),
                Next::EndOfStream => panic!("a memory loop with frames never ends"),
            })
            .collect()
    }

    #[test]
    fn stores_on_the_first_pass_then_loops_with_time_going_on() {
        let (inner, reads) = source(100);
        let mut looped = MemoryLoop::new(inner, 3);
        let frames = play(&mut looped, 7);
        assert_eq!(reads.load(std::sync::atomic::Ordering::Relaxed), 3);
        let pixels: Vec<u8> = frames.iter().map(|f| f.0).collect();
        assert_eq!(pixels, [0, 1, 2, 0, 1, 2, 0]);
        let sequences: Vec<u64> = frames.iter().map(|f| f.1).collect();
        assert_eq!(sequences, [0, 1, 2, 3, 4, 5, 6]);
        for pair in frames.windows(2) {
            assert_eq!(pair[1].2 - pair[0].2, 10_000_000);
        }
    }

    #[test]
    fn fill_reads_everything_first_and_a_short_source_loops_what_it_has() {
        let (inner, reads) = source(2);
        let mut looped = MemoryLoop::new(inner, 5);
        assert_eq!(looped.fill().unwrap(), 2);
        assert_eq!(reads.load(std::sync::atomic::Ordering::Relaxed), 2);
        let frames = play(&mut looped, 5);
        let pixels: Vec<u8> = frames.iter().map(|f| f.0).collect();
        assert_eq!(pixels, [0, 1, 0, 1, 0]);
        assert_eq!(frames[4].1, 4);
        assert_eq!(reads.load(std::sync::atomic::Ordering::Relaxed), 2);
    }

    #[test]
    fn an_empty_source_ends_and_a_wrong_buffer_is_refused() {
        let (inner, _) = source(0);
        let mut looped = MemoryLoop::new(inner, 4);
        let mut pixels = [0_u8; 2];
        assert_eq!(looped.next_frame(&mut pixels).unwrap(), Next::EndOfStream);
        let (inner, _) = source(3);
        let mut looped = MemoryLoop::new(inner, 4);
        assert!(matches!(
            looped.next_frame(&mut [0_u8; 3]),
            Err(SourceError::BufferSize { found: 3, .. })
        ));
    }

    #[test]
    fn rewind_plays_from_the_first_frame() {
        let (inner, _) = source(10);
        let mut looped = MemoryLoop::new(inner, 2);
        looped.fill().unwrap();
        play(&mut looped, 3);
        looped.rewind().unwrap();
        assert_eq!(play(&mut looped, 1)[0], (0, 0, 5));
    }
}
