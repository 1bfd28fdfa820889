//! The student's contract (models/README.md): what a depth model must declare to be run.
//!
//! ONNX, opset >= 13; one input, float32 [1,3,H,W] (gray replicated) or [1,1,H,W], values in
//! [0,1], any normalisation inside the graph; one output, float32 [1,1,H,W], a sigmoid disparity.

use std::fmt;
use std::path::{Path, PathBuf};

use tract_onnx::pb;

use super::ModelError;

pub const MIN_OPSET: i64 = 13;

/// The largest network input side, in pixels, a model may declare or a config may ask for
/// (`[model]` and `[teacher]` `input-width` / `input-height`): the runtime allocates for the
/// declared size, and fails without an error (an abort) where it cannot.
pub const MAX_INPUT_SIDE: u32 = 8192;

/// One declared input or output of a model, as the file states it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorSignature {
    pub name: String,
    pub dtype: String,
    /// Each dimension: a fixed size, or `None` for a symbolic one (batch, height, ...).
    pub shape: Vec<Option<i64>>,
}

impl fmt::Display for TensorSignature {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let dims: Vec<String> = self
            .shape
            .iter()
            .map(|d| d.map_or_else(|| "?".to_owned(), |v| v.to_string()))
            .collect();
        write!(f, "`{}` {} [{}]", self.name, self.dtype, dims.join(","))
    }
}

/// The graph's signature: its opset and declared inputs and outputs.
#[derive(Clone, Debug)]
pub struct ModelSignature {
    pub opset: Option<i64>,
    /// The model's and graph's doc strings (where an exporter says what the model is).
    pub doc: String,
    pub inputs: Vec<TensorSignature>,
    pub outputs: Vec<TensorSignature>,
    /// The input size (width, height) the weights were trained at, from the model's
    /// `trained_size` metadata (`"320x192"`, written by `fisheye_distill.export`).
    pub trained_size: Option<(u32, u32)>,
    /// The sha256 (hex) of the fp32 file an int8 model was quantized from, from its
    /// `source_sha256` metadata (written by models/quantize.py).
    pub source_sha256: Option<String>,
    /// The camera the student was trained on, as the `training_camera` metadata's JSON text
    /// (`lens::training_camera_of` reads it).
    pub training_camera: Option<String>,
}

/// The metadata key that records the training input size.
pub const TRAINED_SIZE_KEY: &str = "trained_size";
/// The metadata key that records the fp32 model an int8 model was made from.
pub const SOURCE_SHA256_KEY: &str = "source_sha256";

/// `"WxH"` as (width, height); `None` for anything else.
pub fn parse_size(text: &str) -> Option<(u32, u32)> {
    let (w, h) = text.trim().split_once('x')?;
    let (w, h) = (w.parse().ok()?, h.parse().ok()?);
    (w > 0 && h > 0).then_some((w, h))
}

impl ModelSignature {
    pub(crate) fn from_proto(proto: &pb::ModelProto) -> Self {
        let opset = proto
            .opset_import
            .iter()
            .filter(|o| o.domain.is_empty() || o.domain == "ai.onnx")
            .map(|o| o.version)
            .max();
        let (inputs, outputs) = proto.graph.as_ref().map_or_else(Default::default, |graph| {
            // Old exporters list initializers among the inputs: those are weights, not inputs.
            let is_weight = |name: &str| graph.initializer.iter().any(|t| t.name == name);
            let inputs = graph
                .input
                .iter()
                .filter(|v| !is_weight(&v.name))
                .map(signature_of)
                .collect();
            let outputs = graph.output.iter().map(signature_of).collect();
            (inputs, outputs)
        });
        let graph_doc = proto.graph.as_ref().map_or("", |g| g.doc_string.as_str());
        let trained_size = proto
            .metadata_props
            .iter()
            .find(|entry| entry.key == TRAINED_SIZE_KEY)
            .and_then(|entry| parse_size(&entry.value));
        let source_sha256 = proto
            .metadata_props
            .iter()
            .find(|entry| entry.key == SOURCE_SHA256_KEY)
            .map(|entry| entry.value.trim().to_ascii_lowercase());
        let training_camera = proto
            .metadata_props
            .iter()
            .find(|entry| entry.key == super::lens::TRAINING_CAMERA_KEY)
            .map(|entry| entry.value.clone());
        Self {
            trained_size,
            source_sha256,
            training_camera,
            opset,
            doc: format!("{} {graph_doc}", proto.doc_string)
                .trim()
                .to_owned(),
            inputs,
            outputs,
        }
    }

    /// Reads the signature of a model file.
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        Ok(Self::from_proto(&read_proto(path)?))
    }

    /// The fixed (width, height) of the first input's NCHW shape; `None` if symbolic.
    pub fn declared_input_size(&self) -> Option<(u32, u32)> {
        let input = self.inputs.first()?;
        let [_, _, Some(height), Some(width)] = input.shape.as_slice() else {
            return None;
        };
        Some((u32::try_from(*width).ok()?, u32::try_from(*height).ok()?))
    }

    /// Whether the model was trained at another input size than `width` x `height`: a CNN's
    /// receptive field does not carry over, so its depth is much worse there. `None` when the
    /// model does not say (or says the same size).
    pub fn trained_elsewhere(&self, width: u32, height: u32) -> Option<(u32, u32)> {
        self.trained_size.filter(|&size| size != (width, height))
    }

    /// Whether the file says its weights are untrained (the generated timing student does).
    pub fn declares_untrained(&self) -> bool {
        self.doc.to_ascii_lowercase().contains("untrained")
    }

    pub(crate) fn describe(&self) -> String {
        let list = |v: &[TensorSignature]| {
            if v.is_empty() {
                "none".to_owned()
            } else {
                v.iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        };
        format!(
            "inputs {}; outputs {}",
            list(&self.inputs),
            list(&self.outputs)
        )
    }
}

/// How the gray frame is fed to the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputChannels {
    /// [1,3,H,W]: the gray frame replicated to three channels.
    Gray3,
    /// [1,1,H,W].
    Gray1,
}

impl InputChannels {
    pub fn count(self) -> usize {
        match self {
            Self::Gray3 => 3,
            Self::Gray1 => 1,
        }
    }
}

/// What the runner needs to know of an accepted model.
#[derive(Clone, Debug)]
pub struct AcceptedModel {
    pub input_name: String,
    pub output_name: String,
    pub channels: InputChannels,
    pub signature: ModelSignature,
}

/// The one input and the one output of a signature, both float32; `refuse` words what is
/// wrong as the caller's contract error (the student's and the teacher's contracts share this).
pub(crate) fn single_float_io<'a>(
    signature: &'a ModelSignature,
    refuse: &impl Fn(String) -> ModelError,
) -> Result<(&'a TensorSignature, &'a TensorSignature), ModelError> {
    let [input] = signature.inputs.as_slice() else {
        return Err(refuse(format!(
            "{} inputs, expected exactly one",
            signature.inputs.len()
        )));
    };
    let [output] = signature.outputs.as_slice() else {
        return Err(refuse(format!(
            "{} outputs, expected exactly one",
            signature.outputs.len()
        )));
    };
    for tensor in [input, output] {
        if tensor.dtype != "float32" {
            return Err(refuse(format!(
                "`{}` is {}, expected float32",
                tensor.name, tensor.dtype
            )));
        }
    }
    Ok((input, output))
}

/// Checks a signature against the contract for a network input of `width` x `height`.
/// `channels` forces the layout; `None` takes what the model declares.
pub fn check(
    path: &Path,
    signature: &ModelSignature,
    width: u32,
    height: u32,
    channels: Option<InputChannels>,
) -> Result<AcceptedModel, ModelError> {
    let refuse = |problem: String| {
        ModelError::Contract {
        path: path.to_owned(),
        problem,
        found: signature.describe(),
        expected: format!(
            "opset >= {MIN_OPSET}; one input float [1,3,{height},{width}] or [1,1,{height},{width}]; \
             one output float [1,1,{height},{width}]"
        ),
    }
    };
    match signature.opset {
        Some(v) if v >= MIN_OPSET => {}
        Some(v) => return Err(refuse(format!("opset {v} is older than {MIN_OPSET}"))),
        None => return Err(refuse("the file names no ONNX opset".to_owned())),
    }
    let (input, output) = single_float_io(signature, &refuse)?;
    // Before anything is sized from them: a declared side past the bound is refused, and so is
    // a network size past it (taken from such a declaration by `input_size_of`).
    for tensor in [input, output] {
        for (axis, dim) in tensor.shape.iter().enumerate().skip(2) {
            if dim.is_some_and(|d| d > i64::from(MAX_INPUT_SIDE)) {
                return Err(refuse(format!(
                    "`{}` declares {} {} pixels, more than the {MAX_INPUT_SIDE} a side may have",
                    tensor.name,
                    if axis == 2 {
                        "a height of"
                    } else {
                        "a width of"
                    },
                    dim.unwrap_or_default()
                )));
            }
        }
    }
    if width == 0 || height == 0 || width > MAX_INPUT_SIDE || height > MAX_INPUT_SIDE {
        return Err(refuse(format!(
            "a network input of {width}x{height} pixels, expected 1..={MAX_INPUT_SIDE} a side"
        )));
    }
    for tensor in [input, output] {
        if tensor.shape.len() != 4 {
            return Err(refuse(format!(
                "`{}` has rank {}, expected 4 (NCHW)",
                tensor.name,
                tensor.shape.len()
            )));
        }
    }
    // Symbolic dimensions are fixed by the runner; fixed ones must agree.
    let fits = |dim: Option<i64>, want: i64| dim.is_none_or(|d| d == want);
    let spatial_fits = |t: &TensorSignature| {
        fits(t.shape[0], 1)
            && fits(t.shape[2], i64::from(height))
            && fits(t.shape[3], i64::from(width))
    };
    let declared = match input.shape[1] {
        Some(3) => Some(InputChannels::Gray3),
        Some(1) => Some(InputChannels::Gray1),
        None => None,
        Some(other) => {
            return Err(refuse(format!(
                "input `{}` has {other} channels, expected 3 or 1",
                input.name
            )))
        }
    };
    let channels = match (channels, declared) {
        (Some(wanted), Some(declared)) if wanted != declared => {
            return Err(refuse(format!(
                "input `{}` has {} channel(s) but the config asks for {}",
                input.name,
                declared.count(),
                wanted.count()
            )))
        }
        (Some(wanted), _) => wanted,
        (None, Some(declared)) => declared,
        (None, None) => InputChannels::Gray3,
    };
    if !spatial_fits(input) {
        return Err(refuse(format!(
            "input `{}` does not take [1,C,{height},{width}]",
            input.name
        )));
    }
    if !spatial_fits(output) || !fits(output.shape[1], 1) {
        return Err(refuse(format!(
            "output `{}` is not [1,1,{height},{width}]",
            output.name
        )));
    }
    Ok(AcceptedModel {
        input_name: input.name.clone(),
        output_name: output.name.clone(),
        channels,
        signature: signature.clone(),
    })
}

fn signature_of(value: &pb::ValueInfoProto) -> TensorSignature {
    use pb::tensor_shape_proto::dimension::Value;
    use pb::type_proto::Value as TypeValue;
    let tensor = value.r#type.as_ref().and_then(|t| match &t.value {
        Some(TypeValue::TensorType(tensor)) => Some(tensor),
        _ => None,
    });
    let dtype = tensor.map_or_else(|| "unknown".to_owned(), |t| dtype_name(t.elem_type));
    let shape = tensor
        .and_then(|t| t.shape.as_ref())
        .map(|s| {
            s.dim
                .iter()
                .map(|d| match d.value {
                    Some(Value::DimValue(v)) if v > 0 => Some(v),
                    _ => None,
                })
                .collect()
        })
        .unwrap_or_default();
    TensorSignature {
        name: value.name.clone(),
        dtype,
        shape,
    }
}

fn dtype_name(elem_type: i32) -> String {
    // ONNX TensorProto.DataType numbering.
    match elem_type {
        1 => "float32",
        2 => "uint8",
        3 => "int8",
        4 => "uint16",
        5 => "int16",
        6 => "int32",
        7 => "int64",
        9 => "bool",
        10 => "float16",
        11 => "float64",
        16 => "bfloat16",
        _ => return format!("dtype#{elem_type}"),
    }
    .to_owned()
}

/// Reads `path` and checks it against the student's contract for a `width` x `height` input:
/// the protobuf (tract builds from it) and what was accepted. Every runtime's `load` starts here.
pub(crate) fn read_checked(
    path: &Path,
    width: u32,
    height: u32,
    channels: Option<InputChannels>,
) -> Result<(pb::ModelProto, AcceptedModel), ModelError> {
    let proto = read_proto(path)?;
    let accepted = check(
        path,
        &ModelSignature::from_proto(&proto),
        width,
        height,
        channels,
    )?;
    Ok((proto, accepted))
}

/// The student's output shape, [1,1,H,W].
pub(crate) fn student_output_shape(width: u32, height: u32) -> [usize; 4] {
    [1, 1, height as usize, width as usize]
}

/// Reads just the ONNX protobuf of a model file, with errors that name the file.
pub fn read_proto(path: &Path) -> Result<pb::ModelProto, ModelError> {
    use tract_onnx::prelude::Framework;
    // A FIFO or a device is refused here: tract would block on it or map it.
    match crate::files::check_regular(path) {
        Ok(()) => {}
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => {
            return Err(ModelError::Missing {
                path: path.to_owned(),
            })
        }
        Err(source) => {
            return Err(ModelError::Unreadable {
                path: path.to_owned(),
                source,
            })
        }
    }
    tract_onnx::onnx()
        .proto_model_for_path(path)
        .map_err(|error| ModelError::Corrupt {
            path: PathBuf::from(path),
            message: format!("{error:#}"),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn proto_with_metadata(entries: &[(&str, &str)]) -> pb::ModelProto {
        pb::ModelProto {
            metadata_props: entries
                .iter()
                .map(|(key, value)| pb::StringStringEntryProto {
                    key: (*key).to_owned(),
                    value: (*value).to_owned(),
                })
                .collect(),
            ..Default::default()
        }
    }

    fn signature(height: i64, width: i64) -> ModelSignature {
        let tensor = |name: &str, channels| TensorSignature {
            name: name.to_owned(),
            dtype: "float32".to_owned(),
            shape: vec![Some(1), Some(channels), Some(height), Some(width)],
        };
        ModelSignature {
            opset: Some(13),
            doc: String::new(),
            inputs: vec![tensor("image", 3)],
            outputs: vec![tensor("disparity", 1)],
            trained_size: None,
            training_camera: None,
            source_sha256: None,
        }
    }

    #[test]
    fn a_declared_input_past_the_bound_is_refused_before_anything_is_sized() {
        let path = Path::new("huge.onnx");
        let huge = signature(200_000, 200_000);
        // The size the daemon would take from the file is the declared one.
        assert_eq!(huge.declared_input_size(), Some((200_000, 200_000)));
        let error = check(path, &huge, 200_000, 200_000, None).expect_err("refused");
        let text = error.to_string();
        for wanted in ["huge.onnx", "`image`", "height of 200000", "8192"] {
            assert!(text.contains(wanted), "{wanted}: {text}");
        }
        let error = check(path, &signature(192, 320), 9000, 192, None).expect_err("refused");
        assert!(error.to_string().contains("9000x192"), "{error}");
        assert!(check(path, &signature(192, 320), 320, 192, None).is_ok());
        let at_bound = signature(8192, 8192);
        assert!(check(path, &at_bound, 8192, 8192, None).is_ok());
    }

    #[test]
    fn sizes_parse_as_width_by_height() {
        assert_eq!(parse_size("320x192"), Some((320, 192)));
        assert_eq!(parse_size(" 640x384 "), Some((640, 384)));
        for bad in ["", "320", "x192", "320x", "0x192", "-3x2", "320X192", "axb"] {
            assert_eq!(parse_size(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn a_model_trained_at_another_size_says_so() {
        let signature =
            ModelSignature::from_proto(&proto_with_metadata(&[(TRAINED_SIZE_KEY, "320x192")]));
        assert_eq!(signature.trained_size, Some((320, 192)));
        assert_eq!(signature.trained_elsewhere(320, 192), None);
        assert_eq!(signature.trained_elsewhere(640, 384), Some((320, 192)));
        let silent = ModelSignature::from_proto(&proto_with_metadata(&[("other", "1x1")]));
        assert_eq!(silent.trained_elsewhere(640, 384), None);
    }
}
