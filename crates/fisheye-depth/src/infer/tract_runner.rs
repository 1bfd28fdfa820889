//! The depth runner on tract (pure Rust): load, check the contract, fix the input shape,
//! optimise and make runnable once; the input tensor is reused between frames.

use std::path::Path;
use std::sync::{Arc, Once};

use tract_onnx::prelude::*;

use super::contract::{self, AcceptedModel, InputChannels};
use super::{DepthRunner, InferError, ModelError};

pub struct TractRunner {
    plan: Arc<TypedRunnableModel>,
    /// The input, shared with tract during a run and written in place between runs.
    input: Arc<Tensor>,
    disparity: Vec<f32>,
    accepted: AcceptedModel,
    model_id: String,
}

static EXECUTOR: Once = Once::new();

/// Sets tract's matrix-product thread pool once per process (it is global in tract).
fn set_threads(threads: usize) {
    EXECUTOR.call_once(|| {
        if threads > 1 {
            tract_linalg::multithread::set_default_executor(
                tract_linalg::multithread::Executor::multithread(threads),
            );
        }
    });
}

impl TractRunner {
    /// Loads `path` for a `width` x `height` network input. `channels` forces the input layout;
    /// `None` takes what the model declares. `threads` sizes tract's matrix-product pool.
    pub fn load(
        path: &Path,
        width: u32,
        height: u32,
        channels: Option<InputChannels>,
        threads: usize,
    ) -> Result<Self, ModelError> {
        let (proto, accepted) = contract::read_checked(path, width, height, channels)?;
        let output_shape = contract::student_output_shape(width, height);
        Self::load_checked(
            path,
            &proto,
            accepted,
            width,
            height,
            &output_shape,
            threads,
        )
    }

    /// Loads a model whose signature the caller has already checked (`accepted`), computing
    /// `output_shape` (`width * height` values) from a `width` x `height` input: the student's
    /// `load` and the teacher's loader (`infer::teacher`) share it.
    pub(crate) fn load_checked(
        path: &Path,
        proto: &tract_onnx::pb::ModelProto,
        accepted: AcceptedModel,
        width: u32,
        height: u32,
        output_shape: &[usize],
        threads: usize,
    ) -> Result<Self, ModelError> {
        set_threads(threads);
        let tract_error = |stage: &'static str| {
            move |error: TractError| ModelError::Runtime {
                path: path.to_owned(),
                backend: "tract",
                stage,
                message: format!("{error:#}"),
            }
        };
        let shape = [
            1,
            accepted.channels.count(),
            height as usize,
            width as usize,
        ];
        let model_dir = path.parent().and_then(Path::to_str);
        let parsed = tract_onnx::onnx()
            .parse(proto, model_dir)
            .map_err(tract_error("parse"))?;
        let typed = parsed
            .model
            .with_input_fact(0, f32::fact(shape).into())
            .map_err(tract_error("fix the input shape"))?
            .into_optimized()
            .map_err(tract_error("optimise"))?;
        let output_fact = typed
            .output_fact(0)
            .map_err(tract_error("read the output"))?;
        let expected_output = output_shape;
        let computed_shape = output_fact.shape.as_concrete().map(<[usize]>::to_vec);
        if output_fact.datum_type != f32::datum_type()
            || computed_shape.as_deref() != Some(expected_output)
        {
            return Err(ModelError::Contract {
                path: path.to_owned(),
                problem: "the graph computes an output that is not the contract's".to_owned(),
                found: format!("{output_fact:?}"),
                expected: format!("float32 {expected_output:?}"),
            });
        }
        let plan = typed.into_runnable().map_err(tract_error("plan"))?;
        let input = Tensor::zero::<f32>(&shape).map_err(tract_error("allocate the input"))?;
        let model_id = model_id(path);
        Ok(Self {
            plan,
            input: Arc::new(input),
            disparity: vec![0.0; width as usize * height as usize],
            accepted,
            model_id,
        })
    }

    pub fn accepted(&self) -> &AcceptedModel {
        &self.accepted
    }
}

/// A short id of the model: its file name.
pub(crate) fn model_id(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

impl DepthRunner for TractRunner {
    fn backend(&self) -> &'static str {
        "tract"
    }

    fn model_id(&self) -> &str {
        &self.model_id
    }

    fn channels(&self) -> InputChannels {
        self.accepted.channels
    }

    fn input_mut(&mut self) -> &mut [f32] {
        let tensor = Arc::get_mut(&mut self.input)
            .expect("tract releases the input tensor when a run returns");
        tensor
            .to_plain_array_view_mut::<f32>()
            .ok()
            .and_then(tract_ndarray::ArrayBase::into_slice)
            .expect("the input tensor is plain, contiguous f32")
    }

    fn run(&mut self) -> Result<&[f32], InferError> {
        let outputs = self
            .plan
            .run(tvec![Arc::clone(&self.input).into_tvalue()])
            .map_err(|error| InferError::Runtime {
                backend: "tract",
                message: format!("{error:#}"),
            })?;
        let output = outputs
            .first()
            .and_then(|o| o.to_plain_array_view::<f32>().ok())
            .and_then(|view| view.to_slice())
            .ok_or_else(|| InferError::Runtime {
                backend: "tract",
                message: "the model returned no f32 output".to_owned(),
            })?;
        if output.len() != self.disparity.len() {
            return Err(InferError::TensorSize {
                what: "network output",
                expected: self.disparity.len(),
                found: output.len(),
            });
        }
        self.disparity.copy_from_slice(output);
        Ok(&self.disparity)
    }

    fn last_output(&self) -> &[f32] {
        &self.disparity
    }
}
