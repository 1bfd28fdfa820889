//! `echo`: print a line per message of one stream of one camera.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use fisheye_depth::pipeline::monotonic_ns;
use fisheye_depth_wire::{ScaleInfo, ScaleSource};

use super::common::skip_invalid;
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
    /// Print one JSON object per message (the same fields, for scripts) instead of a line of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum StreamArg {
    Frame,
    Depth,
    Cloud,
    Calibration,
}

/// A JSON number, or null for NaN (JSON has no NaN).
fn finite_or_null(value: f32) -> serde_json::Value {
    if value.is_finite() {
        serde_json::Value::from(value)
    } else {
        serde_json::Value::Null
    }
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
                let Some(message) = skip_invalid(subscriber.recv(Duration::from_millis(100)))?
                else {
                    continue;
                };
                last_message = Instant::now();
                received += 1;
                let line = $line(&message, subscriber.stats().lost, &mut scratch, args.json);
                // A closed pipe (`| head`) ends the echo quietly.
                if writeln!(out, "{line}").is_err() {
                    return Ok(ExitCode::SUCCESS);
                }
            }
        }};
    }
    match args.stream {
        StreamArg::Frame => pump!(client.frames(&args.camera)?, frame_line),
        StreamArg::Depth => pump!(client.depth(&args.camera)?, depth_line),
        StreamArg::Cloud => pump!(client.cloud(&args.camera)?, cloud_line),
        StreamArg::Calibration => pump!(client.calibration(&args.camera)?, calibration_line),
    }
    Ok(ExitCode::SUCCESS)
}

/// Milliseconds since a capture stamp.
fn age_ms(capture_ns: u64) -> f64 {
    monotonic_ns().saturating_sub(capture_ns) as f64 / 1e6
}

/// The text line, or the JSON object, of one frame message.
fn frame_line(
    m: &Message<FrameStream>,
    lost: u64,
    _scratch: &mut Vec<f32>,
    as_json: bool,
) -> String {
    let h = m.header();
    let age = age_ms(h.capture_timestamp_monotonic_ns);
    if as_json {
        return serde_json::json!({
            "stream": "frame", "sequence": h.sequence, "age_ms": age,
            "capture_timestamp_monotonic_ns": h.capture_timestamp_monotonic_ns,
            "capture_timestamp_realtime_ns": h.capture_timestamp_realtime_ns,
            "source_timestamp_ns": h.source_timestamp_ns,
            "width": h.width, "height": h.height, "bytes": m.data().len(),
            "exposure_us": h.exposure_us, "lost": lost,
        })
        .to_string();
    }
    format!(
        "frame seq {} age {age:.2} ms {}x{} {} bytes drops {lost}",
        h.sequence,
        h.width,
        h.height,
        m.data().len()
    )
}

/// The text line, or the JSON object, of one depth message.
fn depth_line(
    m: &Message<DepthStream>,
    lost: u64,
    scratch: &mut Vec<f32>,
    as_json: bool,
) -> String {
    let h = m.header();
    let (min, median) = median_finite(m.data(), scratch);
    let age = age_ms(h.capture_timestamp_monotonic_ns);
    if as_json {
        return serde_json::json!({
            "stream": "depth", "sequence": h.sequence, "frame_sequence": h.frame_sequence,
            "age_ms": age,
            "capture_timestamp_monotonic_ns": h.capture_timestamp_monotonic_ns,
            "capture_timestamp_realtime_ns": h.capture_timestamp_realtime_ns,
            "source_timestamp_ns": h.source_timestamp_ns,
            "width": h.width, "height": h.height,
            "min": finite_or_null(min), "median": finite_or_null(median),
            "model": h.model_id(), "inference_ns": h.inference_ns, "lost": lost,
            "non_finite_outputs": h.non_finite_outputs,
            "scale_units_per_m": h.scale_units_per_m, "scale": scale_json(&h.scale),
        })
        .to_string();
    }
    format!(
        "depth seq {} frame {} age {age:.2} ms {}x{} min {min:.3} median {median:.3} {} model {} drops {lost} non-finite {}",
        h.sequence,
        h.frame_sequence,
        h.width,
        h.height,
        scale_text(&h.scale),
        h.model_id(),
        h.non_finite_outputs
    )
}

/// The scale as a JSON object.
fn scale_json(scale: &ScaleInfo) -> serde_json::Value {
    serde_json::json!({
        "source": scale.source().map_or("unknown", ScaleSource::name),
        "stale": scale.is_stale(), "factor": scale.factor, "confidence": scale.confidence,
        "log_sigma": scale.log_sigma, "points": scale.points, "age_ms": scale.age_ns as f64 / 1e6,
    })
}

/// `metric (stereo x2.513 conf 0.31 from 412 points)`, `relative` without a scale; `stale
/// 120 ms` when the factor is carried over.
fn scale_text(scale: &ScaleInfo) -> String {
    match scale.source() {
        Some(ScaleSource::None) => "relative".to_owned(),
        Some(source) => {
            let stale = if scale.is_stale() {
                format!(" stale {:.0} ms", scale.age_ns as f64 / 1e6)
            } else {
                String::new()
            };
            format!(
                "metric ({} x{:.3} conf {:.2} from {} points{stale})",
                source.name(),
                scale.factor,
                scale.confidence,
                scale.points
            )
        }
        None => format!("scale source {}", scale.source),
    }
}

/// The text line, or the JSON object, of one cloud message.
fn cloud_line(
    m: &Message<CloudStream>,
    lost: u64,
    _scratch: &mut Vec<f32>,
    as_json: bool,
) -> String {
    let h = m.header();
    let valid = m
        .data()
        .chunks_exact(3)
        .filter(|p| p[2].is_finite())
        .count();
    let age = age_ms(h.capture_timestamp_monotonic_ns);
    if as_json {
        return serde_json::json!({
            "stream": "cloud", "sequence": h.sequence, "frame_sequence": h.frame_sequence,
            "age_ms": age, "columns": h.columns, "rows": h.rows, "stride": h.stride,
            "valid": valid, "lost": lost,
            "scale_units_per_m": h.scale_units_per_m, "scale": scale_json(&h.scale),
        })
        .to_string();
    }
    format!(
        "cloud seq {} frame {} age {age:.2} ms {}x{} points, {valid} valid, {}, drops {lost}",
        h.sequence,
        h.frame_sequence,
        h.columns,
        h.rows,
        scale_text(&h.scale)
    )
}

/// The text line, or the JSON object, of one calibration message.
fn calibration_line(
    m: &Message<CalibrationStream>,
    _lost: u64,
    _scratch: &mut Vec<f32>,
    as_json: bool,
) -> String {
    let c = m.data();
    if as_json {
        return serde_json::json!({
            "stream": "calibration", "camera": c.camera_name(),
            "width": c.width, "height": c.height,
            "fx_px": c.fx_px, "fy_px": c.fy_px, "cx_px": c.cx_px, "cy_px": c.cy_px,
            "k": c.k, "theta_max_rad": c.theta_max_rad,
            "body_from_camera": c.body_from_camera,
        })
        .to_string();
    }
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
