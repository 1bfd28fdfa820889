//! What `bridge` and `gateway` send over a link off the glasses, and how much: compressed images
//! unless `--raw`, decimated clouds, and a rate limit per stream. The defaults keep one camera
//! near or below 10 MB/s (docs/PERFORMANCE.md, "Off the glasses").

use clap::{Args, ValueEnum};
use fisheye_depth::interop::compress::DEFAULT_JPEG_QUALITY;
use fisheye_depth::interop::rate::RateLimit;

/// How a link helper's threads compete with the daemon's for the cores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CpuPriority {
    /// The scheduler's normal policy: the helper takes its share of the cores.
    Normal,
    /// Linux's SCHED_IDLE: the helper runs only on cores the daemon leaves idle, so it never
    /// slows the daemon down; when the cores are short, it falls behind and drops messages
    /// (counted) instead.
    Idle,
}

impl CpuPriority {
    /// Applies the priority to the calling thread; threads it starts afterwards inherit it, so
    /// call it before any is started.
    pub fn apply(self) -> std::io::Result<()> {
        if self == Self::Normal {
            return Ok(());
        }
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: `param` is a valid sched_param for the call's duration; pid 0 is the caller.
        #[allow(unsafe_code)]
        let result = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &raw const param) };
        if result == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }

    /// [`apply`](Self::apply), warning (naming `helper`) when it cannot be set: the helper then
    /// runs at the normal priority.
    pub fn apply_or_warn(self, helper: &str) {
        if let Err(error) = self.apply() {
            tracing::warn!(%error, priority = ?self, "cannot set the {helper}'s CPU priority; it runs at the normal one");
        }
    }
}

/// A stream a rate limit applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LimitedStream {
    /// The camera's frames.
    Frame,
    /// The depth maps (and in the bridge their colour map).
    Depth,
    /// The point clouds.
    Cloud,
}

/// `--rate STREAM=HZ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamRate {
    pub stream: LimitedStream,
    pub hz: f64,
}

fn parse_rate(text: &str) -> Result<StreamRate, String> {
    let (stream, hz) = text
        .split_once('=')
        .ok_or_else(|| format!("`{text}`: expected STREAM=HZ, e.g. cloud=5"))?;
    let stream = LimitedStream::from_str(stream.trim(), true)
        .map_err(|_| format!("`{stream}`: not a stream (expected frame, depth or cloud)"))?;
    let hz: f64 = hz
        .trim()
        .parse()
        .map_err(|_| format!("`{hz}`: not a rate in Hz (0: every message)"))?;
    if !hz.is_finite() || hz < 0.0 {
        return Err(format!("`{hz}`: a rate is 0 (every message) or more Hz"));
    }
    Ok(StreamRate { stream, hz })
}

#[derive(Debug, Clone, Args)]
pub struct LinkArgs {
    /// Send frames and depth as raw images (mono8 and 32FC1) instead of JPEG and 16-bit PNG of
    /// millimetres: about 40 MB/s per camera at 30 Hz instead of about 6.
    #[arg(long)]
    pub raw: bool,
    /// JPEG quality of the frames (and of the bridge's colour-mapped depth), 1-100.
    #[arg(long, default_value_t = DEFAULT_JPEG_QUALITY, value_parser = clap::value_parser!(u8).range(1..=100))]
    pub jpeg_quality: u8,
    /// Keep every N-th point of the clouds in both directions (1: all; the default 4 keeps a
    /// 640x400 cloud at 16,000 points, 256 KB a message instead of 4 MB).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub cloud_every: u32,
    /// At most HZ messages a second of a stream (frame, depth or cloud; 0: every message), on
    /// top of the command's defaults; repeat for several.
    #[arg(long = "rate", value_name = "STREAM=HZ", value_parser = parse_rate)]
    pub rates: Vec<StreamRate>,
}

/// The rate limits of one camera's streams.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub frame: RateLimit,
    pub depth: RateLimit,
    pub cloud: RateLimit,
}

impl LinkArgs {
    /// The limits of one camera: `defaults` (frame, depth, cloud in Hz) with `--rate` over them.
    pub fn limits(&self, defaults: [f64; 3]) -> Limits {
        let [mut frame, mut depth, mut cloud] = defaults;
        for rate in &self.rates {
            match rate.stream {
                LimitedStream::Frame => frame = rate.hz,
                LimitedStream::Depth => depth = rate.hz,
                LimitedStream::Cloud => cloud = rate.hz,
            }
        }
        Limits {
            frame: RateLimit::new(frame),
            depth: RateLimit::new(depth),
            cloud: RateLimit::new(cloud),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_parse_and_bad_ones_say_what_is_expected() {
        assert_eq!(
            parse_rate("cloud=5"),
            Ok(StreamRate {
                stream: LimitedStream::Cloud,
                hz: 5.0
            })
        );
        assert_eq!(parse_rate(" Depth = 0 ").map(|r| r.hz), Ok(0.0));
        assert!(parse_rate("cloud")
            .expect_err("refused")
            .contains("STREAM=HZ"));
        assert!(parse_rate("points=5")
            .expect_err("refused")
            .contains("frame, depth or cloud"));
        assert!(parse_rate("cloud=fast")
            .expect_err("refused")
            .contains("not a rate"));
        assert!(parse_rate("cloud=-1")
            .expect_err("refused")
            .contains("0 (every message) or more"));
        assert!(parse_rate("cloud=inf").is_err());
    }
}
