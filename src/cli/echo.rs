//! `echo`: print a line per message of one stream of one camera.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use fisheye_depth::pipeline::monotonic_ns;
use fisheye_depth_client::{
    CalibrationStream, Client, CloudStream, DepthStream, FrameStream, Message,
};

#[derive(Debug, Args)]
pub struct EchoArgs {
    /// Camera name (`cam0`, ...).
    pub camera: String,
    #[arg(value_enum)]
    pub stream: StreamArg,
    /// Service-name prefix.
    #[arg(long, default_value = fisheye_depth_wire::SERVICE_PREFIX)]
    pub prefix: String,
    /// Exit after this many messages.
    #[arg(long)]
    pub count: Option<u64>,
    /// Exit when no message came for this many seconds (default: wait forever).
    #[arg(long)]
    pub idle_timeout_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum StreamArg {
    Frame,
    Depth,
    Cloud,
    Calibration,
}

fn median_finite(values: &[f32], scratch: &mut Vec<f32>) -> (f32, f32) {
    scratch.clear();
    scratch.extend(values.iter().copied().filter(|v| v.is_finite()));
    if scratch.is_empty() {
        return (f32::NAN, f32::NAN);
    }
    let min = scratch.iter().copied().fold(f32::INFINITY, f32::min);
    let middle = scratch.len() / 2;
    let (_, median, _) = scratch.select_nth_unstable_by(middle, f32::total_cmp);
    (min, *median)
}

pub fn run(args: &EchoArgs) -> anyhow::Result<ExitCode> {
    let client = Client::new(&args.prefix)?;
    let idle = args.idle_timeout_s.map(Duration::from_secs_f64);
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut scratch = Vec::new();
    let mut received = 0u64;
    let mut last_message = Instant::now();
    macro_rules! pump {
        ($subscriber:expr, $line:expr) => {{
            let mut subscriber = $subscriber;
            loop {
                if args.count.is_some_and(|n| received >= n) {
                    break;
                }
                if idle.is_some_and(|idle| last_message.elapsed() >= idle) {
                    break;
                }
                let Some(message) = subscriber.recv(Duration::from_millis(100))? else {
                    continue;
                };
                last_message = Instant::now();
                received += 1;
                let line = $line(&message, subscriber.stats().lost, &mut scratch);
                // A closed pipe (`| head`) ends the echo quietly.
                if writeln!(out, "{line}").is_err() {
                    return Ok(ExitCode::SUCCESS);
                }
            }
        }};
    }
    let age_ms = |capture_ns: u64| monotonic_ns().saturating_sub(capture_ns) as f64 / 1e6;
    match args.stream {
        StreamArg::Frame => pump!(
            client.frames(&args.camera)?,
            |m: &Message<FrameStream>, lost, _: &mut Vec<f32>| {
                let h = m.header();
                format!(
                    "frame seq {} age {:.2} ms {}x{} {} bytes drops {lost}",
                    h.sequence,
                    age_ms(h.capture_timestamp_monotonic_ns),
                    h.width,
                    h.height,
                    m.data().len()
                )
            }
        ),
        StreamArg::Depth => pump!(
            client.depth(&args.camera)?,
            |m: &Message<DepthStream>, lost, scratch: &mut Vec<f32>| {
                let h = m.header();
                let (min, median) = median_finite(m.data(), scratch);
                format!(
                "depth seq {} frame {} age {:.2} ms {}x{} min {min:.3} median {median:.3} model {} drops {lost}",
                h.sequence,
                h.frame_sequence,
                age_ms(h.capture_timestamp_monotonic_ns),
                h.width,
                h.height,
                h.model_id()
            )
            }
        ),
        StreamArg::Cloud => pump!(
            client.cloud(&args.camera)?,
            |m: &Message<CloudStream>, lost, _: &mut Vec<f32>| {
                let h = m.header();
                let valid = m
                    .data()
                    .chunks_exact(3)
                    .filter(|p| p[2].is_finite())
                    .count();
                format!(
                    "cloud seq {} frame {} age {:.2} ms {}x{} points, {valid} valid, drops {lost}",
                    h.sequence,
                    h.frame_sequence,
                    age_ms(h.capture_timestamp_monotonic_ns),
                    h.columns,
                    h.rows
                )
            }
        ),
        StreamArg::Calibration => pump!(
            client.calibration(&args.camera)?,
            |m: &Message<CalibrationStream>, _lost: u64, _: &mut Vec<f32>| {
                let c = m.data();
                format!(
                "calibration {} {}x{} fx {:.3} fy {:.3} cx {:.3} cy {:.3} k {:?} theta_max {:.1} deg",
                c.camera_name(),
                c.width,
                c.height,
                c.fx_px,
                c.fy_px,
                c.cx_px,
                c.cy_px,
                c.k,
                c.theta_max_rad.to_degrees()
            )
            }
        ),
    }
    Ok(ExitCode::SUCCESS)
}
