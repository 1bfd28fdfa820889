//! What the V4L2 source is asked for (validated from the config's `[camera.source]` section or a
//! `--source /dev/videoN`), and the pure half of negotiation: picking a pixel format from what the
//! device lists and checking sizes and rates against its offers.

use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

use super::convert::{fourcc_text, PixelFormat};
use crate::capture::retry::RetrySettings;

/// Which device to open.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DeviceSelector {
    /// A device node, `/dev/videoN` (or a stable `/dev/v4l/by-id/...` link).
    Path(PathBuf),
    /// The first capture device whose card name (VIDIOC_QUERYCAP `card`) is this.
    Card(String),
    /// The first capture device on this bus (VIDIOC_QUERYCAP `bus_info`, e.g. `usb-0000:00:14.0-2`).
    BusInfo(String),
}

impl fmt::Display for DeviceSelector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Path(path) => write!(f, "{}", path.display()),
            Self::Card(card) => write!(f, "card `{card}`"),
            Self::BusInfo(bus) => write!(f, "bus `{bus}`"),
        }
    }
}

/// Which pixel format to ask for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FormatChoice {
    /// The first of [`PixelFormat::PREFERENCE`] the device offers.
    Auto,
    Only(PixelFormat),
}

/// How a V4L2 camera is opened and read. The frame size is not here: it is the camera's
/// calibration size.
#[derive(Clone, Debug, PartialEq)]
pub struct V4l2Settings {
    pub device: DeviceSelector,
    pub pixel_format: FormatChoice,
    /// `None`: whatever rate the driver runs at.
    pub frame_rate_hz: Option<f64>,
    /// Memory-mapped driver buffers (2..=32).
    pub buffer_count: u32,
    /// Manual exposure; `None` leaves the device's exposure (often automatic) alone.
    pub exposure_us: Option<f32>,
    /// Gain in the driver's units; `None` leaves it alone.
    pub gain: Option<f32>,
    /// How long a frame may take before the read fails (the stop flag is seen at least this often).
    pub frame_timeout: Duration,
    /// The waits between reconnection tries after the device is lost (`[capture]` retry).
    pub reconnect: RetrySettings,
}

pub const DEFAULT_BUFFER_COUNT: u32 = 4;
pub const BUFFER_COUNT_RANGE: std::ops::RangeInclusive<u32> = 2..=32;

impl V4l2Settings {
    /// The defaults for `device`: best gray format, the driver's rate, 4 buffers, controls alone.
    pub fn new(device: DeviceSelector) -> Self {
        Self {
            device,
            pixel_format: FormatChoice::Auto,
            frame_rate_hz: None,
            buffer_count: DEFAULT_BUFFER_COUNT,
            exposure_us: None,
            gain: None,
            frame_timeout: Duration::from_secs(2),
            reconnect: RetrySettings::default(),
        }
    }
}

/// Whether a source string names a V4L2 device node (`/dev/video2`, `/dev/v4l/by-id/...`).
pub fn is_device_path(spec: &str) -> bool {
    spec.starts_with("/dev/video") || spec.starts_with("/dev/v4l/")
}

/// The pixel format to use of those the device offers (`offered` in its listing order).
pub fn choose_format(choice: FormatChoice, offered: &[[u8; 4]]) -> Option<PixelFormat> {
    let offers = |format: PixelFormat| offered.contains(&format.fourcc());
    match choice {
        FormatChoice::Only(format) => offers(format).then_some(format),
        FormatChoice::Auto => PixelFormat::PREFERENCE.into_iter().find(|&f| offers(f)),
    }
}

/// The formats a device lists, for messages: `GREY, YUYV, MJPG`.
pub fn describe_formats(offered: &[[u8; 4]]) -> String {
    if offered.is_empty() {
        return "no formats".to_owned();
    }
    offered
        .iter()
        .map(|&code| fourcc_text(code))
        .collect::<Vec<_>>()
        .join(", ")
}

/// One entry of VIDIOC_ENUM_FRAMESIZES.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SizeOffer {
    Discrete {
        width: u32,
        height: u32,
    },
    /// Stepwise or continuous (step 1) ranges.
    Stepwise {
        min_width: u32,
        max_width: u32,
        step_width: u32,
        min_height: u32,
        max_height: u32,
        step_height: u32,
    },
}

impl SizeOffer {
    pub fn contains(&self, width: u32, height: u32) -> bool {
        let on_step = |value: u32, min: u32, max: u32, step: u32| {
            (min..=max).contains(&value) && (value - min).is_multiple_of(step.max(1))
        };
        match *self {
            Self::Discrete {
                width: w,
                height: h,
            } => w == width && h == height,
            Self::Stepwise {
                min_width,
                max_width,
                step_width,
                min_height,
                max_height,
                step_height,
            } => {
                on_step(width, min_width, max_width, step_width)
                    && on_step(height, min_height, max_height, step_height)
            }
        }
    }
}

impl fmt::Display for SizeOffer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Discrete { width, height } => write!(f, "{width}x{height}"),
            Self::Stepwise {
                min_width,
                max_width,
                step_width,
                min_height,
                max_height,
                step_height,
            } => write!(
                f,
                "{min_width}x{min_height}..{max_width}x{max_height} (step {step_width}x{step_height})"
            ),
        }
    }
}

/// One entry of VIDIOC_ENUM_FRAMEINTERVALS, as rates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RateOffer {
    Discrete { rate_hz: f64 },
    Range { min_hz: f64, max_hz: f64 },
}

impl RateOffer {
    /// From a frame interval of `numerator / denominator` seconds.
    pub fn rate_hz(numerator: u32, denominator: u32) -> f64 {
        if numerator == 0 {
            0.0
        } else {
            f64::from(denominator) / f64::from(numerator)
        }
    }
}

impl fmt::Display for RateOffer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Discrete { rate_hz } => write!(f, "{}", format_hz(rate_hz)),
            Self::Range { min_hz, max_hz } => {
                write!(f, "{}..{}", format_hz(min_hz), format_hz(max_hz))
            }
        }
    }
}

/// A rate without trailing zeros: `30`, `29.97`.
pub fn format_hz(rate_hz: f64) -> String {
    let text = format!("{rate_hz:.3}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    format!("{text} Hz")
}

pub fn describe_list<T: fmt::Display>(items: &[T], none: &str) -> String {
    if items.is_empty() {
        return none.to_owned();
    }
    items
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The frame interval (numerator, denominator in seconds) to ask for `rate_hz`, to a
/// thousandth of a hertz (29.97 Hz is 1000/29970 s).
pub fn interval_for_rate(rate_hz: f64) -> (u32, u32) {
    let denominator = (rate_hz * 1000.0).round().clamp(1.0, f64::from(u32::MAX)) as u32;
    (1000, denominator)
}

/// Whether the rate the driver chose is the one asked for (drivers round intervals).
pub fn rate_matches(wanted_hz: f64, chosen_hz: f64) -> bool {
    (chosen_hz - wanted_hz).abs() <= wanted_hz * 0.01
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_prefers_grey_then_deeper_gray_then_yuyv() {
        assert_eq!(
            choose_format(FormatChoice::Auto, &[*b"YUYV", *b"MJPG", *b"GREY"]),
            Some(PixelFormat::Grey)
        );
        assert_eq!(
            choose_format(FormatChoice::Auto, &[*b"YUYV", *b"Y16 "]),
            Some(PixelFormat::Y16)
        );
        assert_eq!(
            choose_format(FormatChoice::Auto, &[*b"YUYV", *b"MJPG"]),
            Some(PixelFormat::Yuyv)
        );
        assert_eq!(choose_format(FormatChoice::Auto, &[*b"MJPG"]), None);
        assert_eq!(
            choose_format(FormatChoice::Only(PixelFormat::Y10), &[*b"GREY"]),
            None
        );
        assert_eq!(describe_formats(&[*b"Y10 ", *b"MJPG"]), "Y10, MJPG");
    }

    #[test]
    fn size_offers_discrete_and_stepwise() {
        let discrete = SizeOffer::Discrete {
            width: 640,
            height: 400,
        };
        assert!(discrete.contains(640, 400));
        assert!(!discrete.contains(640, 480));
        let stepwise = SizeOffer::Stepwise {
            min_width: 16,
            max_width: 1920,
            step_width: 16,
            min_height: 16,
            max_height: 1080,
            step_height: 8,
        };
        assert!(stepwise.contains(640, 400));
        assert!(!stepwise.contains(650, 400));
        assert!(!stepwise.contains(640, 1088));
        assert_eq!(stepwise.to_string(), "16x16..1920x1080 (step 16x8)");
    }

    #[test]
    fn rates_and_intervals() {
        assert_eq!(interval_for_rate(30.0), (1000, 30_000));
        assert_eq!(interval_for_rate(29.97), (1000, 29_970));
        assert!((RateOffer::rate_hz(1, 30) - 30.0).abs() < 1e-12);
        assert!(RateOffer::rate_hz(0, 30).abs() < 1e-12);
        assert!(rate_matches(30.0, 29.97));
        assert!(!rate_matches(30.0, 25.0));
        assert_eq!(format_hz(30.0), "30 Hz");
        assert_eq!(format_hz(29.97), "29.97 Hz");
        assert_eq!(
            RateOffer::Range {
                min_hz: 1.0,
                max_hz: 60.0
            }
            .to_string(),
            "1 Hz..60 Hz"
        );
    }

    #[test]
    fn device_paths_are_recognised() {
        assert!(is_device_path("/dev/video2"));
        assert!(is_device_path("/dev/v4l/by-id/usb-cam-video-index0"));
        assert!(!is_device_path("synthetic"));
        assert!(!is_device_path("recordings/seq.mcap"));
    }
}
