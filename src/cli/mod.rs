//! Subcommands of the binary. Application code: errors are `anyhow` with context here only.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

mod bench;
mod bridge;
mod calib;
mod cloud;
mod common;
mod dataset_files;
mod devices;
mod echo;
mod eval;
mod gateway;
mod infer;
mod infer_stereo;
mod link;
mod record;
mod run;
mod source;
mod synth;
mod systemd;
mod teach;

#[derive(Debug, Parser)]
#[command(
    name = "fisheye-depth",
    version,
    about = "On-device streaming depth for fisheye cameras"
)]
pub struct Args {
    /// Log line format (the level comes from RUST_LOG, default `info`).
    #[arg(long, value_enum, default_value_t = LogFormat::Text, global = true)]
    pub log_format: LogFormat,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LogFormat {
    Text,
    Json,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Configuration files.
    #[command(subcommand)]
    Config(ConfigCommand),
    /// Calibration files.
    #[command(subcommand)]
    Calib(CalibCommand),
    /// Write a synthetic fisheye sequence with exact ground truth (ASL / EuRoC layout).
    Synth(synth::SynthArgs),
    /// Run a recording or the synthetic camera through the depth model and write the results.
    Infer(infer::InferArgs),
    /// Run a teacher ONNX (MiDaS / DPT) over any source and write a training dataset in the
    /// layout `synth` writes, with `teacher/<ts>.npy` maps (training/README.md).
    Teach(teach::TeachArgs),
    /// Turn a depth map (.npy) into a point cloud (.ply or organised .npy).
    Cloud(cloud::CloudArgs),
    /// The daemon: capture, depth and point clouds for every camera of the config, published
    /// over iceoryx2 shared memory until SIGINT or SIGTERM.
    Run(run::RunArgs),
    /// The capture half of the daemon alone: frames and calibration of every camera, for an
    /// `infer-worker` and other readers (a SLAM) in other processes.
    Capture(run::CaptureArgs),
    /// The inference half of the daemon alone: depth and clouds from the frames a `capture`
    /// process publishes.
    InferWorker(run::InferWorkerArgs),
    /// Serve the daemon's streams over the Foxglove WebSocket protocol (frames, depth, point
    /// clouds, calibration and transforms) for Foxglove's Image and 3D panels.
    Bridge(bridge::BridgeArgs),
    /// Republish the daemon's streams on Zenoh, off the host: the wire format under
    /// `<prefix>/<camera>/<stream>`, and ROS 2 topics as rmw_zenoh lays them out (a ROS 2 graph
    /// on another machine sees `/cam0/depth`).
    Gateway(gateway::GatewayArgs),
    /// Print a line per message of one stream (frame, depth, cloud, calibration) of a camera.
    Echo(echo::EchoArgs),
    /// Benchmark the whole pipeline on a replay or the synthetic camera: fps, per-stage
    /// p50/p95/p99, CPU time, peak RSS, shared memory and allocations per frame.
    Bench(bench::BenchArgs),
    /// Record the frames (and optionally depth) of running cameras into an MCAP file that
    /// `--source FILE.mcap` replays.
    Record(record::RecordArgs),
    /// Score predicted depth (an `infer` output) against a `synth` dataset: Monodepth2's
    /// median-scaled metrics, surface flatness and the wall-floor angle, per condition.
    Eval(eval::EvalArgs),
    /// List the V4L2 devices (path, card, bus, formats, sizes, rates).
    Devices,
}

#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Print the default configuration (the built-in synthetic camera) as TOML.
    PrintDefault,
    /// Validate a configuration file and print what it resolves to.
    Check { file: PathBuf },
}

#[derive(Debug, Subcommand)]
pub enum CalibCommand {
    /// Check a calibration file of any supported format: model, field of view, valid range,
    /// share of valid pixels and the worst round-trip error; exits non-zero when invalid.
    Check {
        file: PathBuf,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn init_logging(format: LogFormat) -> anyhow::Result<()> {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    // Colours only on a terminal: a journal or a log file gets plain text.
    let colour = std::io::IsTerminal::is_terminal(&std::io::stderr())
        && std::env::var_os("NO_COLOR").is_none();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(colour)
        .with_writer(std::io::stderr);
    let result = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
    result.map_err(|error| anyhow::anyhow!(error))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Command::Config(ConfigCommand::PrintDefault) => {
            print!("{}", fisheye_depth::config::Config::default_text());
            Ok(ExitCode::SUCCESS)
        }
        Command::Config(ConfigCommand::Check { file }) => calib::check_config(&file),
        Command::Calib(CalibCommand::Check { file, json }) => calib::check(&file, json),
        Command::Synth(args) => synth::run(&args),
        Command::Infer(args) => infer::run(&args),
        Command::Teach(args) => teach::run(&args),
        Command::Cloud(args) => cloud::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Capture(args) => run::capture(&args),
        Command::InferWorker(args) => run::infer_worker(&args),
        Command::Bridge(args) => bridge::run(&args),
        Command::Gateway(args) => gateway::run(&args),
        Command::Echo(args) => echo::run(&args),
        Command::Record(args) => record::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Devices => Ok(devices::run()),
    }
}
