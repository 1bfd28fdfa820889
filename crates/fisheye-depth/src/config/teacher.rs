//! The `[teacher]` section: the large pretrained network `fisheye-depth teach` runs to make the
//! training dataset's `teacher/<ts>.npy` maps (MiDaS v2.1, DPT / MiDaS v3 ONNX exports), and how
//! the frame is fed to it. The runtime libraries and threads are `[model]`'s.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::ConfigError;
use crate::infer::teacher::{
    TeacherAspect, TeacherResize, TeacherSettings, IMAGENET_MEAN, IMAGENET_STD,
};
use crate::infer::Backend;

/// The `[teacher]` section as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct RawTeacher {
    /// The teacher ONNX; a relative path is resolved from the config file's folder. `teach
    /// --teacher` replaces it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path: Option<PathBuf>,
    /// `auto` (OpenVINO, then ONNX Runtime, then tract), `openvino`, `ort` or `tract`.
    pub backend: Backend,
    /// The input size, both or neither: needed where the model leaves it symbolic; a model with
    /// a fixed size must declare the same.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_width: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_height: Option<u32>,
    /// `stretch` (the whole frame resized to the input, as MiDaS's ONNX scripts do), `pad`
    /// (fit inside, black borders) or `crop` (cover, centre cut; the cut sides get NaN).
    pub aspect: TeacherAspect,
    /// `area` (footprint mean where shrinking, bilinear where enlarging) or `bilinear`.
    pub resize: TeacherResize,
    /// RGB mean and standard deviation: the input is `(gray / 255 - mean) / std`. ImageNet's
    /// for MiDaS v2.1; DPT (MiDaS v3) takes 0.5 and 0.5.
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

impl Default for RawTeacher {
    fn default() -> Self {
        Self {
            path: None,
            backend: Backend::Auto,
            input_width: None,
            input_height: None,
            aspect: TeacherAspect::Stretch,
            resize: TeacherResize::Area,
            mean: IMAGENET_MEAN,
            std: IMAGENET_STD,
        }
    }
}

pub(super) fn validate_teacher(
    raw: &RawTeacher,
    path: &Path,
    base_dir: &Path,
) -> Result<TeacherSettings, ConfigError> {
    let bad = super::field_error(path, "teacher");
    let input_size = super::model::input_size(raw.input_width, raw.input_height, path, "teacher")?;
    if let Some(value) = raw.mean.iter().find(|v| !v.is_finite()) {
        return Err(bad("mean", "three finite numbers (RGB)", value.to_string()));
    }
    if let Some(value) = raw.std.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        return Err(bad(
            "std",
            "three positive numbers (RGB)",
            value.to_string(),
        ));
    }
    Ok(TeacherSettings {
        path: raw.path.as_ref().map(|p| base_dir.join(p)),
        backend: raw.backend,
        input_size,
        aspect: raw.aspect,
        resize: raw.resize,
        mean: raw.mean,
        std: raw.std,
    })
}

#[cfg(test)]
mod tests {
    use crate::config::Config;
    use crate::infer::teacher::{TeacherAspect, TeacherSettings};
    use std::path::Path;

    #[test]
    fn the_teacher_section_is_read_and_checked() {
        let text = "[teacher]\npath = \"t/dpt.onnx\"\naspect = \"pad\"\ninput-width = 384\n\
                    input-height = 384\nmean = [0.5, 0.5, 0.5]\nstd = [0.5, 0.5, 0.5]\n";
        let config = Config::parse(text, Path::new("conf/x.toml")).expect("valid");
        assert_eq!(config.teacher.aspect, TeacherAspect::Pad);
        assert_eq!(config.teacher.input_size, Some((384, 384)));
        assert_eq!(
            config.teacher.path.as_deref(),
            Some(Path::new("conf/t/dpt.onnx"))
        );
        assert_eq!(
            Config::synthetic_default().teacher,
            TeacherSettings::default()
        );
        for (text, field) in [
            ("[teacher]\nstd = [0.5, 0.0, 0.5]\n", "teacher.std"),
            ("[teacher]\ninput-width = 384\n", "teacher.input-height"),
            ("[teacher]\naspect = \"letterbox\"\n", "stretch"),
        ] {
            let message = Config::parse(text, Path::new("x.toml"))
                .expect_err(text)
                .to_string();
            assert!(message.contains(field), "{message}");
        }
    }
}
