//! A runner wrapper that counts the allocations made inside the runtime's `run`, so that the
//! allocations of the rest of the per-frame path can be told apart (tract allocates its
//! intermediate tensors on every run; that is the runtime's business, not the pipeline's).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use super::{DepthRunner, InferError, InputChannels};
use crate::allocations::{thread_counts, AllocationCounts};

/// Allocations counted inside `run`, shared with whoever reads them.
#[derive(Debug, Default)]
pub struct RuntimeAllocations {
    allocations: AtomicU64,
    large_allocations: AtomicU64,
}

impl RuntimeAllocations {
    pub fn counts(&self) -> AllocationCounts {
        AllocationCounts {
            allocations: self.allocations.load(Ordering::Relaxed),
            large_allocations: self.large_allocations.load(Ordering::Relaxed),
            bytes: 0,
        }
    }
}

/// Wraps a runner; every `run` adds its thread's allocations to the shared counts.
pub struct AllocationCountedRunner {
    inner: Box<dyn DepthRunner>,
    counts: Arc<RuntimeAllocations>,
}

impl AllocationCountedRunner {
    pub fn new(inner: Box<dyn DepthRunner>) -> (Self, Arc<RuntimeAllocations>) {
        let counts = Arc::new(RuntimeAllocations::default());
        (
            Self {
                inner,
                counts: Arc::clone(&counts),
            },
            counts,
        )
    }
}

impl DepthRunner for AllocationCountedRunner {
    fn backend(&self) -> &'static str {
        self.inner.backend()
    }

    fn model_id(&self) -> &str {
        self.inner.model_id()
    }

    fn channels(&self) -> InputChannels {
        self.inner.channels()
    }

    fn input_mut(&mut self) -> &mut [f32] {
        self.inner.input_mut()
    }

    fn run(&mut self) -> Result<&[f32], InferError> {
        let before = thread_counts();
        let result = self.inner.run();
        let spent = thread_counts().since(before);
        self.counts
            .allocations
            .fetch_add(spent.allocations, Ordering::Relaxed);
        self.counts
            .large_allocations
            .fetch_add(spent.large_allocations, Ordering::Relaxed);
        result
    }

    fn last_output(&self) -> &[f32] {
        self.inner.last_output()
    }
}
