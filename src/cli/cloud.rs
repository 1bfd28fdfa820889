//! `cloud`: any depth map (.npy) to a point cloud through a calibration.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use fisheye_depth::camera::RayTable;
use fisheye_depth::cloud::{cloud_size, unproject_depth};
use fisheye_depth::infer::DepthKind;
use fisheye_depth::{npy, output};

use super::common::cameras_of;

#[derive(Debug, Args)]
pub struct CloudArgs {
    /// Calibration file of any supported format, or a config file.
    #[arg(long)]
    pub calib: PathBuf,
    /// Depth map: float32 .npy of shape (height, width) in the camera's resolution.
    #[arg(long)]
    pub depth: PathBuf,
    /// Output: `.ply` (the valid points) or `.npy` (organised HxWx3 float32, NaN invalid).
    #[arg(long)]
    pub out: PathBuf,
    /// What the depth measures.
    #[arg(long, default_value = "z", value_parser = super::common::depth_kind_parser())]
    pub depth_kind: DepthKind,
    /// Keep every N-th pixel in each direction.
    #[arg(long, default_value_t = 1)]
    pub stride: u32,
    /// Which camera of the calibration (default: the first).
    #[arg(long)]
    pub camera: Option<String>,
}

pub fn run(args: &CloudArgs) -> anyhow::Result<ExitCode> {
    let (cameras, _) = cameras_of(&args.calib)?;
    let camera = match &args.camera {
        Some(name) => cameras
            .iter()
            .find(|c| &c.name == name)
            .with_context(|| format!("{}: no camera `{name}`", args.calib.display()))?,
        None => cameras
            .first()
            .with_context(|| format!("{}: holds no camera", args.calib.display()))?,
    };
    let depth = npy::read_f32_hw(&args.depth)?;
    let (width, height) = (camera.model.width(), camera.model.height());
    if (depth.width, depth.height) != (width as usize, height as usize) {
        bail!(
            "{}: depth map is {}x{} (width x height) but camera `{}` of {} is {width}x{height}",
            args.depth.display(),
            depth.width,
            depth.height,
            camera.name,
            args.calib.display()
        );
    }
    if args.stride == 0 {
        bail!("--stride must be at least 1");
    }
    let rays = RayTable::new(&camera.model);
    let kind = args.depth_kind;
    let (columns, rows) = cloud_size(width, height, args.stride);
    let mut points = vec![0.0f32; 3 * columns as usize * rows as usize];
    let valid = unproject_depth(&depth.data, &rays, kind, args.stride, &mut points)?;
    match args.out.extension().and_then(|e| e.to_str()) {
        Some("ply") => {
            output::write_ply(&args.out, &points, None)?;
        }
        Some("npy") => npy::write_f32_hw3(&args.out, rows as usize, columns as usize, &points)?,
        _ => bail!(
            "{}: expected an output ending in .ply or .npy",
            args.out.display()
        ),
    }
    println!(
        "{} valid points of {columns}x{rows} -> {}",
        valid,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
