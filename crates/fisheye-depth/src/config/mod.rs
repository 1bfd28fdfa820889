//! The service's TOML configuration: parsed into raw structs that mirror the file (kebab-case,
//! unknown fields refused, every section defaulted), then validated into what the pipeline uses.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::calibration::{CalibrationError, RigCamera};
use crate::capture::retry::RetrySettings;
use crate::infer::ModelSettings;
use crate::publish::StreamSettings;

mod camera;
mod capture;
mod model;
mod source;
mod stereo;
mod streams;
mod teacher;

use camera::{default_cameras, validate_camera};
pub use camera::{synthetic_camera_params, RawCamera, RawPose};
use capture::validate_capture;
pub use capture::RawCapture;
use model::validate_model;
pub use model::RawModel;
use source::validate_source;
pub use source::{parse_camera_folder, CameraSource, RawSource, RecordingSource};
use stereo::validate_stereo;
pub use stereo::RawStereo;
use streams::validate_streams;
pub use streams::RawStreams;
use teacher::validate_teacher;
pub use teacher::RawTeacher;

/// The config file as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawConfig {
    /// The cameras of the rig; the first is the default for single-camera commands.
    #[serde(default = "default_cameras", rename = "camera")]
    pub cameras: Vec<RawCamera>,
    #[serde(default)]
    pub model: RawModel,
    #[serde(default)]
    pub streams: RawStreams,
    #[serde(default)]
    pub capture: RawCapture,
    #[serde(default)]
    pub teacher: RawTeacher,
    #[serde(default)]
    pub stereo: RawStereo,
}

impl Default for RawConfig {
    fn default() -> Self {
        Self {
            cameras: default_cameras(),
            model: RawModel::default(),
            streams: RawStreams::default(),
            capture: RawCapture::default(),
            teacher: RawTeacher::default(),
            stereo: RawStereo::default(),
        }
    }
}

/// The validated configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Where it was read from, `None` for the defaults.
    pub path: Option<PathBuf>,
    pub cameras: Vec<RigCamera>,
    /// The `[camera.source]` of each camera (a V4L2 device or a recording), in the order of
    /// `cameras`; `None` where the config names none.
    pub sources: Vec<Option<CameraSource>>,
    pub model: ModelSettings,
    /// The shared-memory services (the node name is set by the process that opens them).
    pub streams: StreamSettings,
    /// Point cloud decimation stride (1 = every pixel).
    pub cloud_stride: u32,
    /// How every camera's source is tried again after a failure (also the V4L2 reconnection).
    pub source_retry: RetrySettings,
    /// The teacher `teach` runs (`[teacher]`).
    pub teacher: crate::infer::teacher::TeacherSettings,
    /// How stereo pairs give metric scale (`[stereo]`).
    pub stereo: crate::stereo::PairSettings,
    /// Per camera (in the order of `cameras`), the index of its stereo partner
    /// (`stereo-partner`); `None` for a camera without one.
    pub stereo_partners: Vec<Option<usize>>,
}

/// Why a config file could not be used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("{path}: cannot read")]
    Io {
        path: PathBuf,
        #[source]
        error: std::io::Error,
    },
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("{path}: missing field `{field}` (expected {expected})")]
    MissingField {
        path: PathBuf,
        field: String,
        expected: &'static str,
    },
    #[error("{path}: field `{field}`: expected {expected}, found {found}")]
    BadField {
        path: PathBuf,
        field: String,
        expected: &'static str,
        found: String,
    },
    #[error("{path}: camera `{camera}`")]
    InvalidCamera {
        path: PathBuf,
        camera: String,
        #[source]
        error: crate::camera::CameraError,
    },
    #[error("{path}: camera `{camera}`: calibration-file")]
    Calibration {
        path: PathBuf,
        camera: String,
        #[source]
        error: Box<CalibrationError>,
    },
}

/// The error for a bad value of a field of `section` (`model`, `camera[0].source`) in `path`:
/// `bad(name, expected, found)` names `section.name`. Every section's validator uses it.
fn field_error(
    path: &Path,
    section: impl Into<String>,
) -> impl Fn(&str, &'static str, String) -> ConfigError + '_ {
    let section = section.into();
    move |name, expected, found| ConfigError::BadField {
        path: path.to_owned(),
        field: format!("{section}.{name}"),
        expected,
        found,
    }
}

/// A config longer than this is refused before it is parsed (real ones are a few KiB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

impl Config {
    /// Reads and validates a config file: a regular file (a FIFO is refused, not waited on) of
    /// at most [`MAX_CONFIG_BYTES`].
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text =
            crate::files::read_regular_to_string(path, MAX_CONFIG_BYTES).map_err(|error| {
                ConfigError::Io {
                    path: path.to_owned(),
                    error,
                }
            })?;
        Self::parse(&text, path)
    }

    /// Parses and validates config text; `path` names it in errors and anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|error| ConfigError::Syntax {
            path: path.to_owned(),
            message: error.to_string().trim_end().to_owned(),
        })?;
        Self::validate(&raw, Some(path))
    }

    /// The defaults: the built-in synthetic camera.
    pub fn synthetic_default() -> Self {
        Self::validate(&RawConfig::default(), None).expect("the built-in defaults are valid")
    }

    /// Validates a raw config; `path` is the file it came from, if any.
    pub fn validate(raw: &RawConfig, path: Option<&Path>) -> Result<Self, ConfigError> {
        let shown = path.map_or_else(|| PathBuf::from("<defaults>"), Path::to_owned);
        let base_dir = path.and_then(Path::parent).unwrap_or(Path::new("."));
        if raw.cameras.is_empty() {
            return Err(ConfigError::MissingField {
                path: shown,
                field: "camera".to_owned(),
                expected: "at least one [[camera]] section",
            });
        }
        let source_retry = validate_capture(&raw.capture, &shown)?;
        let mut cameras = Vec::with_capacity(raw.cameras.len());
        let mut sources = Vec::with_capacity(raw.cameras.len());
        for (index, camera) in raw.cameras.iter().enumerate() {
            let validated = validate_camera(camera, index, &shown, base_dir)?;
            sources.push(
                camera
                    .source
                    .as_ref()
                    .map(|source| {
                        validate_source(source, index, &shown, base_dir).map(|mut source| {
                            if let CameraSource::Device(settings) = &mut source {
                                settings.reconnect = source_retry;
                            }
                            source
                        })
                    })
                    .transpose()?,
            );
            if cameras.iter().any(|c: &RigCamera| c.name == validated.name) {
                return Err(ConfigError::BadField {
                    path: shown,
                    field: format!("camera[{index}].name"),
                    expected: "a name no other camera has",
                    found: format!("`{}` twice", validated.name),
                });
            }
            cameras.push(validated);
        }
        let model = validate_model(&raw.model, &shown, base_dir)?;
        let streams = validate_streams(&raw.streams, &shown)?;
        let teacher = validate_teacher(&raw.teacher, &shown, base_dir)?;
        let (stereo, stereo_partners) = validate_stereo(
            &raw.stereo,
            &raw.cameras,
            &cameras,
            model.depth_kind,
            &shown,
        )?;
        Ok(Self {
            path: path.map(Path::to_owned),
            cameras,
            sources,
            model,
            streams,
            cloud_stride: raw.streams.cloud_stride,
            source_retry,
            teacher,
            stereo,
            stereo_partners,
        })
    }

    /// The lowest index among camera `index` and the cameras it pairs with (either way) when it
    /// is part of a stereo pair: the synthetic camera renders one scene (this seed offset) for a
    /// pair, each camera at its pose. `None` for a camera in no pair.
    pub fn stereo_group(&self, index: usize) -> Option<usize> {
        let partner = self.stereo_partners.get(index).copied().flatten();
        let partnered_by = self.stereo_partners.iter().position(|p| *p == Some(index));
        [Some(index), partner, partnered_by]
            .into_iter()
            .flatten()
            .min()
            .filter(|_| partner.is_some() || partnered_by.is_some())
    }

    /// The default text of a config file, as `config print-default` prints it.
    pub fn default_text() -> String {
        let body =
            toml::to_string(&RawConfig::default()).expect("the default config serialises to TOML");
        format!(
            "# fisheye-depth configuration (defaults). Every field shown can be changed; unknown fields are refused.\n\
             # A [[camera]] section holds inline Kannala-Brandt intrinsics (pixels) or\n\
             # `calibration-file = \"...\"` naming a Kalibr, EuRoC, OpenCV, ROS or Basalt calibration.\n\n{body}"
        )
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::capture::v4l2::{DeviceSelector, FormatChoice, PixelFormat};
    use crate::infer::{Backend, OpenvinoSettings, OrtOptimization, OrtSettings, Precision};

    #[test]
    fn default_text_parses_back_to_the_defaults() {
        let parsed = Config::parse(&Config::default_text(), Path::new("default.toml"))
            .expect("defaults parse");
        assert_eq!(parsed.cameras, Config::synthetic_default().cameras);
    }

    #[test]
    fn unknown_field_is_refused_with_its_name() {
        let text = "[[camera]]\nname = \"cam0\"\nfocal = 3\n";
        let error = Config::parse(text, Path::new("x.toml")).expect_err("must fail");
        let message = error.to_string();
        assert!(
            message.contains("x.toml") && message.contains("focal"),
            "{message}"
        );
    }

    #[test]
    fn missing_intrinsic_names_the_field() {
        let text = "[[camera]]\nname = \"cam0\"\nwidth = 640\nheight = 400\nfx-px = 300.0\n";
        let message = Config::parse(text, Path::new("x.toml"))
            .expect_err("must fail")
            .to_string();
        assert!(message.contains("camera[0].fy-px"), "{message}");
    }

    #[test]
    fn non_unit_quaternion_is_refused() {
        let mut raw = RawConfig::default();
        raw.cameras[0].body_from_camera = Some(RawPose {
            translation_m: [0.0; 3],
            rotation_wxyz: [2.0, 0.0, 0.0, 0.0],
        });
        let message = Config::validate(&raw, Some(Path::new("x.toml")))
            .expect_err("must fail")
            .to_string();
        assert!(message.contains("rotation-wxyz"), "{message}");
    }

    #[test]
    fn camera_source_section_validates_into_device_settings() {
        let text = "[[camera]]\nname = \"cam0\"\nwidth = 640\nheight = 400\nfx-px = 280.0\n\
                    fy-px = 280.0\ncx-px = 320.0\ncy-px = 200.0\ndistortion = [0.0, 0.0, 0.0, 0.0]\n\
                    [camera.source]\ncard = \"Fisheye Left\"\npixel-format = \"Y10\"\n\
                    frame-rate-hz = 30.0\nbuffers = 6\nexposure-us = 4000.0\n";
        let config = Config::parse(text, Path::new("x.toml")).expect("valid");
        let source = config.sources[0]
            .as_ref()
            .and_then(CameraSource::device)
            .expect("a device");
        assert_eq!(
            source.device,
            DeviceSelector::Card("Fisheye Left".to_owned())
        );
        assert_eq!(source.pixel_format, FormatChoice::Only(PixelFormat::Y10));
        assert_eq!(source.buffer_count, 6);
        assert_eq!(source.exposure_us, Some(4000.0));
        assert_eq!(Config::synthetic_default().sources, vec![None]);

        let both = text.replace("card = ", "device = \"/dev/video2\"\ncard = ");
        let message = Config::parse(&both, Path::new("x.toml"))
            .expect_err("two selectors")
            .to_string();
        assert!(message.contains("camera[0].source"), "{message}");
        let bad_format = text.replace("\"Y10\"", "\"MJPG\"");
        let message = Config::parse(&bad_format, Path::new("x.toml"))
            .expect_err("bad format")
            .to_string();
        assert!(
            message.contains("pixel-format") && message.contains("MJPG"),
            "{message}"
        );
        let unknown = text.replace("buffers = 6", "bufers = 6");
        assert!(Config::parse(&unknown, Path::new("x.toml")).is_err());
    }

    #[test]
    fn a_stereo_recording_is_two_cameras_naming_one_file() {
        let camera = |name: &str, folder: &str| {
            format!(
                "[[camera]]\nname = \"{name}\"\nwidth = 640\nheight = 400\nfx-px = 280.0\n\
                 fy-px = 280.0\ncx-px = 320.0\ncy-px = 200.0\ndistortion = [0.0, 0.0, 0.0, 0.0]\n\
                 [camera.source]\nrecording = \"walk/mav0\"\nasl-camera = \"{folder}\"\n\
                 skip-bad-frames = true\n"
            )
        };
        let text = camera("left", "cam0") + &camera("right", "cam1");
        let config = Config::parse(&text, Path::new("rig/x.toml")).expect("valid");
        let recordings: Vec<_> = config
            .sources
            .iter()
            .map(|source| match source {
                Some(CameraSource::Recording(recording)) => recording.clone(),
                other => panic!("a recording, found {other:?}"),
            })
            .collect();
        assert_eq!(recordings[0].path, Path::new("rig/walk/mav0"));
        assert_eq!(
            (recordings[0].camera_index, recordings[1].camera_index),
            (Some(0), Some(1))
        );
        let options = recordings[1].options((640, 400));
        assert_eq!((options.camera_index, options.skip_bad_frames), (1, true));
        assert_eq!(options.frame_size, Some((640, 400)));

        let refused = |text: &str, field: &str| {
            let message = Config::parse(text, Path::new("x.toml"))
                .expect_err("must fail")
                .to_string();
            assert!(message.contains(field), "{field}: {message}");
        };
        let one = camera("left", "cam0");
        refused(
            &one.replace("asl-camera = \"cam0\"", "asl-camera = \"left\""),
            "camera[0].source.asl-camera",
        );
        refused(
            &one.replace("skip-bad-frames", "exposure-us = 10.0\nskip-bad-frames"),
            "camera[0].source.exposure-us",
        );
        refused(
            &one.replace(
                "recording = \"walk/mav0\"",
                "recording = \"w\"\ncard = \"c\"",
            ),
            "camera[0].source",
        );
        refused(
            &one.replace("recording = \"walk/mav0\"", "device = \"/dev/video0\""),
            "camera[0].source.asl-camera",
        );
        refused(
            &one.replace("skip-bad-frames = true", "rate-hz = 0.0"),
            "camera[0].source.rate-hz",
        );
    }

    #[test]
    fn invalid_camera_names_camera_and_field() {
        let mut raw = RawConfig::default();
        raw.cameras[0].fx_px = Some(f64::NAN);
        let error = Config::validate(&raw, Some(Path::new("x.toml"))).expect_err("must fail");
        // The camera at this level, the field in the cause.
        assert!(error.to_string().contains("cam0"), "{error}");
        let message = crate::errors::chain(&error).to_string();
        assert!(
            message.contains("cam0") && message.contains("fx"),
            "{message}"
        );
    }

    #[test]
    fn streams_section_sets_the_service_sizes_and_is_bounded() {
        let text = "[streams]\nmax-subscribers = 4\nhistory-size = 1\ncloud-stride = 2\n";
        let config = Config::parse(text, Path::new("x.toml")).expect("valid");
        assert_eq!(config.streams.max_subscribers, 4);
        assert_eq!(config.streams.data_history_size, 1);
        assert_eq!(config.cloud_stride, 2);
        let message = Config::parse("[streams]\nmax-subscribers = 0\n", Path::new("x.toml"))
            .expect_err("must fail")
            .to_string();
        assert!(
            message.contains("streams.max-subscribers") && message.contains("1 to 64"),
            "{message}"
        );
        let message = Config::parse("[streams]\nprefix = \"a b\"\n", Path::new("x.toml"))
            .expect_err("must fail")
            .to_string();
        assert!(message.contains("streams.prefix"), "{message}");
    }

    #[test]
    fn capture_section_sets_the_retry_of_every_source_and_is_bounded() {
        let text = "[[camera]]\nname = \"cam0\"\nwidth = 640\nheight = 400\nfx-px = 280.0\n\
                    fy-px = 280.0\ncx-px = 320.0\ncy-px = 200.0\ndistortion = [0.0, 0.0, 0.0, 0.0]\n\
                    [camera.source]\ndevice = \"/dev/video9\"\n\
                    [capture]\nretry-initial-ms = 20\nretry-max-ms = 800\n";
        let config = Config::parse(text, Path::new("x.toml")).expect("valid");
        let expected = RetrySettings {
            initial: Duration::from_millis(20),
            max: Duration::from_millis(800),
        };
        assert_eq!(config.source_retry, expected);
        assert_eq!(
            config.sources[0]
                .as_ref()
                .and_then(CameraSource::device)
                .map(|source| source.reconnect),
            Some(expected),
            "a V4L2 camera reconnects on the same schedule"
        );
        assert_eq!(
            Config::synthetic_default().source_retry,
            RetrySettings::default()
        );
        for (text, field) in [
            (
                "[capture]\nretry-initial-ms = 0\n",
                "capture.retry-initial-ms",
            ),
            (
                "[capture]\nretry-initial-ms = 500\nretry-max-ms = 100\n",
                "capture.retry-max-ms",
            ),
            (
                "[capture]\nretry-max-ms = 3600000\n",
                "capture.retry-max-ms",
            ),
        ] {
            let message = Config::parse(text, Path::new("x.toml"))
                .expect_err("must fail")
                .to_string();
            assert!(
                message.contains(field) && message.contains("x.toml"),
                "{message}"
            );
        }
    }

    #[test]
    fn ort_fields_parse_and_resolve_from_the_config_folder() {
        let text = "[model]\nbackend = \"ort\"\nort-library = \"lib/libonnxruntime.so.1.31.1\"\n\
                    ort-optimization = \"basic\"\nort-save-optimized = \"out/opt.onnx\"\nthreads = 1\n";
        let config = Config::parse(text, Path::new("conf/x.toml")).expect("parses");
        assert_eq!(config.model.backend, Backend::Ort);
        assert_eq!(config.model.threads, 1);
        assert_eq!(
            config.model.ort,
            OrtSettings {
                library: Some(PathBuf::from("conf/lib/libonnxruntime.so.1.31.1")),
                optimization: OrtOptimization::Basic,
                save_optimized: Some(PathBuf::from("conf/out/opt.onnx")),
            }
        );
        assert_eq!(
            Config::synthetic_default().model.ort,
            OrtSettings::default()
        );
    }

    #[test]
    fn backend_precision_and_openvino_fields_parse_and_resolve_from_the_config_folder() {
        let defaults = Config::synthetic_default().model;
        assert_eq!(defaults.backend, Backend::Auto);
        assert_eq!(defaults.precision, Precision::Fp32);
        assert_eq!(defaults.openvino, OpenvinoSettings::default());
        let text = "[model]\nbackend = \"openvino\"\nprecision = \"int8\"\n\
                    int8-path = \"q/student.int8.onnx\"\n\
                    openvino-library = \"lib/libopenvino_c.so.2641\"\n";
        let config = Config::parse(text, Path::new("conf/x.toml")).expect("parses");
        assert_eq!(config.model.backend, Backend::Openvino);
        assert_eq!(config.model.precision, Precision::Int8);
        assert_eq!(
            config.model.int8_file(),
            PathBuf::from("conf/q/student.int8.onnx")
        );
        assert_eq!(
            config.model.openvino.library,
            Some(PathBuf::from("conf/lib/libopenvino_c.so.2641"))
        );
        for backend in ["auto", "tract", "ort"] {
            let text = format!("[model]\nbackend = \"{backend}\"\n");
            let config = Config::parse(&text, Path::new("x.toml")).expect("parses");
            assert_eq!(config.model.backend.name(), backend);
        }
    }

    #[test]
    fn the_int8_model_defaults_to_a_file_beside_the_model_and_must_exist() {
        let text = "[model]\npath = \"m/student.onnx\"\nprecision = \"int8\"\n";
        let config = Config::parse(text, Path::new("conf/x.toml")).expect("parses");
        let int8 = PathBuf::from("conf/m/student.int8.onnx");
        assert_eq!(config.model.int8_file(), int8);
        let message = config
            .model
            .runtime_path()
            .expect_err("not made")
            .to_string();
        assert!(
            message.contains("conf/m/student.int8.onnx")
                && message.contains("models/quantize.py --model conf/m/student.onnx"),
            "{message}"
        );
        let fp32 = Config::parse("[model]\npath = \"m/s.onnx\"\n", Path::new("conf/x.toml"))
            .expect("parses");
        assert_eq!(
            fp32.model.runtime_path().expect("fp32 path"),
            PathBuf::from("conf/m/s.onnx")
        );
    }

    #[test]
    fn unknown_backends_and_precisions_are_refused_with_the_choices() {
        for (text, choices) in [
            ("[model]\nbackend = \"onnx\"\n", "openvino"),
            ("[model]\nprecision = \"fp16\"\n", "int8"),
        ] {
            let message = Config::parse(text, Path::new("x.toml"))
                .expect_err("must fail")
                .to_string();
            assert!(
                message.contains("x.toml") && message.contains(choices),
                "{message}"
            );
        }
    }

    #[test]
    fn unknown_ort_optimization_is_refused() {
        let text = "[model]\nort-optimization = \"max\"\n";
        let message = Config::parse(text, Path::new("x.toml"))
            .expect_err("must fail")
            .to_string();
        assert!(
            message.contains("ort-optimization") && message.contains("extended"),
            "{message}"
        );
    }
}
