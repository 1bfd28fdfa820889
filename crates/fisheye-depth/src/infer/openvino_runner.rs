//! The depth runner on OpenVINO (the `openvino` feature). The C library (`libopenvino_c.so.*` of
//! the PyPI wheel) is loaded at run time from a path this module resolves and checks first: the
//! bindings' own finder looks only for the unversioned name, which the wheel does not ship, and
//! their calls panic without a library. One library per process. The CPU plugin is set to the
//! LATENCY hint, f32 inference precision, the configured thread count and no pinning of its own
//! before the model is compiled. The input and
//! output tensors are allocated once and set on the infer request: a frame is written into the
//! input in place and the disparity is read from the output in place, so nothing is allocated
//! per frame on our side.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};

use openvino::{
    CompiledModel, Core, DeviceType, ElementType, InferRequest, PartialShape, RwPropertyKey, Shape,
    Tensor,
};

use super::contract::{self, AcceptedModel, InputChannels};
use super::library::{self, WheelLibrary};
use super::tract_runner::model_id;
use super::{DepthRunner, InferError, ModelError, OpenvinoSettings};

/// The environment variable naming the library file (`libopenvino_c.so.*`).
pub const LIBRARY_ENV: &str = "OPENVINO_LIB_PATH";
/// The C API library inside the openvino wheel, which ships only the versioned file name.
const WHEEL: WheelLibrary = WheelLibrary {
    folder: "openvino/libs",
    prefix: "libopenvino_c.so.",
};

/// The library this process loaded (the bindings hold one, process-wide).
static LOADED: Mutex<Option<PathBuf>> = Mutex::new(None);

/// Where the OpenVINO C library is: `configured` (the config's `model.openvino-library`), else
/// `OPENVINO_LIB_PATH`, else the openvino wheel of the project's venv (`$FISHEYE_DEPTH_CACHE` or
/// `$HOME/.cache/fisheye-depth`). A path that is named but missing is an error rather than a
/// reason to pick another library.
pub fn resolve_openvino_library(configured: Option<&Path>) -> Result<PathBuf, ModelError> {
    library::resolve(configured, LIBRARY_ENV, WHEEL)
        .map_err(|tried| ModelError::OpenvinoLibraryMissing { tried })
}

/// Loads `library` into the process unless it is loaded already; returns its canonical path.
fn load_library(library: &Path) -> Result<PathBuf, ModelError> {
    let unusable = |message: String| ModelError::OpenvinoLibrary {
        path: library.to_owned(),
        message,
    };
    let library = std::fs::canonicalize(library).map_err(|error| unusable(error.to_string()))?;
    let mut loaded = LOADED.lock().unwrap_or_else(PoisonError::into_inner);
    if let Some(loaded) = loaded.as_ref() {
        if *loaded != library {
            return Err(unusable(format!(
                "this process already runs OpenVINO from {} (one library per process)",
                loaded.display()
            )));
        }
        return Ok(library);
    }
    openvino_sys::library::load_from(&library).map_err(unusable)?;
    tracing::info!(library = %library.display(), "OpenVINO loaded");
    *loaded = Some(library.clone());
    Ok(library)
}

pub struct OpenvinoRunner {
    // Dropped in this order: the request before the tensors it uses, the compiled model before
    // the core that made it.
    request: InferRequest,
    input: Tensor,
    output: Tensor,
    /// The output's values, checked at load to be `network_width * network_height`.
    output_len: usize,
    _compiled: CompiledModel,
    _core: Core,
    accepted: AcceptedModel,
    model_id: String,
    library: PathBuf,
}

impl OpenvinoRunner {
    /// Loads `path` for a `width` x `height` network input, with the same contract checks as
    /// `TractRunner::load`. `channels` forces the input layout; `None` takes what the model
    /// declares. `threads` is the CPU plugin's INFERENCE_NUM_THREADS. One frame of zeros is run
    /// at load, so a graph that does not compute the contract's output is refused here.
    pub fn load(
        path: &Path,
        width: u32,
        height: u32,
        channels: Option<InputChannels>,
        threads: usize,
        settings: &OpenvinoSettings,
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

    /// Loads a model whose signature the caller has already checked (`accepted`), with an
    /// output of `output_shape` (`width * height` values): the student's `load` and the
    /// teacher's loader (`infer::teacher`) share it.
    pub(crate) fn load_checked(
        path: &Path,
        accepted: AcceptedModel,
        width: u32,
        height: u32,
        output_shape: &[usize],
        threads: usize,
        settings: &OpenvinoSettings,
    ) -> Result<Self, ModelError> {
        let library = load_library(&resolve_openvino_library(settings.library.as_deref())?)?;
        let failed = |stage: &'static str| {
            move |error: openvino::InferenceError| ModelError::Runtime {
                path: path.to_owned(),
                backend: "openvino",
                stage,
                message: error.to_string(),
            }
        };
        let mut core = Core::new().map_err(|error| ModelError::OpenvinoLibrary {
            path: library.clone(),
            message: error.to_string(),
        })?;
        let configure = failed("configure the CPU plugin for");
        let cpu = DeviceType::CPU;
        core.set_property(&cpu, &RwPropertyKey::HintPerformanceMode, "LATENCY")
            .map_err(configure)?;
        // f32 arithmetic: on CPUs with AMX or AVX-512 BF16 the plugin would otherwise run the
        // fp32 model in bf16 (measured 2e-3 relative off ONNX Runtime on the student).
        core.set_property(&cpu, &RwPropertyKey::HintInferencePrecision, "f32")
            .map_err(configure)?;
        core.set_property(
            &cpu,
            &RwPropertyKey::InferenceNumThreads,
            &threads.to_string(),
        )
        .map_err(configure)?;
        // The service shares the cores between its cameras' workers itself
        // (`pipeline::threads_per_worker`). Pinned by the plugin, two one-thread workers of two
        // cameras ran on the same core (23.4 depth maps per second per camera on 2 cores,
        // against 37-47 unpinned); one camera is the same either way.
        core.set_property(&cpu, &RwPropertyKey::HintEnableCpuPinning, "NO")
            .map_err(configure)?;
        let path_text = path.to_str().ok_or_else(|| ModelError::Runtime {
            path: path.to_owned(),
            backend: "openvino",
            stage: "read",
            message: "OpenVINO takes UTF-8 paths only".to_owned(),
        })?;
        let mut model = core
            .read_model_from_file(path_text, "")
            .map_err(failed("read"))?;
        let (width, height) = (width as usize, height as usize);
        let input_shape = [
            1,
            accepted.channels.count() as i64,
            height as i64,
            width as i64,
        ];
        let declared = &accepted.signature.inputs[0].shape;
        if declared.iter().any(Option::is_none) {
            // Symbolic dimensions (batch, size) are fixed here, as tract fixes its input fact.
            let shape = PartialShape::new_static(4, &input_shape).map_err(failed("reshape"))?;
            model
                .reshape_single_input(&shape)
                .map_err(failed("reshape"))?;
        }
        let mut compiled = core.compile_model(&model, cpu).map_err(failed("compile"))?;
        drop(model);
        let mut request = compiled
            .create_infer_request()
            .map_err(failed("create an infer request for"))?;
        let allocate = failed("allocate the tensors of");
        let input = Tensor::new(
            ElementType::F32,
            &Shape::new(&input_shape).map_err(&allocate)?,
        )
        .map_err(&allocate)?;
        let output_shape: Vec<i64> = output_shape.iter().map(|&d| d as i64).collect();
        let output = Tensor::new(
            ElementType::F32,
            &Shape::new(&output_shape).map_err(&allocate)?,
        )
        .map_err(&allocate)?;
        let bind = failed("set the tensors of");
        request.set_input_tensor(&input).map_err(&bind)?;
        request.set_output_tensor(&output).map_err(&bind)?;
        let mut runner = Self {
            request,
            input,
            output,
            output_len: width * height,
            _compiled: compiled,
            _core: core,
            accepted,
            model_id: model_id(path),
            library,
        };
        runner.request.infer().map_err(failed("run"))?;
        let found = runner.output.get_size().map_err(failed("run"))?;
        if found != runner.output_len {
            return Err(ModelError::Contract {
                path: path.to_owned(),
                problem: "the graph computes an output that is not the contract's".to_owned(),
                found: format!("{found} values"),
                expected: format!("float32 {output_shape:?}"),
            });
        }
        runner
            .output
            .get_data_mut::<f32>()
            .map_err(failed("run"))?
            .fill(0.0);
        Ok(runner)
    }

    pub fn accepted(&self) -> &AcceptedModel {
        &self.accepted
    }

    /// The OpenVINO library this process loaded.
    pub fn library(&self) -> &Path {
        &self.library
    }
}

impl DepthRunner for OpenvinoRunner {
    fn backend(&self) -> &'static str {
        "openvino"
    }

    fn model_id(&self) -> &str {
        &self.model_id
    }

    fn channels(&self) -> InputChannels {
        self.accepted.channels
    }

    fn input_mut(&mut self) -> &mut [f32] {
        // The request reads this tensor's memory on the next `infer`.
        self.input
            .get_data_mut::<f32>()
            .expect("the input tensor was created as f32 at load")
    }

    fn run(&mut self) -> Result<&[f32], InferError> {
        self.request.infer().map_err(|error| InferError::Runtime {
            backend: "openvino",
            message: error.to_string(),
        })?;
        Ok(self.last_output())
    }

    fn last_output(&self) -> &[f32] {
        self.output
            .get_data::<f32>()
            .expect("the output tensor was created as f32 at load")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_library_names_the_wheel_the_variable_and_the_setup_script() {
        let dir = tempfile::tempdir().expect("tempdir");
        let tried = library::find(None, None, Some(dir.path()), WHEEL).expect_err("no venv");
        let message = ModelError::OpenvinoLibraryMissing { tried }.to_string();
        assert!(
            message.contains("openvino/libs/libopenvino_c.so.*")
                && message.contains(LIBRARY_ENV)
                && message.contains("model.openvino-library")
                && message.contains("./scripts/setup.sh"),
            "{message}"
        );
    }
}
