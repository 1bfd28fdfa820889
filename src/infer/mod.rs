//! The depth runner: the student's contract, pre-processing (frame to network input), the runtime
//! behind the `DepthRunner` trait (tract here; ONNX Runtime as an option) and post-processing
//! (disparity to depth at sensor resolution). Only this module names tract or ort.

pub mod contract;
mod counted_runner;
#[cfg(feature = "ort")]
mod ort_runner;
mod postprocess;
mod preprocess;
mod resample;
mod tract_runner;

use std::path::PathBuf;
use std::time::{Duration, Instant};

pub use contract::{AcceptedModel, InputChannels, ModelSignature, TensorSignature};
pub use counted_runner::{AllocationCountedRunner, RuntimeAllocations};
pub use fisheye_depth_wire::DepthKind;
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

/// How the sensor frame is fitted to the network input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FrameFit {
    /// Resize the whole frame (the paper: 640x400 to 640x384).
    #[default]
    Resize,
    /// Take the centre crop of the network's size.
    Crop,
}

/// The runtime that runs the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Backend {
    #[default]
    Tract,
    Ort,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Self::Tract => "tract",
            Self::Ort => "ort",
        }
    }
}

/// How much ONNX Runtime rewrites the graph at load (its GraphOptimizationLevel).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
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
    pub path: PathBuf,
    pub backend: Backend,
    pub network_width: u32,
    pub network_height: u32,
    /// `None`: take the layout the model declares.
    pub channels: Option<InputChannels>,
    pub fit: FrameFit,
    pub min_depth_m: f32,
    pub max_depth_m: f32,
    pub depth_kind: DepthKind,
    /// Threads of the runtime (tract's matrix products; ONNX Runtime's intra-op pool).
    pub threads: usize,
    pub ort: OrtSettings,
}

/// Why a model cannot be used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    #[error(
        "{path}: model file not found (run ./scripts/setup.sh to generate the default student)"
    )]
    Missing { path: PathBuf },
    #[error("{path}: not a readable ONNX model: {message}")]
    Corrupt { path: PathBuf, message: String },
    #[error("{path}: does not fit the student's contract: {problem}. Found {found}; expected {expected}")]
    Contract {
        path: PathBuf,
        problem: String,
        found: String,
        expected: String,
    },
    #[error("{path}: {backend} cannot {stage} the model: {message}")]
    Runtime {
        path: PathBuf,
        backend: &'static str,
        stage: &'static str,
        message: String,
    },
    #[error("the {network_width}x{network_height} network input does not fit the camera: {error}")]
    NetworkCamera {
        network_width: u32,
        network_height: u32,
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
        "backend `{backend}` is not built into this binary (rebuild with `--features {backend}`)"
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

/// Frame in, depth out: pre-processing, the runner and post-processing of one camera.
/// Loads the model of `settings` on its backend.
pub fn load_runner(settings: &ModelSettings) -> Result<Box<dyn DepthRunner>, ModelError> {
    match settings.backend {
        Backend::Tract => Ok(Box::new(TractRunner::load(
            &settings.path,
            settings.network_width,
            settings.network_height,
            settings.channels,
            settings.threads,
        )?)),
        #[cfg(feature = "ort")]
        Backend::Ort => Ok(Box::new(OrtRunner::load(
            &settings.path,
            settings.network_width,
            settings.network_height,
            settings.channels,
            settings.threads,
            &settings.ort,
        )?)),
        #[cfg(not(feature = "ort"))]
        Backend::Ort => Err(ModelError::BackendMissing { backend: "ort" }),
    }
}

pub struct DepthEstimator {
    preprocessor: Preprocessor,
    runner: Box<dyn DepthRunner>,
    postprocessor: Postprocessor,
    settings: ModelSettings,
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
        let preprocessor = Preprocessor::new(
            camera,
            settings.network_width,
            settings.network_height,
            settings.fit,
            runner.channels(),
        )?;
        let postprocessor = Postprocessor::new(
            rays,
            settings.network_width,
            settings.network_height,
            settings.fit,
            DepthBounds::from_range(settings.min_depth_m, settings.max_depth_m),
        )?;
        Ok(Self {
            preprocessor,
            runner,
            postprocessor,
            settings: settings.clone(),
        })
    }

    pub fn settings(&self) -> &ModelSettings {
        &self.settings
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
