//! `eval`: scores predicted depth (an `infer` output folder) against a `synth` dataset.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context as _};
use clap::Args;
use fisheye_depth::eval::content::RegionSummary;
use fisheye_depth::eval::{
    self, EvalReport, EvalSettings, EvalSummary, Scaling, Selection, SequencePair,
};
use fisheye_depth::infer::DepthKind;

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Prediction folder: an `infer` output (its depth/<timestamp_ns>.npy) or a folder of
    /// <timestamp_ns>.npy. Repeat it with --gt to evaluate several sequences (paired in order).
    #[arg(long, required = true)]
    pub pred: Vec<PathBuf>,
    /// Ground-truth dataset written by `synth` (holds mav0/ and dataset.toml).
    #[arg(long, required = true)]
    pub gt: Vec<PathBuf>,
    /// Ground truth beyond this depth (metres) is not evaluated; scaled predictions are clamped.
    #[arg(long, default_value_t = 20.0)]
    pub max_depth: f64,
    /// Write the report as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Score `range` (the distance along each pixel's ray: sane at any incidence angle) or `z`
    /// (along the optical axis, as the depth maps hold it; 0 at 90 degrees).
    #[arg(long, default_value = "range", value_parser = super::common::depth_kind_parser())]
    pub depth_kind: DepthKind,
    /// Score only the pixels whose ray is at most this far from the optical axis (degrees; the
    /// default, 180, keeps the whole lens).
    #[arg(long, default_value_t = Selection::default().max_angle_deg)]
    pub max_angle_deg: f64,
    /// Ground truth (of the scored kind) at or under this many metres is not scored, so no
    /// relative error divides by a depth near 0.
    #[arg(long, default_value_t = Selection::default().min_depth_m)]
    pub min_depth: f64,
    /// `median`: each prediction median-scaled against the truth (depth up to scale); `none`:
    /// scored as it is (metric depth; the median ratio is still reported).
    #[arg(long, value_enum, default_value_t = Scaling::Median)]
    pub scaling: Scaling,
    /// Camera folder of the datasets (mav0/<camera>).
    #[arg(long, default_value = "cam0")]
    pub camera: String,
    /// A labelled surface enters the geometry scores with at least this many evaluated pixels.
    #[arg(long, default_value_t = EvalSettings::default().min_surface_pixels)]
    pub min_surface_pixels: usize,
    /// A surface class or depth band enters an image's scores with at least this many pixels.
    #[arg(long, default_value_t = EvalSettings::default().min_region_pixels)]
    pub min_region_pixels: usize,
    /// An image enters the depth-edge scores with at least this many true edge pixels.
    #[arg(long, default_value_t = EvalSettings::default().min_edge_pixels)]
    pub min_edge_pixels: usize,
    /// Write DIR/<sequence>/<timestamp_ns>.png: frame | true | predicted inverse depth | abs_rel.
    #[arg(long, value_name = "DIR")]
    pub pictures: Option<PathBuf>,
    /// A picture of every Nth evaluated image of each sequence (N >= 1).
    #[arg(long, value_name = "N", default_value_t = EvalSettings::default().pictures_every)]
    pub pictures_every: usize,
}

pub fn run(args: &EvalArgs) -> anyhow::Result<ExitCode> {
    if args.pred.len() != args.gt.len() {
        bail!(
            "--pred is given {} times and --gt {} times: they pair up in order",
            args.pred.len(),
            args.gt.len()
        );
    }
    let pairs: Vec<SequencePair> = args
        .pred
        .iter()
        .zip(&args.gt)
        .map(|(prediction, ground_truth)| SequencePair {
            prediction: prediction.clone(),
            ground_truth: ground_truth.clone(),
        })
        .collect();
    let settings = EvalSettings {
        max_depth_m: args.max_depth,
        min_surface_pixels: args.min_surface_pixels,
        camera: args.camera.clone(),
        min_region_pixels: args.min_region_pixels,
        min_edge_pixels: args.min_edge_pixels,
        pictures: args.pictures.clone(),
        pictures_every: args.pictures_every,
        scaling: args.scaling,
        selection: Selection {
            depth_kind: args.depth_kind,
            max_angle_deg: args.max_angle_deg,
            min_depth_m: args.min_depth,
        },
    };
    if !(args.max_angle_deg > 0.0 && args.max_angle_deg <= 180.0) {
        bail!(
            "--max-angle-deg {}: expected degrees in (0, 180]",
            args.max_angle_deg
        );
    }
    if !(args.min_depth.is_finite() && args.min_depth >= 0.0) {
        bail!("--min-depth {}: expected metres >= 0", args.min_depth);
    }
    let report = eval::evaluate(&pairs, &settings).context("evaluation failed")?;
    print!("{}", table(&report));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        fisheye_depth::files::write_output(path, (text + "\n").as_bytes())
            .with_context(|| format!("{}: cannot write", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The human-readable report: one row overall and one per condition.
fn table(report: &EvalReport) -> String {
    let mut text = String::new();
    let _ = writeln!(
        text,
        "{:<14} {:>6} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>7} {:>10} {:>12}",
        "condition",
        "images",
        "abs_rel",
        "sq_rel",
        "rmse",
        "rmse_log",
        "a1",
        "a2",
        "a3",
        "flatness",
        "wall_floor_deg"
    );
    let mut row = |name: &str, summary: &EvalSummary| {
        let d = &summary.depth;
        let optional = |value: Option<f64>, digits: usize| {
            value.map_or_else(|| "-".to_owned(), |v| format!("{v:.digits$}"))
        };
        let _ = writeln!(
            text,
            "{name:<14} {:>6} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>7.4} {:>7.4} {:>7.4} {:>10} {:>12}",
            summary.images,
            d.abs_rel,
            d.sq_rel,
            d.rmse,
            d.rmse_log,
            d.a1,
            d.a2,
            d.a3,
            optional(summary.flatness_rel, 5),
            optional(summary.wall_floor_angle_error_deg, 3),
        );
    };
    row("all", &report.overall);
    for (name, summary) in &report.conditions {
        row(name, summary);
    }
    content_block(&mut text, report);
    let _ = writeln!(
        text,
        "scaling ratios | median {:.3} | std {:.3}   ({} scaling; coverage {:.3}; {} scored up to {} degrees, {} m < depth <= {} m; {} skipped, {} ground-truth frames without prediction)",
        report.overall.scale_ratio_median,
        report.overall.scale_ratio_std,
        report.scaling,
        report.overall.coverage,
        report.depth_kind,
        report.max_angle_deg,
        report.min_depth,
        report.max_depth,
        report.skipped_images,
        report.unpaired_ground_truth
    );
    text
}

/// The content scores: abs_rel per surface class and depth band, depth edges, worst sequence.
fn content_block(text: &mut String, report: &EvalReport) {
    let region = |r: &RegionSummary| {
        r.abs_rel
            .map_or_else(|| "-".to_owned(), |v| format!("{v:.4} ({})", r.images))
    };
    let optional = |v: Option<f64>, digits: usize| {
        v.map_or_else(|| "-".to_owned(), |v| format!("{v:.digits$}"))
    };
    let _ = writeln!(
        text,
        "{:<14} {:>15} {:>15} {:>15} {:>15} {:>15} {:>15} {:>8} {:>8} {:>7}",
        "abs_rel (n)",
        "room",
        "furniture",
        "body",
        "near <1m",
        "mid 1-3m",
        "far >3m",
        "edge_cmp",
        "edge_acc",
        "recall"
    );
    let mut row = |name: &str, s: &EvalSummary| {
        let _ = writeln!(
            text,
            "{name:<14} {:>15} {:>15} {:>15} {:>15} {:>15} {:>15} {:>8} {:>8} {:>7}",
            region(&s.classes.room),
            region(&s.classes.furniture),
            region(&s.classes.body),
            region(&s.bands.near),
            region(&s.bands.mid),
            region(&s.bands.far),
            optional(s.edges.completeness_px, 2),
            optional(s.edges.accuracy_px, 2),
            optional(s.edges.recall, 3),
        );
    };
    row("all", &report.overall);
    for (name, summary) in &report.conditions {
        row(name, summary);
    }
    if let Some((name, worst)) = report
        .sequences
        .iter()
        .max_by(|a, b| a.1.abs_rel.total_cmp(&b.1.abs_rel))
    {
        let _ = writeln!(
            text,
            "worst sequence: {name} abs_rel {:.4} ({} images) of {} sequences",
            worst.abs_rel,
            worst.images,
            report.sequences.len()
        );
    }
}
