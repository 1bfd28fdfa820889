//! Evaluation of predicted depth against ground truth: Monodepth2's median-scaled metrics
//! ([`metrics`]), the planar geometry of labelled surfaces ([`geometry`]), whether the
//! prediction sees the scene's content (abs_rel per surface class and depth band, depth edges:
//! [`content`]), pictures to look at ([`pictures`]), and the pairing of an `infer` output folder
//! with a `synth` dataset by timestamp ([`dataset`]). [`selection`] says what is scored: range
//! or z-depth, up to which incidence angle, above which depth.
//!
//! Pairing: every ground-truth frame is looked up in the prediction folder; frames without a
//! prediction are counted (`unpaired_ground_truth`) and left out, a prediction without ground
//! truth or a size mismatch is an error. Images with no evaluable pixel are counted
//! (`skipped_images`).

pub mod content;
pub mod dataset;
pub mod geometry;
pub mod metrics;
pub mod pictures;
pub mod selection;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::calibration::CalibrationError;
use crate::camera::RayTable;
use crate::npy::{self, NpyError};
use content::{BandSummary, ClassSummary, ContentMean, EdgeSummary, ImageContent};
use dataset::GroundTruthCamera;
pub use geometry::ImageGeometry;
pub use metrics::{DepthMetrics, Scaling};
pub use selection::Selection;

/// Why an evaluation could not run. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    #[error("{path}: cannot read")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Npy(#[from] NpyError),
    #[error("cannot write a picture")]
    Picture(#[source] crate::output::OutputError),
    #[error(transparent)]
    Calibration(Box<CalibrationError>),
    #[error("{path}: missing; expected {expected}")]
    MissingFolder {
        path: PathBuf,
        expected: &'static str,
    },
    #[error("{path}: file name is not {expected}")]
    BadFileName {
        path: PathBuf,
        expected: &'static str,
    },
    #[error("{path}: field `{field}`: expected {expected}, found {found}")]
    Field {
        path: PathBuf,
        field: &'static str,
        expected: &'static str,
        found: String,
    },
    #[error("{path}: expected {expected}, found {found}")]
    Labels {
        path: PathBuf,
        expected: &'static str,
        found: String,
    },
    #[error("{path}: size (height, width) {found:?}, expected {expected:?} like {reference}")]
    SizeMismatch {
        path: PathBuf,
        expected: (usize, usize),
        found: (usize, usize),
        reference: PathBuf,
    },
    #[error("{prediction}: no ground truth for timestamp {timestamp_ns} (expected {expected})")]
    MissingGroundTruth {
        prediction: PathBuf,
        timestamp_ns: u64,
        expected: PathBuf,
    },
    #[error("{prediction} and {ground_truth}: no frame to evaluate ({reason})")]
    NothingToEvaluate {
        prediction: PathBuf,
        ground_truth: PathBuf,
        reason: &'static str,
    },
    #[error("setting `{field}`: expected {expected}, found {found}")]
    BadSetting {
        field: &'static str,
        expected: &'static str,
        found: String,
    },
}

/// How to evaluate.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalSettings {
    /// Ground truth beyond this is not evaluated, and scaled predictions are clamped to it.
    pub max_depth_m: f64,
    /// A labelled surface enters the geometry scores with at least this many evaluated pixels.
    pub min_surface_pixels: usize,
    /// The camera folder of the ground-truth dataset (`mav0/<camera>`).
    pub camera: String,
    /// A surface class or depth band enters an image's scores with at least this many pixels.
    pub min_region_pixels: usize,
    /// An image enters the edge scores with at least this many true edge pixels.
    pub min_edge_pixels: usize,
    /// Write `DIR/<sequence>/<timestamp_ns>.png` pictures ([`pictures`]) here.
    pub pictures: Option<PathBuf>,
    /// A picture of every Nth evaluated image of a sequence (the first included).
    pub pictures_every: usize,
    /// Range or z-depth, the largest incidence angle and the ground-truth floor.
    pub selection: Selection,
    /// Median scaling (depth up to scale) or none (metric depth).
    pub scaling: metrics::Scaling,
}

impl Default for EvalSettings {
    fn default() -> Self {
        Self {
            max_depth_m: 20.0,
            min_surface_pixels: 500,
            camera: "cam0".to_owned(),
            min_region_pixels: 100,
            min_edge_pixels: 50,
            pictures: None,
            pictures_every: 10,
            selection: Selection::default(),
            scaling: metrics::Scaling::Median,
        }
    }
}

/// One prediction folder and the ground-truth dataset it is scored against.
#[derive(Clone, Debug, PartialEq)]
pub struct SequencePair {
    /// An `infer` output folder (its `depth/`) or a folder of `<timestamp_ns>.npy`.
    pub prediction: PathBuf,
    /// A `synth` dataset root (holding `mav0/` and `dataset.toml`).
    pub ground_truth: PathBuf,
}

/// The scores of one image.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageResult {
    pub depth: DepthMetrics,
    pub scale_ratio: f64,
    pub valid_pixels: usize,
    /// Evaluated pixels over the pixels with ground truth in the selection: the share of the
    /// scored view the prediction covers (a resampled lens leaves what the student cannot see
    /// NaN).
    pub coverage: f64,
    /// `None` when the frame has no labels.
    pub geometry: Option<ImageGeometry>,
    pub content: ImageContent,
}

/// Scores of a set of images: metrics averaged over images.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalSummary {
    #[serde(flatten)]
    pub depth: DepthMetrics,
    pub images: usize,
    /// Median over images of the median-scaling ratio.
    pub scale_ratio_median: f64,
    /// Standard deviation over images of ratio / `scale_ratio_median` (as Monodepth2 prints).
    pub scale_ratio_std: f64,
    /// Mean over images of the share of scorable ground-truth pixels the prediction covers.
    pub coverage: f64,
    /// Mean over images of the per-image mean surface flatness; `None` without surfaces.
    pub flatness_rel: Option<f64>,
    pub flatness_images: usize,
    /// Mean over images of the per-image mean wall-floor angle error; `None` without walls.
    pub wall_floor_angle_error_deg: Option<f64>,
    pub wall_floor_angle_images: usize,
    /// abs_rel per surface class (labelled images only).
    pub classes: ClassSummary,
    /// abs_rel per ground-truth depth band.
    pub bands: BandSummary,
    /// Depth-edge completeness, accuracy and recall (labelled images only).
    pub edges: EdgeSummary,
}

/// The mean abs_rel of one sequence.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SequenceSummary {
    pub abs_rel: f64,
    pub images: usize,
}

/// The whole evaluation, as `eval --json` writes it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalReport {
    #[serde(flatten)]
    pub overall: EvalSummary,
    /// `median` (each prediction median-scaled) or `none` (scored as it is, metric).
    pub scaling: &'static str,
    /// What was scored: `range` (along each pixel's ray) or `z` (along the optical axis).
    pub depth_kind: &'static str,
    /// Pixels further than this from the optical axis were not scored (degrees).
    pub max_angle_deg: f64,
    /// Ground truth at or under this was not scored (metres).
    pub min_depth: f64,
    pub max_depth: f64,
    pub min_surface_pixels: usize,
    pub min_region_pixels: usize,
    pub min_edge_pixels: usize,
    /// Per condition (`dataset.toml`'s `condition`), for datasets that name one.
    pub conditions: BTreeMap<String, EvalSummary>,
    /// Per sequence: the ground-truth folder's name (a name given twice pools its images).
    pub sequences: BTreeMap<String, SequenceSummary>,
    /// Paired frames with no evaluable pixel (or a prediction with a non-positive median).
    pub skipped_images: usize,
    /// Ground-truth frames without a prediction.
    pub unpaired_ground_truth: usize,
}

/// Accumulates image results into an [`EvalSummary`].
#[derive(Clone, Debug, Default)]
pub struct SummaryBuilder {
    depth: metrics::MetricsMean,
    ratios: Vec<f64>,
    coverage_sum: f64,
    flatness: Vec<f64>,
    angle_errors: Vec<f64>,
    content: ContentMean,
}

impl SummaryBuilder {
    pub fn add(&mut self, image: &ImageResult) {
        self.depth.add(&image.depth);
        self.ratios.push(image.scale_ratio);
        self.coverage_sum += image.coverage;
        self.content.add(&image.content);
        if let Some(geometry) = &image.geometry {
            self.flatness.extend(geometry.flatness_rel);
            self.angle_errors
                .extend(geometry.wall_floor_angle_error_deg);
        }
    }

    /// `None` before the first image.
    pub fn finish(&self) -> Option<EvalSummary> {
        let depth = self.depth.mean()?;
        let (scale_ratio_median, scale_ratio_std) = metrics::ratio_statistics(&self.ratios)?;
        let mean = |values: &[f64]| {
            (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
        };
        Some(EvalSummary {
            depth,
            images: self.depth.count(),
            scale_ratio_median,
            scale_ratio_std,
            coverage: self.coverage_sum / self.ratios.len().max(1) as f64,
            flatness_rel: mean(&self.flatness),
            flatness_images: self.flatness.len(),
            wall_floor_angle_error_deg: mean(&self.angle_errors),
            wall_floor_angle_images: self.angle_errors.len(),
            classes: self.content.classes(),
            bands: self.content.bands(),
            edges: self.content.edges(),
        })
    }
}

/// Scores one image: z-depth maps, all slices row-major at the ray table's size, turned into
/// what `settings.selection` scores. `None` when no pixel can be evaluated.
pub fn evaluate_image(
    prediction_m: &[f32],
    ground_truth_m: &[f32],
    labels: Option<&[u16]>,
    rays: &RayTable,
    settings: &EvalSettings,
) -> Option<ImageResult> {
    let (mut prediction, mut ground_truth) = (prediction_m.to_vec(), ground_truth_m.to_vec());
    settings
        .selection
        .apply(&mut ground_truth, &mut prediction, rays);
    let scaled = metrics::scale_prediction(
        &prediction,
        &ground_truth,
        settings.max_depth_m,
        settings.scaling,
    )?;
    score_scaled(&scaled, &ground_truth, labels, rays, settings)
}

/// Scores an already scaled prediction ([`metrics::scale_prediction`]).
fn score_scaled(
    scaled: &metrics::ScaledPrediction,
    ground_truth_m: &[f32],
    labels: Option<&[u16]>,
    rays: &RayTable,
    settings: &EvalSettings,
) -> Option<ImageResult> {
    let depth = metrics::compute_errors(&scaled.depth_m, ground_truth_m)?;
    let content = content::image_content(
        &scaled.depth_m,
        ground_truth_m,
        labels,
        rays.width() as usize,
        settings.min_region_pixels,
        settings.min_edge_pixels,
    );
    let geometry = labels.map(|labels| {
        geometry::image_geometry(
            &scaled.depth_m,
            ground_truth_m,
            labels,
            settings.selection.point_rays(rays),
            settings.min_surface_pixels,
        )
    });
    Some(ImageResult {
        depth,
        scale_ratio: scaled.scale_ratio,
        valid_pixels: scaled.valid_pixels,
        coverage: scaled.valid_pixels as f64
            / scorable_pixels(ground_truth_m, settings).max(1) as f64,
        geometry,
        content,
    })
}

/// Pixels with ground truth to score: `0 < gt <= max_depth` (after the selection).
fn scorable_pixels(ground_truth_m: &[f32], settings: &EvalSettings) -> usize {
    ground_truth_m
        .iter()
        .filter(|&&gt| f64::from(gt) > 0.0 && f64::from(gt) <= settings.max_depth_m)
        .count()
}

/// Evaluates every pair and aggregates overall and per condition.
pub fn evaluate(pairs: &[SequencePair], settings: &EvalSettings) -> Result<EvalReport, EvalError> {
    if !(settings.max_depth_m.is_finite() && settings.max_depth_m > metrics::MIN_DEPTH_M) {
        return Err(EvalError::BadSetting {
            field: "max-depth",
            expected: "a finite depth in metres above 0.001",
            found: settings.max_depth_m.to_string(),
        });
    }
    let mut overall = SummaryBuilder::default();
    let mut conditions: BTreeMap<String, SummaryBuilder> = BTreeMap::new();
    let mut sequences: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    let mut skipped_images = 0;
    let mut unpaired_ground_truth = 0;
    if settings.pictures_every == 0 {
        return Err(EvalError::BadSetting {
            field: "pictures-every",
            expected: "at least 1",
            found: "0".to_owned(),
        });
    }
    for pair in pairs {
        let name = sequence_name(&pair.ground_truth);
        let counts = evaluate_sequence(pair, settings, |condition, image| {
            overall.add(image);
            let sequence = sequences.entry(name.clone()).or_default();
            sequence.0 += image.depth.abs_rel;
            sequence.1 += 1;
            if let Some(condition) = condition {
                conditions
                    .entry(condition.name().to_owned())
                    .or_default()
                    .add(image);
            }
        })?;
        skipped_images += counts.skipped_images;
        unpaired_ground_truth += counts.unpaired_ground_truth;
    }
    let Some(overall) = overall.finish() else {
        let (prediction, ground_truth) = pairs
            .first()
            .map(|pair| (pair.prediction.clone(), pair.ground_truth.clone()))
            .unwrap_or_default();
        return Err(EvalError::NothingToEvaluate {
            prediction,
            ground_truth,
            reason: "no paired frame has a pixel with 0 < ground truth <= max-depth",
        });
    };
    Ok(EvalReport {
        overall,
        scaling: settings.scaling.name(),
        depth_kind: settings.selection.depth_kind.name(),
        max_angle_deg: settings.selection.max_angle_deg,
        min_depth: settings.selection.min_depth_m,
        max_depth: settings.max_depth_m,
        min_surface_pixels: settings.min_surface_pixels,
        min_region_pixels: settings.min_region_pixels,
        min_edge_pixels: settings.min_edge_pixels,
        conditions: conditions
            .into_iter()
            .filter_map(|(name, builder)| builder.finish().map(|summary| (name, summary)))
            .collect(),
        sequences: sequences
            .into_iter()
            .map(|(name, (sum, images))| {
                let abs_rel = sum / images as f64;
                (name, SequenceSummary { abs_rel, images })
            })
            .collect(),
        skipped_images,
        unpaired_ground_truth,
    })
}

/// A sequence's name in the report: its ground-truth folder's name.
fn sequence_name(ground_truth: &Path) -> String {
    ground_truth
        .components()
        .next_back()
        .map_or_else(String::new, |c| {
            c.as_os_str().to_string_lossy().into_owned()
        })
}

/// What a sequence contributed besides its images.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SequenceCounts {
    pub skipped_images: usize,
    pub unpaired_ground_truth: usize,
}

/// Evaluates one pair, handing each image's result (with the dataset's condition) to `sink`.
pub fn evaluate_sequence(
    pair: &SequencePair,
    settings: &EvalSettings,
    mut sink: impl FnMut(Option<crate::synth::Condition>, &ImageResult),
) -> Result<SequenceCounts, EvalError> {
    let truth = GroundTruthCamera::open(&pair.ground_truth, &settings.camera)?;
    let prediction_dir = dataset::prediction_depth_folder(&pair.prediction);
    let predictions = dataset::list_depth_maps(&prediction_dir)?;
    if let Some((&timestamp_ns, path)) = predictions
        .iter()
        .find(|(timestamp_ns, _)| !truth.depth_maps.contains_key(timestamp_ns))
    {
        return Err(EvalError::MissingGroundTruth {
            prediction: path.clone(),
            timestamp_ns,
            expected: truth.dir.join("depth").join(format!("{timestamp_ns}.npy")),
        });
    }
    if predictions.is_empty() {
        return Err(EvalError::NothingToEvaluate {
            prediction: prediction_dir,
            ground_truth: pair.ground_truth.clone(),
            reason: "the prediction folder holds no <timestamp_ns>.npy",
        });
    }
    let size = (truth.rays.height() as usize, truth.rays.width() as usize);
    let sensor = truth.dir.join("sensor.yaml");
    let mut counts = SequenceCounts::default();
    let picture_dir = settings
        .pictures
        .as_ref()
        .map(|dir| dir.join(sequence_name(&pair.ground_truth)));
    let mut evaluated = 0usize;
    for (&timestamp_ns, truth_path) in &truth.depth_maps {
        let Some(prediction_path) = predictions.get(&timestamp_ns) else {
            counts.unpaired_ground_truth += 1;
            continue;
        };
        let mut ground_truth = read_depth(truth_path, size, &sensor)?;
        let mut prediction = read_depth(prediction_path, size, truth_path)?;
        settings
            .selection
            .apply(&mut ground_truth, &mut prediction, &truth.rays);
        let labels_path = truth.labels_path(timestamp_ns);
        let labels = if labels_path.is_file() {
            Some(dataset::read_labels(
                &labels_path,
                size.1,
                size.0,
                truth_path,
            )?)
        } else {
            None
        };
        let scored = metrics::scale_prediction(
            &prediction,
            &ground_truth,
            settings.max_depth_m,
            settings.scaling,
        )
        .and_then(|scaled| {
            let image = score_scaled(
                &scaled,
                &ground_truth,
                labels.as_deref(),
                &truth.rays,
                settings,
            )?;
            Some((scaled, image))
        });
        let Some((scaled, image)) = scored else {
            counts.skipped_images += 1;
            continue;
        };
        sink(truth.condition, &image);
        if let Some(dir) = &picture_dir {
            if evaluated.is_multiple_of(settings.pictures_every) {
                let frame = pictures::read_frame(
                    &truth.dir.join("data").join(format!("{timestamp_ns}.png")),
                    size.1,
                    size.0,
                );
                pictures::write(
                    &dir.join(format!("{timestamp_ns}.png")),
                    frame.as_deref(),
                    &ground_truth,
                    &scaled.depth_m,
                    size.1,
                )
                .map_err(EvalError::Picture)?;
            }
        }
        evaluated += 1;
    }
    Ok(counts)
}

/// Reads a `[height, width]` depth map and checks its size against `reference`'s.
fn read_depth(path: &Path, size: (usize, usize), reference: &Path) -> Result<Vec<f32>, EvalError> {
    let array = npy::read_f32_hw(path)?;
    let found = (array.height, array.width);
    if found != size {
        return Err(EvalError::SizeMismatch {
            path: path.to_owned(),
            expected: size,
            found,
            reference: reference.to_owned(),
        });
    }
    Ok(array.data)
}
