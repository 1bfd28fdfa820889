//! `calib check` and `config check`.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use fisheye_depth::calibration::{report::CameraReport, RigCamera};
use fisheye_depth::config::Config;

use super::common::cameras_of;

/// A round trip worse than this means the model does not invert itself: report it as a failure.
const ROUND_TRIP_LIMIT_PX: f64 = 1e-6;

/// `calib check`: a calibration file, or the cameras of a config.
pub fn check(file: &Path, json: bool) -> anyhow::Result<ExitCode> {
    let (cameras, format) = cameras_of(file)?;
    print_cameras(&cameras, format, file, json)
}

pub fn check_config(file: &Path) -> anyhow::Result<ExitCode> {
    let config = Config::load(file).context("invalid config")?;
    print_cameras(&config.cameras, "fisheye-depth config", file, false)
}

fn print_cameras(
    cameras: &[RigCamera],
    format: &str,
    file: &Path,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let mut all_good = true;
    let mut reports = Vec::with_capacity(cameras.len());
    for camera in cameras {
        let report = CameraReport::compute(&camera.model);
        all_good &= report.worst_round_trip_px <= ROUND_TRIP_LIMIT_PX;
        reports.push((camera, report));
    }
    if json {
        let values: Vec<_> = reports
            .iter()
            .map(|(camera, report)| {
                serde_json::json!({
                    "name": camera.name,
                    "model": "kannala-brandt",
                    "params": camera.model.params(),
                    "report": report,
                })
            })
            .collect();
        let document = serde_json::json!({
            "file": file.display().to_string(),
            "format": format,
            "cameras": values,
        });
        println!("{}", serde_json::to_string_pretty(&document)?);
    } else {
        println!("{}: {format}, {} camera(s)", file.display(), cameras.len());
        for (camera, report) in &reports {
            let p = camera.model.params();
            println!("  {}: Kannala-Brandt {}x{}", camera.name, p.width, p.height);
            println!(
                "    fx {:.4} fy {:.4} cx {:.4} cy {:.4} k [{:.7}, {:.7}, {:.7}, {:.7}]",
                p.fx, p.fy, p.cx, p.cy, p.k[0], p.k[1], p.k[2], p.k[3]
            );
            println!(
                "    field of view: {:.1} deg horizontal, {:.1} vertical, {:.1} diagonal",
                report.horizontal_fov_deg, report.vertical_fov_deg, report.diagonal_fov_deg
            );
            let limit = if report.folds {
                "the polynomial folds there"
            } else {
                "the 180-degree limit"
            };
            println!(
                "    valid theta: 0 to {:.2} deg ({limit})",
                report.theta_max_deg
            );
            println!(
                "    valid pixels: {:.2}%",
                100.0 * report.valid_pixel_fraction
            );
            println!(
                "    worst project(unproject(p)) error: {:.3e} px at ({}, {})",
                report.worst_round_trip_px,
                report.worst_round_trip_pixel[0],
                report.worst_round_trip_pixel[1]
            );
            if let Some(pose) = camera.body_from_camera {
                let t = pose.translation;
                println!(
                    "    body_from_camera translation: [{:.4}, {:.4}, {:.4}] m",
                    t.x, t.y, t.z
                );
            }
        }
    }
    if all_good {
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "fisheye-depth: a camera's round trip exceeds {ROUND_TRIP_LIMIT_PX:e} px: the calibration cannot be used"
        );
        Ok(ExitCode::FAILURE)
    }
}
