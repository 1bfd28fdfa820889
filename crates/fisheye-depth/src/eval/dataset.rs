//! The files the evaluation reads: predictions in the layout `infer` writes
//! (`OUT/depth/<timestamp_ns>.npy`) and ground truth in the ASL layout `synth` writes
//! (`DIR/mav0/<camera>/{depth,labels}/<timestamp_ns>.*`, `sensor.yaml`, `DIR/dataset.toml`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::EvalError;
use crate::calibration;
use crate::camera::RayTable;
use crate::synth::Condition;

/// The folder of a prediction run that holds the depth maps: `DIR/depth` when it exists (the
/// layout of `infer --save depth`), else `DIR` itself.
pub fn prediction_depth_folder(dir: &Path) -> PathBuf {
    let depth = dir.join("depth");
    if depth.is_dir() {
        depth
    } else {
        dir.to_owned()
    }
}

/// The `<timestamp_ns>.npy` files of a folder, by timestamp. Other extensions are ignored; a
/// `.npy` whose name is not a timestamp is an error.
pub fn list_depth_maps(dir: &Path) -> Result<BTreeMap<u64, PathBuf>, EvalError> {
    let io = |source| EvalError::Io {
        path: dir.to_owned(),
        source,
    };
    let mut maps = BTreeMap::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        if path.extension().is_none_or(|extension| extension != "npy") {
            continue;
        }
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let Ok(timestamp_ns) = stem.parse::<u64>() else {
            return Err(EvalError::BadFileName {
                path,
                expected: "<timestamp_ns>.npy",
            });
        };
        maps.insert(timestamp_ns, path);
    }
    Ok(maps)
}

/// One camera of a ground-truth dataset.
#[derive(Debug)]
pub struct GroundTruthCamera {
    /// `DIR/mav0/<camera>`.
    pub dir: PathBuf,
    /// The dataset's condition from `DIR/dataset.toml`, when it names one.
    pub condition: Option<Condition>,
    /// Rays of the camera of `sensor.yaml`.
    pub rays: RayTable,
    /// Depth maps by timestamp.
    pub depth_maps: BTreeMap<u64, PathBuf>,
}

impl GroundTruthCamera {
    /// Opens `root/mav0/<camera>`: its calibration, its depth folder and the dataset's condition.
    pub fn open(root: &Path, camera: &str) -> Result<Self, EvalError> {
        let dir = root.join("mav0").join(camera);
        let depth_dir = dir.join("depth");
        if !depth_dir.is_dir() {
            return Err(EvalError::MissingFolder {
                path: depth_dir,
                expected: "the ground-truth depth maps (mav0/<camera>/depth/<timestamp_ns>.npy, as `synth` writes them)",
            });
        }
        let rig = calibration::load(&dir.join("sensor.yaml"))
            .map_err(|error| EvalError::Calibration(Box::new(error)))?;
        let Some(camera_model) = rig.cameras.first() else {
            return Err(EvalError::MissingFolder {
                path: dir.join("sensor.yaml"),
                expected: "a camera calibration",
            });
        };
        let rays = RayTable::new(&camera_model.model);
        Ok(Self {
            condition: read_condition(&root.join("dataset.toml"))?,
            depth_maps: list_depth_maps(&depth_dir)?,
            dir,
            rays,
        })
    }

    /// `labels/<timestamp_ns>.png`.
    pub fn labels_path(&self, timestamp_ns: u64) -> PathBuf {
        self.dir.join("labels").join(format!("{timestamp_ns}.png"))
    }
}

/// The `condition` of a `dataset.toml`; `None` when the file does not exist or has no
/// `condition`.
pub fn read_condition(path: &Path) -> Result<Option<Condition>, EvalError> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(EvalError::Io {
                path: path.to_owned(),
                source,
            })
        }
    };
    let table: toml::Table = text
        .parse()
        .map_err(|error: toml::de::Error| EvalError::Field {
            path: path.to_owned(),
            field: "(file)",
            expected: "TOML",
            found: error.message().to_owned(),
        })?;
    let Some(value) = table.get("condition") else {
        return Ok(None);
    };
    let name = value.as_str().unwrap_or("");
    Condition::from_name(name)
        .map(Some)
        .ok_or_else(|| EvalError::Field {
            path: path.to_owned(),
            field: "condition",
            expected: "normal, low-light, over-exposed or textureless",
            found: value.to_string(),
        })
}

/// Decodes an image file: a regular file of at most [`crate::files::MAX_IMAGE_FILE_BYTES`] (never a FIFO or a
/// device), decoded within the `image` crate's default memory limits. The error is the reason.
pub fn open_image(path: &Path) -> Result<image::DynamicImage, String> {
    let bytes = crate::files::read_regular(path, crate::files::MAX_IMAGE_FILE_BYTES)
        .map_err(|error| crate::errors::chain(&error).to_string())?;
    image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|error| crate::errors::chain(&error).to_string())?
        .decode()
        .map_err(|error| crate::errors::chain(&error).to_string())
}

/// Reads a surface-label PNG (16-bit gray as `synth` writes it; 8-bit gray is widened) and
/// checks that its size is `reference`'s (the depth map it labels).
pub fn read_labels(
    path: &Path,
    width: usize,
    height: usize,
    reference: &Path,
) -> Result<Vec<u16>, EvalError> {
    let image = open_image(path).map_err(|found| EvalError::Labels {
        path: path.to_owned(),
        expected: "a 16-bit gray PNG",
        found,
    })?;
    let (found, labels) = match image {
        image::DynamicImage::ImageLuma16(buffer) => (
            (buffer.height() as usize, buffer.width() as usize),
            buffer.into_raw(),
        ),
        // Widened value by value: the label numbers, not the brightness, must survive.
        image::DynamicImage::ImageLuma8(buffer) => (
            (buffer.height() as usize, buffer.width() as usize),
            buffer.into_raw().into_iter().map(u16::from).collect(),
        ),
        other => {
            return Err(EvalError::Labels {
                path: path.to_owned(),
                expected: "a 16-bit gray PNG",
                found: format!("{:?}", other.color()),
            })
        }
    };
    if found != (height, width) {
        return Err(EvalError::SizeMismatch {
            path: path.to_owned(),
            expected: (height, width),
            found,
            reference: reference.to_owned(),
        });
    }
    Ok(labels)
}
