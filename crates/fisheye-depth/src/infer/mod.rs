//! The depth runner: the student's contract, pre-processing (frame to network input), the runtime
//! behind the `DepthRunner` trait (tract, built in; ONNX Runtime and OpenVINO, default features
//! that load their libraries at run time) and post-processing (disparity to depth at sensor
//! resolution). Only this module names tract, ort or OpenVINO.

pub mod contract;
mod counted_runner;
pub mod int8_source;
#[cfg(any(feature = "ort", feature = "openvino"))]
pub mod lens;
mod library;
#[cfg(feature = "openvino")]
mod openvino_runner;
#[cfg(feature = "ort")]
mod ort_runner;
mod postprocess;
mod preprocess;
mod resample;
pub mod teacher;
mod teacher_resample;
mod tract_runner;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

pub use contract::{AcceptedModel, InputChannels, ModelSignature, TensorSignature};
pub use counted_runner::{AllocationCountedRunner, RuntimeAllocations};
pub use fisheye_depth_wire::DepthKind;
#[cfg(feature = "openvino")]
pub use openvino_runner::{resolve_openvino_library, OpenvinoRunner};
#[cfg(feature = "ort")]
pub use ort_runner::{resolve_ort_library, OrtRunner};
pub use postprocess::{PostprocessStats, Postprocessor};
pub use preprocess::Preprocessor;
pub use tract_runner::TractRunner;

use crate::camera::{CameraError, KannalaBrandt, RayTable};

/// A depth network runtime. The pipeline writes the network input into `input_mut`, calls `run`
/// and reads the raw sigmoid disparity (network resolution, row-major) it returns.
pub trait DepthRunner: Send {
    /// The runtime's name (`tract`, `ort`).
    fn backend(&self) -> &'static str;
    /// An id of the model (its file name), carried in published headers.
    fn model_id(&self) -> &str;
    /// The input layout the model takes.
    fn channels(&self) -> InputChannels;
    /// The input tensor, NCHW f32, to be filled before `run`.
    fn input_mut(&mut self) -> &mut [f32];
    /// Runs the model on the current input; returns the disparity, `network_width *
    /// network_height` values.
    fn run(&mut self) -> Result<&[f32], InferError>;
    /// The disparity of the last `run` (zeros before the first).
    fn last_output(&self) -> &[f32];
}

/// How the sensor frame is fitted to the network input: `model.fit` in the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrameFit {
    /// Resize the whole frame (the paper: 640x400 to 640x384).
    #[default]
    Resize,
    /// Take the centre crop of the network's size.
    Crop,
}

/// The runtime that runs the model: `model.backend` in the config, `--backend` on the command
/// line (one definition for both).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The fastest runtime this binary and machine have, in the order of `Backend::AUTO_ORDER`
    /// (OpenVINO, ONNX Runtime, tract); runtimes whose library is missing are skipped.
    #[default]
    Auto,
    /// tract: pure Rust, always built in, the slowest.
    Tract,
    /// ONNX Runtime (feature `ort`), from the onnxruntime wheel of the venv.
    Ort,
    /// OpenVINO (feature `openvino`), from the openvino wheel of the venv.
    Openvino,
}

impl Backend {
    /// What `auto` tries, fastest first. Measured on the 2-core Xeon (AVX-512, no VNNI) with the
    /// 640x384 student, median ms per frame: OpenVINO 319 fp32 / 179 int8, ONNX Runtime 310-338
    /// fp32 / 326 int8, tract ~590 (docs/PERFORMANCE.md; `bench --backend B` checks it on
    /// another machine). OpenVINO leads because it is as fast at fp32 and the only one whose
    /// int8 kernels pay off without VNNI, and it wins at 320x192 (92 against 114 ms).
    pub const AUTO_ORDER: [Backend; 3] = [Backend::Openvino, Backend::Ort, Backend::Tract];

    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Tract => "tract",
            Self::Ort => "ort",
            Self::Openvino => "openvino",
        }
    }

    /// Whether this binary has the runtime (tract and `auto` always).
    pub fn is_built_in(self) -> bool {
        match self {
            Self::Auto | Self::Tract => true,
            Self::Ort => cfg!(feature = "ort"),
            Self::Openvino => cfg!(feature = "openvino"),
        }
    }
}

/// Which weights run: the fp32 student, or its static int8 (QDQ) quantization made by
/// models/quantize.py.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Precision {
    /// The model file as configured.
    #[default]
    Fp32,
    /// The quantized file: `model.int8-path`, else `<model stem>.int8.onnx` beside the model.
    Int8,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Self::Fp32 => "fp32",
            Self::Int8 => "int8",
        }
    }
}

/// How much ONNX Runtime rewrites the graph at load (its GraphOptimizationLevel):
/// `model.ort-optimization` in the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OrtOptimization {
    Disable,
    Basic,
    Extended,
    #[default]
    All,
}

/// The ONNX Runtime backend's settings (used only with `Backend::Ort`).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct OrtSettings {
    /// The `libonnxruntime` shared library; `None`: `ORT_DYLIB_PATH`, then the project's venv.
    pub library: Option<PathBuf>,
    pub optimization: OrtOptimization,
    /// Where ONNX Runtime writes the optimised graph at load (for inspection), if anywhere.
    pub save_optimized: Option<PathBuf>,
}

/// The OpenVINO backend's settings (used only with `Backend::Openvino` and `auto`).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct OpenvinoSettings {
    /// The `libopenvino_c` shared library; `None`: `OPENVINO_LIB_PATH`, then the project's venv.
    pub library: Option<PathBuf>,
}

/// D = 1 / (scale * s + offset), bounding depth to [min, max] for s in [0, 1]
/// (Monodepth2's `disp_to_depth`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthBounds {
    pub scale: f32,
    pub offset: f32,
}

impl DepthBounds {
    pub fn from_range(min_depth_m: f32, max_depth_m: f32) -> Self {
        let offset = 1.0 / max_depth_m;
        Self {
            scale: 1.0 / min_depth_m - offset,
            offset,
        }
    }
}

/// Everything the runner needs from the config, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSettings {
    /// The fp32 model (the int8 file is found from it, see `runtime_path`).
    pub path: PathBuf,
    pub backend: Backend,
    pub precision: Precision,
    /// The int8 model for `Precision::Int8`; `None`: `<stem>.int8.onnx` beside `path`.
    pub int8_path: Option<PathBuf>,
    pub network_width: u32,
    pub network_height: u32,
    /// The size came from the model file (the config left `input-width`/`input-height` unset):
    /// [`ModelSettings::set_model`] takes a new model's size too.
    pub input_size_from_model: bool,
    /// `None`: take the layout the model declares.
    pub channels: Option<InputChannels>,
    pub fit: FrameFit,
    pub min_depth_m: f32,
    pub max_depth_m: f32,
    pub depth_kind: DepthKind,
    /// Resample a camera whose lens differs from the student's training camera into it
    /// (`lens`); on by default.
    pub lens_resampling: bool,
    /// Threads of the runtime (tract's matrix products; ONNX Runtime's intra-op pool).
    pub threads: usize,
    pub ort: OrtSettings,
    pub openvino: OpenvinoSettings,
}

impl ModelSettings {
    /// The int8 file this config names: `int8_path`, else `<stem>.int8.onnx` beside `path`.
    pub fn int8_file(&self) -> PathBuf {
        self.int8_path
            .clone()
            .unwrap_or_else(|| int8_beside(&self.path))
    }

    /// The file the runtime loads: `path` at fp32, the int8 file at int8 (which must exist:
    /// it is derived by models/quantize.py, not shipped).
    pub fn runtime_path(&self) -> Result<PathBuf, ModelError> {
        match self.precision {
            Precision::Fp32 => Ok(self.path.clone()),
            Precision::Int8 => {
                let int8 = self.int8_file();
                if int8.is_file() {
                    int8_source::check(&int8, &self.path)?;
                    Ok(int8)
                } else {
                    Err(ModelError::Int8Missing {
                        path: int8,
                        model: self.path.clone(),
                    })
                }
            }
        }
    }
}

/// `<stem>.int8.onnx` in the folder of `model`.
pub fn int8_beside(model: &Path) -> PathBuf {
    let stem = model
        .file_stem()
        .map_or_else(|| "model".into(), |s| s.to_string_lossy().into_owned());
    model.with_file_name(format!("{stem}.int8.onnx"))
}

/// The input size (width, height) a model file declares, or the paper's 640x384 when the file
/// cannot be read (the runner then reports why) or leaves a dimension symbolic.
pub fn input_size_of(path: &Path) -> (u32, u32) {
    contract::ModelSignature::read(path)
        .ok()
        .and_then(|signature| signature.declared_input_size())
        .unwrap_or((DEFAULT_INPUT_WIDTH, DEFAULT_INPUT_HEIGHT))
}

/// The paper's network input (640x400 frames resized to 640x384).
pub const DEFAULT_INPUT_WIDTH: u32 = 640;
pub const DEFAULT_INPUT_HEIGHT: u32 = 384;

impl ModelSettings {
    /// Runs another model file: its declared input size too, unless the config fixed the size.
    pub fn set_model(&mut self, path: &Path) {
        path.clone_into(&mut self.path);
        if self.input_size_from_model {
            (self.network_width, self.network_height) = input_size_of(path);
        }
    }
}

/// Why a model cannot be used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    #[error(
        "{path}: model file not found (run ./scripts/setup.sh to generate the default student)"
    )]
    Missing { path: PathBuf },
    #[error("{path}: cannot read the model file")]
    Unreadable {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a readable ONNX model: {message}")]
    Corrupt { path: PathBuf, message: String },
    #[error("{path}: does not fit the student's contract: {problem}. Found {found}; expected {expected}")]
    Contract {
        path: PathBuf,
        problem: String,
        found: String,
        expected: String,
    },
    #[error(
        "{path}: teacher model not found (download or export a MiDaS / DPT ONNX: \
         training/README.md, \"Train on your own glasses\")"
    )]
    TeacherMissing { path: PathBuf },
    #[error(
        "{path}: does not fit the teacher's contract (training/README.md, \"The teacher\"): \
         {problem}. Found {found}; expected {expected}"
    )]
    TeacherContract {
        path: PathBuf,
        problem: String,
        found: String,
        expected: &'static str,
    },
    #[error("{path}: {backend} cannot {stage} the model: {message}")]
    Runtime {
        path: PathBuf,
        backend: &'static str,
        stage: &'static str,
        message: String,
    },
    #[error("the {network_width}x{network_height} network input does not fit the camera")]
    NetworkCamera {
        network_width: u32,
        network_height: u32,
        #[source]
        error: CameraError,
    },
    #[error(
        "a {network_width}x{network_height} crop does not fit the {sensor_width}x{sensor_height} sensor"
    )]
    CropTooLarge {
        sensor_width: u32,
        sensor_height: u32,
        network_width: u32,
        network_height: u32,
    },
    #[error(
        "backend `{backend}` is not built into this binary (it was built without the default \
         feature `{backend}`: rebuild with default features)"
    )]
    BackendMissing { backend: &'static str },
    #[error(
        "no ONNX Runtime library at {}: install it with ./scripts/setup.sh (the onnxruntime wheel \
         of the project's venv), or name one with `model.ort-library` or ORT_DYLIB_PATH",
        join_paths(.tried)
    )]
    OrtLibraryMissing {
        /// Every path (or venv pattern) looked at, in order.
        tried: Vec<PathBuf>,
    },
    #[error("{path}: cannot use this ONNX Runtime library: {message}")]
    OrtLibrary { path: PathBuf, message: String },
    #[error(
        "no OpenVINO library at {}: install it with ./scripts/setup.sh (the openvino wheel of \
         the project's venv), or name one with `model.openvino-library` or OPENVINO_LIB_PATH",
        join_paths(.tried)
    )]
    OpenvinoLibraryMissing {
        /// Every path (or venv pattern) looked at, in order.
        tried: Vec<PathBuf>,
    },
    #[error("{path}: cannot use this OpenVINO library: {message}")]
    OpenvinoLibrary { path: PathBuf, message: String },
    #[error(
        "{path}: no int8 model for {model} (model.precision = \"int8\"); ./scripts/setup.sh makes \
         the shipped students' ones, else `python models/quantize.py --model {model} --out {path} \
         --frames models/calibration/*` (models/README.md, \"int8\"), or name one with \
         `model.int8-path`"
    )]
    Int8Missing {
        /// The int8 file looked for.
        path: PathBuf,
        /// The fp32 model it is derived from.
        model: PathBuf,
    },
    #[error(
        "{path}: a stale int8 model: it was quantized from a model with sha256 {recorded}, but          {model} has sha256 {found}; make it again with ./scripts/setup.sh (or `python          models/quantize.py --model {model} --out {path} --frames models/calibration/*`)"
    )]
    Int8Stale {
        path: PathBuf,
        model: PathBuf,
        /// The `source_sha256` the int8 file records.
        recorded: String,
        /// The fp32 model's sha256.
        found: String,
    },
    #[error("backend `auto` found no runtime that loads the model: {}", join_reasons(.tried))]
    NoBackend {
        /// Each runtime tried, fastest first, with why it was skipped.
        tried: Vec<(Backend, ModelError)>,
    },
}

fn join_reasons(tried: &[(Backend, ModelError)]) -> String {
    tried
        .iter()
        .map(|(backend, error)| format!("{}: {}", backend.name(), crate::errors::chain(error)))
        .collect::<Vec<_>>()
        .join("; ")
}

impl ModelError {
    /// Whether the error is about the model file itself (missing, unreadable, off the contract),
    /// so that every runtime would refuse it: `auto` stops there instead of trying the next.
    pub fn is_about_the_model(&self) -> bool {
        matches!(
            self,
            Self::Missing { .. }
                | Self::Unreadable { .. }
                | Self::Corrupt { .. }
                | Self::Contract { .. }
                | Self::TeacherContract { .. }
                | Self::TeacherMissing { .. }
                | Self::Int8Missing { .. }
        )
    }
}

fn join_paths(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Why one frame could not be processed; the next frame may still work.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InferError {
    #[error("frame holds {found} bytes, expected {expected} ({width}x{height} 8-bit)")]
    FrameSize {
        expected: usize,
        found: usize,
        width: u32,
        height: u32,
    },
    #[error("{what} holds {found} values, expected {expected}")]
    TensorSize {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("{backend} failed to run the model: {message}")]
    Runtime {
        backend: &'static str,
        message: String,
    },
}

/// Time spent in each stage of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimings {
    pub preprocess: Duration,
    pub inference: Duration,
    pub postprocess: Duration,
}

/// Loads the model of `settings` on its backend; `auto` takes the first of
/// `Backend::AUTO_ORDER` that loads and logs which one and why.
pub fn load_runner(settings: &ModelSettings) -> Result<Box<dyn DepthRunner>, ModelError> {
    let path = settings.runtime_path()?;
    load_auto(
        settings.backend,
        &path,
        settings.precision.name(),
        |backend| load_on(backend, &path, settings),
    )
}

/// `load` on `backend`, or for `auto` on the first of `Backend::AUTO_ORDER` that loads, logging
/// which one and why the others were skipped; an error about the model itself stops at once.
pub(crate) fn load_auto(
    backend: Backend,
    path: &Path,
    precision: &str,
    mut load: impl FnMut(Backend) -> Result<Box<dyn DepthRunner>, ModelError>,
) -> Result<Box<dyn DepthRunner>, ModelError> {
    if backend != Backend::Auto {
        return load(backend);
    }
    let mut skipped = Vec::new();
    for backend in Backend::AUTO_ORDER {
        match load(backend) {
            Ok(runner) => {
                let reasons = join_reasons(&skipped);
                tracing::info!(
                    backend = backend.name(),
                    precision,
                    model = %path.display(),
                    order = "openvino > ort > tract",
                    skipped = %if reasons.is_empty() { "none" } else { reasons.as_str() },
                    "backend auto: {} is the fastest runtime available here",
                    backend.name()
                );
                return Ok(runner);
            }
            Err(error) if error.is_about_the_model() => return Err(error),
            Err(error) => skipped.push((backend, error)),
        }
    }
    Err(ModelError::NoBackend { tried: skipped })
}

/// Loads `path` on one concrete backend.
fn load_on(
    backend: Backend,
    path: &Path,
    settings: &ModelSettings,
) -> Result<Box<dyn DepthRunner>, ModelError> {
    let (width, height) = (settings.network_width, settings.network_height);
    match backend {
        Backend::Tract => Ok(Box::new(TractRunner::load(
            path,
            width,
            height,
            settings.channels,
            settings.threads,
        )?)),
        #[cfg(feature = "ort")]
        Backend::Ort => Ok(Box::new(OrtRunner::load(
            path,
            width,
            height,
            settings.channels,
            settings.threads,
            &settings.ort,
        )?)),
        #[cfg(feature = "openvino")]
        Backend::Openvino => Ok(Box::new(OpenvinoRunner::load(
            path,
            width,
            height,
            settings.channels,
            settings.threads,
            &settings.openvino,
        )?)),
        #[allow(unreachable_patterns)] // Only where a runtime's feature is off.
        Backend::Ort | Backend::Openvino => Err(ModelError::BackendMissing {
            backend: backend.name(),
        }),
        Backend::Auto => unreachable!("auto is resolved by load_runner"),
    }
}

/// Frame in, depth out: pre-processing, the runner and post-processing of one camera.
pub struct DepthEstimator {
    preprocessor: Preprocessor,
    runner: Box<dyn DepthRunner>,
    postprocessor: Postprocessor,
    settings: ModelSettings,
    lens: lens::LensChoice,
}

impl DepthEstimator {
    /// Loads the model of `settings` for `camera` (sensor resolution).
    pub fn new(
        camera: &KannalaBrandt,
        rays: &RayTable,
        settings: &ModelSettings,
    ) -> Result<Self, ModelError> {
        Self::with_runner(camera, rays, settings, load_runner(settings)?)
    }

    /// Wraps an already loaded runner.
    pub fn with_runner(
        camera: &KannalaBrandt,
        rays: &RayTable,
        settings: &ModelSettings,
        runner: Box<dyn DepthRunner>,
    ) -> Result<Self, ModelError> {
        let (training, lens) = lens::choose_lens(camera, settings)?;
        let bounds = DepthBounds::from_range(settings.min_depth_m, settings.max_depth_m);
        let (width, height) = (settings.network_width, settings.network_height);
        let (preprocessor, postprocessor) = if let Some(training) = training {
            let preprocessor = Preprocessor::resampled(
                camera,
                &training,
                width,
                height,
                settings.fit,
                runner.channels(),
            )?;
            let postprocessor =
                Postprocessor::resampled(rays, preprocessor.network_camera(), bounds);
            (preprocessor, postprocessor)
        } else {
            (
                Preprocessor::new(camera, width, height, settings.fit, runner.channels())?,
                Postprocessor::new(rays, width, height, settings.fit, bounds)?,
            )
        };
        Ok(Self {
            preprocessor,
            runner,
            postprocessor,
            settings: settings.clone(),
            lens,
        })
    }

    pub fn settings(&self) -> &ModelSettings {
        &self.settings
    }

    /// Whether frames run through the camera's own lens or the student's, and why.
    pub fn lens(&self) -> lens::LensChoice {
        self.lens
    }

    pub fn runner(&self) -> &dyn DepthRunner {
        self.runner.as_ref()
    }

    /// The runner itself, e.g. to time it bare on the input of the last frame (`bench
    /// --reference`).
    pub fn runner_mut(&mut self) -> &mut dyn DepthRunner {
        self.runner.as_mut()
    }

    /// The camera as the network sees it (resized or cropped intrinsics).
    pub fn network_camera(&self) -> &KannalaBrandt {
        self.preprocessor.network_camera()
    }

    /// Estimates depth for one frame (sensor size, u8) into `depth` (sensor size, f32).
    pub fn estimate(
        &mut self,
        frame: &[u8],
        depth: &mut [f32],
    ) -> Result<(StageTimings, PostprocessStats), InferError> {
        let started = Instant::now();
        self.preprocessor.run(frame, self.runner.input_mut())?;
        let preprocessed = Instant::now();
        let disparity = self.runner.run()?;
        let inferred = Instant::now();
        let stats = self.postprocessor.run(disparity, depth)?;
        let finished = Instant::now();
        Ok((
            StageTimings {
                preprocess: preprocessed - started,
                inference: inferred - preprocessed,
                postprocess: finished - inferred,
            },
            stats,
        ))
    }

    /// The network input of the last frame (NCHW f32).
    pub fn last_input(&mut self) -> &[f32] {
        self.runner.input_mut()
    }

    /// The raw network output (sigmoid disparity) of the last frame.
    pub fn last_output(&self) -> &[f32] {
        self.runner.last_output()
    }
}
