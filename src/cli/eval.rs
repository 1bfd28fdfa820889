//! `eval`: scores predicted depth (an `infer` output folder) against a `synth` dataset.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context as _};
use clap::Args;
use fisheye_depth::eval::{self, EvalReport, EvalSettings, EvalSummary, SequencePair};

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
    /// Camera folder of the datasets (mav0/<camera>).
    #[arg(long, default_value = "cam0")]
    pub camera: String,
    /// A labelled surface enters the geometry scores with at least this many evaluated pixels.
    #[arg(long, default_value_t = EvalSettings::default().min_surface_pixels)]
    pub min_surface_pixels: usize,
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
    };
    let report = eval::evaluate(&pairs, &settings).context("evaluation failed")?;
    print!("{}", table(&report));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text + "\n")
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
    let _ = writeln!(
        text,
        "scaling ratios | median {:.3} | std {:.3}   (max depth {} m; {} skipped, {} ground-truth frames without prediction)",
        report.overall.scale_ratio_median,
        report.overall.scale_ratio_std,
        report.max_depth,
        report.skipped_images,
        report.unpaired_ground_truth
    );
    text
}
