//! The depth runner on ONNX Runtime (the `ort` feature). The library is loaded at run time
//! (`load-dynamic`) from a path this module checks first, because ort panics when it has none;
//! the ort environment is built once per process. The input and output tensors are allocated
//! once and bound to the session: a frame is written into the bound input in place and the
//! disparity is read from the bound output, so nothing frame-sized is allocated per frame.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};

use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{IoBinding, Session};
use ort::value::Tensor;

use super::contract::{self, AcceptedModel, InputChannels};
use super::library::{self, WheelLibrary};
use super::tract_runner::model_id;
use super::{DepthRunner, InferError, ModelError, OrtOptimization, OrtSettings};

/// ort's own variable for the library path.
const LIBRARY_ENV: &str = "ORT_DYLIB_PATH";
/// The library inside the onnxruntime wheel, which ships only the versioned file name.
const WHEEL: WheelLibrary = WheelLibrary {
    folder: "onnxruntime/capi",
    prefix: "libonnxruntime.so.",
};

pub struct OrtRunner {
    session: Session,
    /// Binds `input` and `output` to the session once; every run reuses them.
    binding: IoBinding,
    input: Tensor<f32>,
    output: Tensor<f32>,
    accepted: AcceptedModel,
    model_id: String,
    library: PathBuf,
}

/// The process's ONNX Runtime: ort allows one library and one environment per process.
struct Runtime {
    library: PathBuf,
    environment: Environment,
}

static RUNTIME: Mutex<Option<Runtime>> = Mutex::new(None);

/// Where the ONNX Runtime library is: `configured` (the config's `model.ort-library`), else
/// `ORT_DYLIB_PATH`, else the onnxruntime wheel of the project's venv
/// (`$FISHEYE_DEPTH_CACHE` or `$HOME/.cache/fisheye-depth`). A path that is named but missing is
/// an error rather than a reason to pick another library.
pub fn resolve_ort_library(configured: Option<&Path>) -> Result<PathBuf, ModelError> {
    library::resolve(configured, LIBRARY_ENV, WHEEL)
        .map_err(|tried| ModelError::OrtLibraryMissing { tried })
}

/// The process's environment, loading `library` on first use.
fn environment(library: &Path) -> Result<(Environment, PathBuf), ModelError> {
    let unusable = |message: String| ModelError::OrtLibrary {
        path: library.to_owned(),
        message,
    };
    // ort resolves relative paths against the executable's folder; ours are the user's.
    let library = std::fs::canonicalize(library).map_err(|error| unusable(error.to_string()))?;
    let mut runtime = RUNTIME.lock().unwrap_or_else(PoisonError::into_inner);
    if let Some(loaded) = runtime.as_ref() {
        if loaded.library != library {
            return Err(unusable(format!(
                "this process already runs ONNX Runtime from {} (one library per process)",
                loaded.library.display()
            )));
        }
        return Ok((loaded.environment.clone(), library));
    }
    let environment = ort::init_from(&library)
        .map_err(|error| unusable(error.to_string()))?
        .with_name("fisheye-depth")
        .with_telemetry(false)
        .build()
        .map_err(|error| unusable(error.to_string()))?;
    tracing::info!(library = %library.display(), "ONNX Runtime loaded");
    *runtime = Some(Runtime {
        library: library.clone(),
        environment: environment.clone(),
    });
    Ok((environment, library))
}

fn level(optimization: OrtOptimization) -> GraphOptimizationLevel {
    match optimization {
        OrtOptimization::Disable => GraphOptimizationLevel::Disable,
        OrtOptimization::Basic => GraphOptimizationLevel::Level1,
        OrtOptimization::Extended => GraphOptimizationLevel::Level2,
        OrtOptimization::All => GraphOptimizationLevel::All,
    }
}

impl OrtRunner {
    /// Loads `path` for a `width` x `height` network input, with the same contract checks as
    /// `TractRunner::load`. `channels` forces the input layout; `None` takes what the model
    /// declares. `threads` sizes ONNX Runtime's intra-op pool. One frame of zeros is run at load,
    /// so a graph that does not compute the contract's output is refused here, not per frame.
    pub fn load(
        path: &Path,
        width: u32,
        height: u32,
        channels: Option<InputChannels>,
        threads: usize,
        settings: &OrtSettings,
    ) -> Result<Self, ModelError> {
        let (_, accepted) = contract::read_checked(path, width, height, channels)?;
        let output_shape = contract::student_output_shape(width, height);
        Self::load_checked(
            path,
            accepted,
            width,
            height,
            &output_shape,
            threads,
            settings,
        )
    }

    /// Loads a model whose signature the caller has already checked (`accepted`), binding an
    /// output of `output_shape` (`width * height` values): the student's `load` and the
    /// teacher's loader (`infer::teacher`) share it.
    pub(crate) fn load_checked(
        path: &Path,
        accepted: AcceptedModel,
        width: u32,
        height: u32,
        output_shape: &[usize],
        threads: usize,
        settings: &OrtSettings,
    ) -> Result<Self, ModelError> {
        let library = resolve_ort_library(settings.library.as_deref())?;
        let (environment, library) = environment(&library)?;
        let failed = |stage: &'static str| {
            move |error: String| ModelError::Runtime {
                path: path.to_owned(),
                backend: "ort",
                stage,
                message: error,
            }
        };
        let configure = failed("configure a session for");
        let mut builder = Session::builder(&environment)
            .map_err(|e| configure(e.to_string()))?
            .with_optimization_level(level(settings.optimization))
            .map_err(|e| configure(e.to_string()))?
            .with_intra_threads(threads)
            .map_err(|e| configure(e.to_string()))?
            .with_inter_threads(1)
            .map_err(|e| configure(e.to_string()))?;
        if let Some(saved) = &settings.save_optimized {
            builder = builder
                .with_optimized_model_path(saved)
                .map_err(|e| configure(e.to_string()))?;
        }
        let session = builder
            .commit_from_file(path)
            .map_err(|e| failed("load")(e.to_string()))?;

        let (width, height) = (width as usize, height as usize);
        let input_shape = [1, accepted.channels.count(), height, width];
        let allocate = failed("allocate the tensors of");
        let input = Tensor::from_array((
            input_shape,
            vec![0.0_f32; input_shape.iter().product()].into_boxed_slice(),
        ))
        .map_err(|e| allocate(e.to_string()))?;
        let mut output = Tensor::<f32>::new(session.allocator(), output_shape.to_vec())
            .map_err(|e| allocate(e.to_string()))?;
        output
            .try_extract_tensor_mut::<f32>()
            .map_err(|e| allocate(e.to_string()))?
            .1
            .fill(0.0);
        let bind = failed("bind the tensors of");
        let mut binding = session.create_binding().map_err(|e| bind(e.to_string()))?;
        binding
            .bind_input(accepted.input_name.as_str(), &input)
            .map_err(|e| bind(e.to_string()))?;
        binding
            .bind_output(accepted.output_name.as_str(), &mut output)
            .map_err(|e| bind(e.to_string()))?;
        let mut runner = Self {
            session,
            binding,
            input,
            output,
            accepted,
            model_id: model_id(path),
            library,
        };
        runner
            .run()
            .map_err(|error| failed("run")(error.to_string()))?;
        runner.output_mut().fill(0.0);
        Ok(runner)
    }

    pub fn accepted(&self) -> &AcceptedModel {
        &self.accepted
    }

    /// The ONNX Runtime library this process loaded.
    pub fn library(&self) -> &Path {
        &self.library
    }

    fn output_mut(&mut self) -> &mut [f32] {
        self.output.extract_tensor_mut().1
    }
}

impl DepthRunner for OrtRunner {
    fn backend(&self) -> &'static str {
        "ort"
    }

    fn model_id(&self) -> &str {
        &self.model_id
    }

    fn channels(&self) -> InputChannels {
        self.accepted.channels
    }

    fn input_mut(&mut self) -> &mut [f32] {
        // On the CPU, ONNX Runtime reads a bound input in place: writing here is the next frame.
        self.input.extract_tensor_mut().1
    }

    fn run(&mut self) -> Result<&[f32], InferError> {
        self.session
            .run_binding(&self.binding)
            .map_err(|error| InferError::Runtime {
                backend: "ort",
                message: error.to_string(),
            })?;
        // The bound output was written in place.
        Ok(self.last_output())
    }

    fn last_output(&self) -> &[f32] {
        self.output.extract_tensor().1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_library_names_the_wheel_and_the_setup_script() {
        let dir = tempfile::tempdir().expect("tempdir");
        let tried = library::find(None, None, Some(dir.path()), WHEEL).expect_err("no venv");
        let message = ModelError::OrtLibraryMissing { tried }.to_string();
        assert!(
            message.contains("onnxruntime/capi/libonnxruntime.so.*")
                && message.contains("./scripts/setup.sh"),
            "{message}"
        );
    }
}
