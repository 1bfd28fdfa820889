//! A plain folder of images (PNG / PGM / JPEG), replayed in file-name order at a fixed rate.

use std::path::Path;

use super::image_file::{ImageEntry, ImageSequence};
use super::{not_found_or_io, ReplayError, ReplayOptions};
use crate::capture::{FrameSource, Next, SourceError};

/// File extensions read as images (lower case).
const IMAGE_EXTENSIONS: [&str; 7] = ["png", "pgm", "ppm", "pnm", "jpg", "jpeg", "pbm"];

pub(crate) fn is_image_file_name(path: &Path) -> bool {
    path.extension()
        .and_then(|extension| extension.to_str())
        .is_some_and(|extension| {
            IMAGE_EXTENSIONS.contains(&extension.to_ascii_lowercase().as_str())
        })
}

/// Replays the images of one folder; frame `i` is stamped `i / rate_hz` seconds.
#[derive(Debug)]
pub struct ImageFolderSource {
    sequence: ImageSequence,
}

impl ImageFolderSource {
    pub fn open(path: &Path, options: &ReplayOptions) -> Result<Self, ReplayError> {
        let period_ns = options.frame_period_ns(path)?;
        let listing = std::fs::read_dir(path).map_err(|source| not_found_or_io(path, source))?;
        let mut paths = Vec::new();
        for entry in listing {
            let entry = entry.map_err(|source| ReplayError::io(path, source))?;
            let entry_path = entry.path();
            if entry_path.is_file() && is_image_file_name(&entry_path) {
                paths.push(entry_path);
            }
        }
        if paths.is_empty() {
            return Err(ReplayError::Empty {
                path: path.to_owned(),
                expected: "PNG, PGM or JPEG images",
            });
        }
        paths.sort();
        let entries = paths
            .into_iter()
            .enumerate()
            .map(|(index, image_path)| ImageEntry {
                timestamp_ns: (index as u64).saturating_mul(period_ns),
                path: image_path,
            })
            .collect();
        Ok(Self {
            sequence: ImageSequence::new(path, entries, options.frame_size, options)?,
        })
    }

    #[must_use]
    pub fn frame_count(&self) -> usize {
        self.sequence.len()
    }
}

impl FrameSource for ImageFolderSource {
    fn width(&self) -> u32 {
        self.sequence.width()
    }

    fn height(&self) -> u32 {
        self.sequence.height()
    }

    fn next_frame(&mut self, pixels: &mut [u8]) -> Result<Next, SourceError> {
        self.sequence.next_frame(pixels)
    }

    fn rewind(&mut self) -> Result<(), SourceError> {
        self.sequence.rewind();
        Ok(())
    }
}
