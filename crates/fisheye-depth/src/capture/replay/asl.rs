//! ASL / `EuRoC` / TUM VI camera folders: `DIR/mav0/camN/data.csv` naming `data/*.png`.

use std::path::{Path, PathBuf};

use super::csv::parse_data_csv;
use super::image_file::{ImageEntry, ImageSequence};
use super::{not_found_or_io, report_skipped, ReplayError, ReplayOptions};
use crate::calibration::{Rig, RigCamera};
use crate::capture::{FrameSource, Next, SourceError};

/// A `data.csv` longer than this is refused (a million frames take about 50 MB).
const MAX_CSV_BYTES: u64 = 256 << 20;

/// Replays one camera of an ASL folder.
#[derive(Debug)]
pub struct AslSource {
    sequence: ImageSequence,
    camera_folder: PathBuf,
    calibration: Option<Rig>,
    camera_index: usize,
}

impl AslSource {
    /// Opens `camN` of the folder `path`, which may be the dataset folder (holding `mav0/`),
    /// `mav0/` itself, or the `camN/` folder.
    pub fn open(path: &Path, options: &ReplayOptions) -> Result<Self, ReplayError> {
        if !path.is_dir() {
            return Err(match std::fs::metadata(path) {
                Err(source) => not_found_or_io(path, source),
                Ok(_) => ReplayError::Empty {
                    path: path.to_owned(),
                    expected: "a folder with mav0/camN/data.csv",
                },
            });
        }
        let camera_name = format!("cam{}", options.camera_index);
        let camera_folder = [
            path.join("mav0").join(&camera_name),
            path.join(&camera_name),
            path.to_owned(),
        ]
        .into_iter()
        .find(|folder| folder.join("data.csv").is_file())
        .ok_or_else(|| ReplayError::NotFound {
            path: path.join("mav0").join(&camera_name).join("data.csv"),
        })?;
        let csv_path = camera_folder.join("data.csv");
        let csv_bytes = crate::files::read_regular(&csv_path, MAX_CSV_BYTES)
            .map_err(|source| ReplayError::io(&csv_path, source))?;
        let rows = parse_data_csv(&csv_bytes).map_err(|error| ReplayError::CsvRow {
            path: csv_path.clone(),
            line: error.line,
            expected: error.expected,
            found: error.found,
        })?;
        let data_folder = camera_folder.join("data");
        let mut entries = Vec::with_capacity(rows.len());
        for row in rows {
            let image_path = data_folder.join(&row.file_name);
            if !image_path.is_file() {
                let error = ReplayError::MissingImage {
                    csv_path: csv_path.clone(),
                    line: row.line,
                    image_path,
                };
                if options.skip_bad_frames {
                    report_skipped(&error, &options.counters);
                    continue;
                }
                return Err(error);
            }
            entries.push(ImageEntry {
                timestamp_ns: row.timestamp_ns,
                path: image_path,
            });
        }
        if entries.is_empty() {
            return Err(ReplayError::Empty {
                path: csv_path,
                expected: "rows `timestamp_ns,filename` naming images in data/",
            });
        }
        let calibration = if options.load_calibration {
            load_calibration(path, &camera_folder)?
        } else {
            None
        };
        let calibration_size = calibration
            .as_ref()
            .and_then(|rig| pick_camera(rig, options.camera_index, &camera_name))
            .map(|camera| (camera.model.width(), camera.model.height()));
        let sequence = ImageSequence::new(
            &csv_path,
            entries,
            options.frame_size.or(calibration_size),
            options,
        )?;
        Ok(Self {
            sequence,
            camera_folder,
            calibration,
            camera_index: options.camera_index,
        })
    }

    /// The calibration found beside the recording (`camN/sensor.yaml`, or a Kalibr camchain in
    /// the dataset folder), if any.
    #[must_use]
    pub fn calibration(&self) -> Option<&Rig> {
        self.calibration.as_ref()
    }

    /// The replayed camera within [`Self::calibration`].
    #[must_use]
    pub fn calibrated_camera(&self) -> Option<&RigCamera> {
        let name = format!("cam{}", self.camera_index);
        self.calibration
            .as_ref()
            .and_then(|rig| pick_camera(rig, self.camera_index, &name))
    }

    /// The `camN` folder being replayed.
    #[must_use]
    pub fn camera_folder(&self) -> &Path {
        &self.camera_folder
    }

    /// Frames listed by `data.csv` (after dropping missing files under `skip_bad_frames`).
    #[must_use]
    pub fn frame_count(&self) -> usize {
        self.sequence.len()
    }
}

/// `sensor.yaml` describes one camera; a camchain names them `cam0`, `cam1`, ...
fn pick_camera<'a>(rig: &'a Rig, camera_index: usize, camera_name: &str) -> Option<&'a RigCamera> {
    if rig.cameras.len() == 1 {
        return rig.cameras.first();
    }
    rig.cameras
        .iter()
        .find(|camera| camera.name == camera_name)
        .or_else(|| rig.cameras.get(camera_index))
}

fn load_calibration(dataset: &Path, camera_folder: &Path) -> Result<Option<Rig>, ReplayError> {
    let sensor_yaml = camera_folder.join("sensor.yaml");
    let candidate = if sensor_yaml.is_file() {
        Some(sensor_yaml)
    } else {
        find_camchain(dataset)
    };
    let Some(path) = candidate else {
        return Ok(None);
    };
    crate::calibration::load(&path)
        .map(Some)
        .map_err(|source| ReplayError::Calibration {
            path,
            source: Box::new(source),
        })
}

/// A `*camchain*.yaml` in the dataset folder (Kalibr's output name), first by name.
fn find_camchain(dataset: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dataset)
        .ok()?
        .filter_map(Result::ok)
        .map(|entry| entry.path())
        .filter(|path| {
            let name = path
                .file_name()
                .and_then(|name| name.to_str())
                .unwrap_or_default();
            let yaml = path
                .extension()
                .and_then(|extension| extension.to_str())
                .is_some_and(|extension| {
                    extension.eq_ignore_ascii_case("yaml") || extension.eq_ignore_ascii_case("yml")
                });
            name.contains("camchain") && yaml
        })
        .collect();
    found.sort();
    found.into_iter().next()
}

impl FrameSource for AslSource {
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
