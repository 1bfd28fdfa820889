//! The teacher: a large pretrained relative-depth network (MiDaS v2.1, DPT / MiDaS v3) run on the
//! fisheye frame as it is, to make the `teacher/<ts>.npy` maps that training distils from
//! (`fisheye-depth teach`, training/README.md).
//!
//! The contract, checked at load like the student's: ONNX with one float32 input [1,3,H,W] (RGB,
//! here the gray frame in all three channels, normalised `(x - mean) / std` per channel with x in
//! [0,1]) and one float32 output [1,H,W] or [1,1,H,W], the relative inverse depth (larger is
//! nearer, unknown scale and shift). H and W come from the model, or from `teacher.input-width`
//! / `input-height` where the model leaves them symbolic. The same runtimes as the student run it.

use std::path::{Path, PathBuf};

use crate::camera::{KannalaBrandt, RayTable};

use super::contract::{
    self, AcceptedModel, InputChannels, ModelSignature, TensorSignature, MAX_INPUT_SIDE,
};
use super::teacher_resample::{input_taps, output_taps, AxisMap, Taps};
pub use super::teacher_resample::{TeacherAspect, TeacherResize};
use super::{load_auto, Backend, DepthRunner, InferError, ModelError, ModelSettings, TractRunner};

/// ImageNet's per-channel mean and standard deviation (RGB), which MiDaS v2.1 normalises with.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The `[teacher]` section, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct TeacherSettings {
    /// The teacher ONNX (`teacher.path`; `teach --teacher` replaces it).
    pub path: Option<PathBuf>,
    pub backend: Backend,
    /// The input size where the model leaves it symbolic (or to check a fixed one against).
    pub input_size: Option<(u32, u32)>,
    pub aspect: TeacherAspect,
    pub resize: TeacherResize,
    /// Per channel, RGB: the network input is `(gray / 255 - mean) / std`.
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

impl Default for TeacherSettings {
    fn default() -> Self {
        Self {
            path: None,
            backend: Backend::Auto,
            input_size: None,
            aspect: TeacherAspect::Stretch,
            resize: TeacherResize::Area,
            mean: IMAGENET_MEAN,
            std: IMAGENET_STD,
        }
    }
}

/// A model accepted as a teacher: the names, the input size and the output's shape.
#[derive(Clone, Debug)]
pub struct AcceptedTeacher {
    pub model: AcceptedModel,
    pub width: u32,
    pub height: u32,
    /// [1,H,W] or [1,1,H,W], as the model declares its output.
    pub output_shape: Vec<usize>,
}

const TEACHER_EXPECTED: &str = "one input float32 [1,3,H,W] (RGB) with H and W fixed by the model \
     or by teacher.input-width / input-height; one output float32 [1,H,W] or [1,1,H,W] (relative \
     inverse depth), as the MiDaS v2.1 / v3 and DPT ONNX exports declare";

/// Checks a signature against the teacher's contract; `configured` is `teacher.input-width` /
/// `input-height`.
pub fn check(
    path: &Path,
    signature: &ModelSignature,
    configured: Option<(u32, u32)>,
) -> Result<AcceptedTeacher, ModelError> {
    let refuse = |problem: String| ModelError::TeacherContract {
        path: path.to_owned(),
        problem,
        found: signature.describe(),
        expected: TEACHER_EXPECTED,
    };
    if signature.opset.is_none() {
        return Err(refuse("the file names no ONNX opset".to_owned()));
    }
    let (input, output) = contract::single_float_io(signature, &refuse)?;
    let fits = |dim: Option<i64>, want: i64| dim.is_none_or(|d| d == want);
    let [batch, channels, declared_height, declared_width] = input.shape.as_slice() else {
        return Err(refuse(format!(
            "input `{}` has rank {}, expected 4 (NCHW)",
            input.name,
            input.shape.len()
        )));
    };
    if !fits(*batch, 1) || !fits(*channels, 3) {
        return Err(refuse(format!(
            "input `{}` is not [1,3,H,W] (RGB)",
            input.name
        )));
    }
    let declared = match (declared_height, declared_width) {
        (Some(h), Some(w)) => Some((
            u32::try_from(*w).unwrap_or(u32::MAX),
            u32::try_from(*h).unwrap_or(u32::MAX),
        )),
        _ => None,
    };
    let (width, height) = match (declared, configured) {
        (Some(declared), Some(configured)) if declared != configured => {
            return Err(refuse(format!(
                "input `{}` is fixed at {}x{} but teacher.input-width / input-height ask for {}x{}",
                input.name, declared.0, declared.1, configured.0, configured.1
            )))
        }
        (Some(size), _) | (None, Some(size)) => size,
        (None, None) => {
            return Err(refuse(format!(
                "input `{}` leaves its height or width symbolic: set teacher.input-width and \
                 input-height (e.g. 384 and 384 for DPT, 256 and 256 for MiDaS v2.1 small)",
                input.name
            )))
        }
    };
    if width == 0 || height == 0 || width > MAX_INPUT_SIDE || height > MAX_INPUT_SIDE {
        return Err(refuse(format!("an input of {width}x{height} pixels")));
    }
    // Symbolic input dimensions must agree with the size the runner fixes.
    if !fits(*declared_height, i64::from(height)) || !fits(*declared_width, i64::from(width)) {
        return Err(refuse(format!(
            "input `{}` is not [1,3,{height},{width}]",
            input.name
        )));
    }
    let output_shape = output_shape(output, width, height).ok_or_else(|| {
        refuse(format!(
            "output `{}` is neither [1,{height},{width}] nor [1,1,{height},{width}]",
            output.name
        ))
    })?;
    Ok(AcceptedTeacher {
        model: AcceptedModel {
            input_name: input.name.clone(),
            output_name: output.name.clone(),
            channels: InputChannels::Gray3,
            signature: signature.clone(),
        },
        width,
        height,
        output_shape,
    })
}

fn output_shape(output: &TensorSignature, width: u32, height: u32) -> Option<Vec<usize>> {
    let fits = |dim: Option<i64>, want: u32| dim.is_none_or(|d| d == i64::from(want));
    let (h, w) = (height as usize, width as usize);
    match output.shape.as_slice() {
        [n, oh, ow] if fits(*n, 1) && fits(*oh, height) && fits(*ow, width) => Some(vec![1, h, w]),
        [n, c, oh, ow] if fits(*n, 1) && fits(*c, 1) && fits(*oh, height) && fits(*ow, width) => {
            Some(vec![1, 1, h, w])
        }
        _ => None,
    }
}

/// Loads the teacher at `path` on `backend` (`auto`: the student's order, OpenVINO > ONNX
/// Runtime > tract); the runtime libraries and threads come from `runtime` (`[model]`).
pub fn load_teacher(
    path: &Path,
    teacher: &TeacherSettings,
    runtime: &ModelSettings,
) -> Result<(Box<dyn DepthRunner>, AcceptedTeacher), ModelError> {
    if !path.exists() {
        return Err(ModelError::TeacherMissing {
            path: path.to_owned(),
        });
    }
    let proto = contract::read_proto(path)?;
    let signature = ModelSignature::from_proto(&proto);
    let accepted = check(path, &signature, teacher.input_size)?;
    let runner = load_auto(teacher.backend, path, "fp32", |backend| {
        load_teacher_on(backend, path, &proto, &accepted, runtime)
    })?;
    Ok((runner, accepted))
}

fn load_teacher_on(
    backend: Backend,
    path: &Path,
    proto: &tract_onnx::pb::ModelProto,
    accepted: &AcceptedTeacher,
    runtime: &ModelSettings,
) -> Result<Box<dyn DepthRunner>, ModelError> {
    let (width, height, shape) = (accepted.width, accepted.height, &accepted.output_shape);
    let model = accepted.model.clone();
    match backend {
        Backend::Tract => Ok(Box::new(TractRunner::load_checked(
            path,
            proto,
            model,
            width,
            height,
            shape,
            runtime.threads,
        )?)),
        #[cfg(feature = "ort")]
        Backend::Ort => Ok(Box::new(super::OrtRunner::load_checked(
            path,
            model,
            width,
            height,
            shape,
            runtime.threads,
            &runtime.ort,
        )?)),
        #[cfg(feature = "openvino")]
        Backend::Openvino => Ok(Box::new(super::OpenvinoRunner::load_checked(
            path,
            model,
            width,
            height,
            shape,
            runtime.threads,
            &runtime.openvino,
        )?)),
        #[allow(unreachable_patterns)] // Only where a runtime's feature is off.
        Backend::Ort | Backend::Openvino => Err(ModelError::BackendMissing {
            backend: backend.name(),
        }),
        Backend::Auto => unreachable!("auto is resolved by load_auto"),
    }
}

/// What one teacher map holds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TeacherStats {
    /// Pixels with a value (inside the lens and the teacher's view).
    pub valid: usize,
    /// Outputs that were NaN or infinite (their pixels are NaN).
    pub non_finite_outputs: usize,
    /// Every finite output held the same value (or none was finite): a map without any depth
    /// cue, which is no training target.
    pub constant_output: bool,
}

impl TeacherStats {
    /// Whether the frame's map is no training target: a NaN or infinite output, or a constant
    /// one. `teach` skips such frames.
    pub fn is_unusable(&self) -> bool {
        self.non_finite_outputs > 0 || self.constant_output
    }
}

/// Frame in, teacher map (relative inverse depth at the frame's size, NaN outside the lens) out.
pub struct TeacherEstimator {
    runner: Box<dyn DepthRunner>,
    accepted: AcceptedTeacher,
    frame_size: (u32, u32),
    rows_in: Taps,
    columns_in: Taps,
    rows_out: Taps,
    columns_out: Taps,
    /// Per frame pixel: inside the calibration's valid range and in front of the camera.
    lens: Vec<bool>,
    /// (mean, 1 / std) per channel: the input is `(x - mean) / std`.
    normalise: [(f32, f32); 3],
    /// One frame row blended from the frame's rows.
    row: Vec<f32>,
    /// The frame at the network size, gray in [0,1], NaN for padding.
    gray: Vec<f32>,
    /// The output resampled to the frame's width (network height x frame width).
    columns: Vec<f32>,
}

impl TeacherEstimator {
    /// Loads the teacher for frames of `camera` (sensor size), with `rays` its ray table.
    pub fn new(
        camera: &KannalaBrandt,
        rays: &RayTable,
        path: &Path,
        teacher: &TeacherSettings,
        runtime: &ModelSettings,
    ) -> Result<Self, ModelError> {
        let (runner, accepted) = load_teacher(path, teacher, runtime)?;
        Ok(Self::with_runner(camera, rays, teacher, runner, accepted))
    }

    /// Wraps a loaded teacher; `rays` must be `camera`'s (pixels it does not cover are NaN).
    pub fn with_runner(
        camera: &KannalaBrandt,
        rays: &RayTable,
        teacher: &TeacherSettings,
        runner: Box<dyn DepthRunner>,
        accepted: AcceptedTeacher,
    ) -> Self {
        let frame_size = (camera.width(), camera.height());
        let [x, y] = AxisMap::pair(
            frame_size,
            (accepted.width, accepted.height),
            teacher.aspect,
        );
        let lens = rays
            .z_plane_rays()
            .iter()
            .map(|r| r[2].is_finite())
            .collect();
        let normalise = [0, 1, 2].map(|c| (teacher.mean[c], 1.0 / teacher.std[c]));
        Self {
            runner,
            rows_in: input_taps(&y, teacher.resize),
            columns_in: input_taps(&x, teacher.resize),
            rows_out: output_taps(&y),
            columns_out: output_taps(&x),
            lens,
            normalise,
            row: vec![0.0; frame_size.0 as usize],
            columns: vec![0.0; accepted.height as usize * frame_size.0 as usize],
            gray: vec![0.0; accepted.width as usize * accepted.height as usize],
            frame_size,
            accepted,
        }
    }

    pub fn runner(&self) -> &dyn DepthRunner {
        self.runner.as_ref()
    }

    pub fn accepted(&self) -> &AcceptedTeacher {
        &self.accepted
    }

    /// The network input of the last frame ([1,3,H,W]).
    pub fn last_input(&mut self) -> &[f32] {
        self.runner.input_mut()
    }

    /// The raw output of the last frame (H x W).
    pub fn last_output(&self) -> &[f32] {
        self.runner.last_output()
    }

    /// Runs the teacher on `frame` (u8, sensor size) and writes its map into `map` (sensor size).
    pub fn estimate(&mut self, frame: &[u8], map: &mut [f32]) -> Result<TeacherStats, InferError> {
        let (fw, fh) = (self.frame_size.0 as usize, self.frame_size.1 as usize);
        if frame.len() != fw * fh {
            return Err(InferError::FrameSize {
                expected: fw * fh,
                found: frame.len(),
                width: self.frame_size.0,
                height: self.frame_size.1,
            });
        }
        if map.len() != fw * fh {
            return Err(InferError::TensorSize {
                what: "teacher map",
                expected: fw * fh,
                found: map.len(),
            });
        }
        self.fill_gray(frame);
        let plane = self.gray.len();
        let input = self.runner.input_mut();
        if input.len() != 3 * plane {
            return Err(InferError::TensorSize {
                what: "teacher input",
                expected: 3 * plane,
                found: input.len(),
            });
        }
        for (channel, (mean, inverse)) in input.chunks_exact_mut(plane).zip(self.normalise) {
            for (value, &gray) in channel.iter_mut().zip(&self.gray) {
                // NaN marks padding: black, the colour outside the lens.
                *value = (if gray.is_nan() { 0.0 } else { gray } - mean) * inverse;
            }
        }
        let output = self.runner.run()?;
        let (nw, nh) = (self.accepted.width as usize, self.accepted.height as usize);
        if output.len() != nw * nh {
            return Err(InferError::TensorSize {
                what: "teacher output",
                expected: nw * nh,
                found: output.len(),
            });
        }
        let (low, high) = output
            .iter()
            .filter(|v| v.is_finite())
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(low, high), &v| {
                (low.min(v), high.max(v))
            });
        let mut stats = TeacherStats {
            non_finite_outputs: output.iter().filter(|v| !v.is_finite()).count(),
            constant_output: low >= high,
            ..TeacherStats::default()
        };
        // Columns first into a network-height x frame-width buffer, then rows.
        let columns = &mut self.columns;
        for (y, out_row) in columns.chunks_exact_mut(fw).enumerate() {
            let source = &output[y * nw..][..nw];
            for (u, value) in out_row.iter_mut().enumerate() {
                *value = self.columns_out.apply(u, |x| source[x]).unwrap_or(f32::NAN);
            }
        }
        for (v, map_row) in map.chunks_exact_mut(fw).enumerate() {
            for (u, value) in map_row.iter_mut().enumerate() {
                let resampled = self
                    .rows_out
                    .apply(v, |y| columns[y * fw + u])
                    .unwrap_or(f32::NAN);
                let in_lens = self.lens.get(v * fw + u).copied().unwrap_or(false);
                *value = if in_lens && resampled.is_finite() {
                    stats.valid += 1;
                    resampled
                } else {
                    f32::NAN
                };
            }
        }
        Ok(stats)
    }

    /// The frame resampled to the network size as gray in [0,1], NaN for padding.
    fn fill_gray(&mut self, frame: &[u8]) {
        let fw = self.frame_size.0 as usize;
        let nw = self.accepted.width as usize;
        for (y, out_row) in self.gray.chunks_exact_mut(nw).enumerate() {
            if self.rows_in.spans[y].len == 0 {
                out_row.fill(f32::NAN);
                continue;
            }
            for (u, value) in self.row.iter_mut().enumerate() {
                *value = self
                    .rows_in
                    .apply(y, |v| f32::from(frame[v * fw + u]))
                    .unwrap_or(0.0)
                    / 255.0;
            }
            for (x, value) in out_row.iter_mut().enumerate() {
                *value = self
                    .columns_in
                    .apply(x, |u| self.row[u])
                    .unwrap_or(f32::NAN);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signature(input: Vec<Option<i64>>, output: Vec<Option<i64>>) -> ModelSignature {
        let tensor = |name: &str, shape| TensorSignature {
            name: name.to_owned(),
            dtype: "float32".to_owned(),
            shape,
        };
        ModelSignature {
            opset: Some(11),
            doc: String::new(),
            inputs: vec![tensor("0", input)],
            outputs: vec![tensor("797", output)],
            trained_size: None,
            training_camera: None,
            source_sha256: None,
        }
    }

    #[test]
    fn the_midas_and_dpt_signatures_are_accepted() {
        let path = Path::new("midas.onnx");
        // MiDaS v2.1 small: [1,3,256,256] -> [1,256,256].
        let small = signature(
            vec![Some(1), Some(3), Some(256), Some(256)],
            vec![Some(1), Some(256), Some(256)],
        );
        let accepted = check(path, &small, None).expect("MiDaS small");
        assert_eq!((accepted.width, accepted.height), (256, 256));
        assert_eq!(accepted.output_shape, vec![1, 256, 256]);
        // DPT with [1,1,H,W] out and a symbolic batch.
        let dpt = signature(
            vec![None, Some(3), Some(384), Some(384)],
            vec![None, Some(1), Some(384), Some(384)],
        );
        assert_eq!(
            check(path, &dpt, None).expect("DPT").output_shape,
            vec![1, 1, 384, 384]
        );
        // Symbolic size: from the config.
        let dynamic = signature(vec![None, Some(3), None, None], vec![None, None, None]);
        let accepted = check(path, &dynamic, Some((512, 384))).expect("configured size");
        assert_eq!((accepted.width, accepted.height), (512, 384));
        assert_eq!(accepted.output_shape, vec![1, 384, 512]);
    }

    #[test]
    fn a_model_off_the_contract_is_refused_naming_what_it_found() {
        let path = Path::new("student.onnx");
        let cases = [
            (
                signature(
                    vec![Some(1), Some(1), Some(384), Some(640)],
                    vec![Some(1), Some(1), Some(384), Some(640)],
                ),
                None,
                "not [1,3,H,W]",
            ),
            (
                signature(
                    vec![Some(1), Some(3), Some(256), Some(256)],
                    vec![Some(1), Some(2), Some(256), Some(256)],
                ),
                None,
                "neither [1,256,256] nor [1,1,256,256]",
            ),
            (
                signature(vec![None, Some(3), None, None], vec![None, None, None]),
                None,
                "set teacher.input-width",
            ),
            (
                signature(
                    vec![Some(1), Some(3), Some(256), Some(256)],
                    vec![Some(1), Some(256), Some(256)],
                ),
                Some((384, 384)),
                "fixed at 256x256",
            ),
        ];
        for (signature, configured, wanted) in cases {
            let message = check(path, &signature, configured)
                .expect_err("refused")
                .to_string();
            assert!(
                message.contains(wanted)
                    && message.contains("student.onnx")
                    && message.contains("Found inputs `0` float32"),
                "{message}"
            );
        }
    }
}
