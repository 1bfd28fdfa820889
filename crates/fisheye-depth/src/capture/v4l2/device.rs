//! The half of the V4L2 source that talks to the kernel through the `v4l` crate: finding a device
//! by path, card or bus, negotiating format, size and rate, applying controls, and memory-mapped
//! streaming. Everything that can be decided without a device lives in `convert` and `settings`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use v4l::buffer::{Flags as BufferFlags, Type as BufferType};
use v4l::capability::Flags as CapabilityFlags;
use v4l::control::{Control, Description as ControlDescription, Value as ControlValue};
use v4l::device::Device;
use v4l::format::{Format, FourCC};
use v4l::fraction::Fraction;
use v4l::frameinterval::FrameIntervalEnum;
use v4l::framesize::FrameSizeEnum;
use v4l::io::mmap::Stream;
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::video::capture::Parameters;
use v4l::video::Capture;

use super::convert::{convert_frame, fourcc_text, timeval_to_ns, FrameLayout, PixelFormat};
use super::error::V4l2Error;
use super::settings::{
    choose_format, describe_formats, describe_list, interval_for_rate, rate_matches,
    DeviceSelector, FormatChoice, RateOffer, SizeOffer, V4l2Settings,
};

// Control ids of linux/v4l2-controls.h.
const CID_EXPOSURE_AUTO: u32 = 0x009a_0901;
/// In units of 100 us.
const CID_EXPOSURE_ABSOLUTE: u32 = 0x009a_0902;
const CID_GAIN: u32 = 0x0098_0913;
const CID_ANALOGUE_GAIN: u32 = 0x009e_0903;
/// `V4L2_EXPOSURE_MANUAL` of the exposure-auto menu.
const EXPOSURE_MANUAL: i64 = 1;
const EXPOSURE_UNIT_US: f32 = 100.0;
const ENODEV: i32 = 19;

/// The device nodes `/dev/video*`, in numeric order.
pub fn device_nodes() -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir("/dev") else {
        return Vec::new();
    };
    let mut nodes: Vec<(u32, PathBuf)> = entries
        .filter_map(Result::ok)
        .filter_map(|entry| {
            let name = entry.file_name();
            let number = name.to_str()?.strip_prefix("video")?.parse().ok()?;
            Some((number, entry.path()))
        })
        .collect();
    nodes.sort();
    nodes.into_iter().map(|(_, path)| path).collect()
}

fn open_node(path: &Path) -> Result<Device, V4l2Error> {
    Device::with_path(path).map_err(|error| V4l2Error::from_io(path.to_owned(), "open", error))
}

/// Driver, card and bus of an open device, and whether it captures video by streaming.
struct Identity {
    driver: String,
    card: String,
    bus_info: String,
    streaming_capture: bool,
}

fn identify(device: &Device, path: &Path) -> Result<Identity, V4l2Error> {
    let caps = device
        .query_caps()
        .map_err(|error| V4l2Error::from_io(path.to_owned(), "VIDIOC_QUERYCAP", error))?;
    Ok(Identity {
        streaming_capture: caps
            .capabilities
            .contains(CapabilityFlags::VIDEO_CAPTURE | CapabilityFlags::STREAMING),
        driver: caps.driver,
        card: caps.card,
        bus_info: caps.bus,
    })
}

/// The node a selector names; a card or bus is searched among the capture devices (a UVC camera
/// also has a metadata node with the same card name, which is skipped).
fn resolve(selector: &DeviceSelector) -> Result<PathBuf, V4l2Error> {
    let wanted = match selector {
        DeviceSelector::Path(path) => return Ok(path.clone()),
        DeviceSelector::Card(card) => (Some(card.as_str()), None),
        DeviceSelector::BusInfo(bus) => (None, Some(bus.as_str())),
    };
    let mut found = Vec::new();
    for path in device_nodes() {
        let identity = match open_node(&path).and_then(|device| identify(&device, &path)) {
            Ok(identity) => identity,
            Err(error) => {
                found.push(format!(
                    "{} ({})",
                    path.display(),
                    crate::errors::chain(&error)
                ));
                continue;
            }
        };
        let matches = wanted.0.is_none_or(|card| card == identity.card)
            && wanted.1.is_none_or(|bus| bus == identity.bus_info);
        if matches && identity.streaming_capture {
            return Ok(path);
        }
        found.push(format!(
            "{} (card `{}`, bus `{}`)",
            path.display(),
            identity.card,
            identity.bus_info
        ));
    }
    Err(V4l2Error::NoMatch {
        selector: selector.to_string(),
        found: describe_list(&found, "no /dev/video* devices"),
    })
}

fn size_offers(device: &Device, fourcc: FourCC) -> Vec<SizeOffer> {
    let Ok(sizes) = device.enum_framesizes(fourcc) else {
        return Vec::new();
    };
    sizes
        .into_iter()
        .map(|size| match size.size {
            FrameSizeEnum::Discrete(d) => SizeOffer::Discrete {
                width: d.width,
                height: d.height,
            },
            FrameSizeEnum::Stepwise(s) => SizeOffer::Stepwise {
                min_width: s.min_width,
                max_width: s.max_width,
                step_width: s.step_width,
                min_height: s.min_height,
                max_height: s.max_height,
                step_height: s.step_height,
            },
        })
        .collect()
}

fn rate_offers(device: &Device, fourcc: FourCC, width: u32, height: u32) -> Vec<RateOffer> {
    let Ok(intervals) = device.enum_frameintervals(fourcc, width, height) else {
        return Vec::new();
    };
    intervals
        .into_iter()
        .map(|interval| match interval.interval {
            FrameIntervalEnum::Discrete(f) => RateOffer::Discrete {
                rate_hz: RateOffer::rate_hz(f.numerator, f.denominator),
            },
            // The longest interval is the lowest rate.
            FrameIntervalEnum::Stepwise(s) => RateOffer::Range {
                min_hz: RateOffer::rate_hz(s.max.numerator, s.max.denominator),
                max_hz: RateOffer::rate_hz(s.min.numerator, s.min.denominator),
            },
        })
        .collect()
}

/// A control the device offers: its id and range.
#[derive(Clone, Copy, Debug)]
struct ControlRange {
    id: u32,
    minimum: i64,
    maximum: i64,
    step: i64,
}

impl ControlRange {
    fn find(controls: &[ControlDescription], ids: &[u32]) -> Option<Self> {
        ids.iter().find_map(|&id| {
            controls.iter().find(|c| c.id == id).map(|c| Self {
                id,
                minimum: c.minimum,
                maximum: c.maximum,
                step: i64::try_from(c.step).unwrap_or(1).max(1),
            })
        })
    }

    /// The nearest value the control accepts.
    fn snap(&self, value: f64) -> i64 {
        let clamped = value
            .round()
            .clamp(self.minimum as f64, self.maximum as f64) as i64;
        self.minimum + (clamped - self.minimum) / self.step * self.step
    }
}

fn read_control(device: &Device, id: u32) -> Option<i64> {
    match device.control(id).ok()?.value {
        ControlValue::Integer(value) => Some(value),
        _ => None,
    }
}

fn set_control(
    device: &Device,
    path: &Path,
    control: &'static str,
    id: u32,
    value: i64,
) -> Result<(), V4l2Error> {
    device
        .set_control(Control {
            id,
            value: ControlValue::Integer(value),
        })
        .map_err(|source| V4l2Error::Control {
            path: path.to_owned(),
            control,
            value,
            source,
        })
}

/// Applies the configured exposure and gain where the device offers the controls (a warning
/// where it does not) and returns the controls to read them back from.
fn apply_controls(
    device: &Device,
    path: &Path,
    settings: &V4l2Settings,
) -> Result<(Option<ControlRange>, Option<ControlRange>), V4l2Error> {
    // A device without controls answers the enumeration with an error.
    let controls = device.query_controls().unwrap_or_default();
    let exposure = ControlRange::find(&controls, &[CID_EXPOSURE_ABSOLUTE]);
    let gain = ControlRange::find(&controls, &[CID_GAIN, CID_ANALOGUE_GAIN]);
    if let Some(exposure_us) = settings.exposure_us {
        if let Some(range) = exposure {
            if ControlRange::find(&controls, &[CID_EXPOSURE_AUTO]).is_some() {
                set_control(
                    device,
                    path,
                    "exposure_auto",
                    CID_EXPOSURE_AUTO,
                    EXPOSURE_MANUAL,
                )?;
            }
            let value = range.snap(f64::from(exposure_us / EXPOSURE_UNIT_US));
            set_control(device, path, "exposure_absolute", range.id, value)?;
        } else {
            tracing::warn!(
                device = %path.display(),
                "the device has no exposure_absolute control; exposure-us is not applied"
            );
        }
    }
    if let Some(gain_value) = settings.gain {
        if let Some(range) = gain {
            let value = range.snap(f64::from(gain_value));
            set_control(device, path, "gain", range.id, value)?;
        } else {
            tracing::warn!(
                device = %path.display(),
                "the device has no gain or analogue_gain control; gain is not applied"
            );
        }
    }
    Ok((exposure, gain))
}

/// An open, negotiated, streaming device.
pub(super) struct Opened {
    // An Option so that Drop can take it and stop it without the v4l crate's panic (see Drop).
    stream: Option<Stream<'static>>,
    device: Device,
    pub path: PathBuf,
    pub card: String,
    pub layout: FrameLayout,
    /// The frame interval the driver runs at, when it says.
    pub interval_ns: Option<u64>,
    exposure: Option<ControlRange>,
    gain: Option<ControlRange>,
    pub exposure_us: Option<f32>,
    pub gain_value: Option<f32>,
    frame_timeout: Duration,
}

/// What the source needs of an open device: [`Opened`] here, a scripted fake in the tests of the
/// reconnection logic.
pub(super) trait Camera: Send {
    /// Waits for the next frame and writes it, converted, into `pixels`.
    fn capture(&mut self, pixels: &mut [u8]) -> Result<Captured, V4l2Error>;
    /// Reads exposure and gain back from the device.
    fn refresh_controls(&mut self);
    /// The frame interval the driver runs at, when it says.
    fn interval_ns(&self) -> Option<u64>;
    fn exposure_us(&self) -> Option<f32>;
    fn gain(&self) -> Option<f32>;
}

impl Camera for Opened {
    fn capture(&mut self, pixels: &mut [u8]) -> Result<Captured, V4l2Error> {
        Opened::capture(self, pixels)
    }
    fn refresh_controls(&mut self) {
        Opened::refresh_controls(self);
    }
    fn interval_ns(&self) -> Option<u64> {
        self.interval_ns
    }
    fn exposure_us(&self) -> Option<f32> {
        self.exposure_us
    }
    fn gain(&self) -> Option<f32> {
        self.gain_value
    }
}

/// What the driver said about one captured frame.
#[derive(Clone, Copy, Debug)]
pub(super) struct Captured {
    /// CLOCK_MONOTONIC time of the frame when the driver stamps with that clock.
    pub timestamp_ns: Option<u64>,
    pub driver_sequence: u32,
}

impl Opened {
    /// Opens, negotiates `width` x `height` and starts memory-mapped streaming.
    // One straight sequence of the V4L2 set-up steps.
    #[allow(clippy::too_many_lines)]
    pub fn open(settings: &V4l2Settings, width: u32, height: u32) -> Result<Self, V4l2Error> {
        let path = resolve(&settings.device)?;
        let device = open_node(&path)?;
        let identity = identify(&device, &path)?;
        let card = identity.card;
        if !identity.streaming_capture {
            return Err(V4l2Error::NotCapture { path, card });
        }
        let io = |operation: &'static str| {
            let path = path.clone();
            move |error| V4l2Error::from_io(path, operation, error)
        };
        let offered: Vec<[u8; 4]> = device
            .enum_formats()
            .map_err(io("VIDIOC_ENUM_FMT"))?
            .iter()
            .map(|description| description.fourcc.repr)
            .collect();
        let Some(format) = choose_format(settings.pixel_format, &offered) else {
            let wanted = match settings.pixel_format {
                FormatChoice::Auto => "GREY, Y10, Y12, Y16 or YUYV".to_owned(),
                FormatChoice::Only(format) => format.to_string(),
            };
            return Err(V4l2Error::FormatNotOffered {
                path,
                card,
                wanted,
                offered: describe_formats(&offered),
            });
        };
        let fourcc = FourCC::new(&format.fourcc());
        let sizes = size_offers(&device, fourcc);
        let size_error = |path: PathBuf, card: String| V4l2Error::SizeNotOffered {
            path,
            card,
            format: format.to_string(),
            width,
            height,
            offered: describe_list(&sizes, "no size list (VIDIOC_ENUM_FRAMESIZES failed)"),
        };
        // Drivers without a size list are asked directly; the reply says what they took.
        if !sizes.is_empty() && !sizes.iter().any(|size| size.contains(width, height)) {
            return Err(size_error(path, card));
        }
        let applied = device
            .set_format(&Format::new(width, height, fourcc))
            .map_err(io("VIDIOC_S_FMT"))?;
        if applied.width != width || applied.height != height || applied.fourcc != fourcc {
            return Err(size_error(path, card));
        }
        let layout =
            FrameLayout::new(format, width, height, applied.stride as usize).map_err(|error| {
                V4l2Error::Frame {
                    path: path.clone(),
                    error,
                }
            })?;
        let interval = match settings.frame_rate_hz {
            Some(wanted_hz) => {
                let (numerator, denominator) = interval_for_rate(wanted_hz);
                let chosen = device
                    .set_params(&Parameters::new(Fraction::new(numerator, denominator)))
                    .map_err(io("VIDIOC_S_PARM"))?
                    .interval;
                let chosen_hz = RateOffer::rate_hz(chosen.numerator, chosen.denominator);
                if !rate_matches(wanted_hz, chosen_hz) {
                    let rates = rate_offers(&device, fourcc, width, height);
                    return Err(V4l2Error::RateNotOffered {
                        path,
                        card,
                        format: format.to_string(),
                        width,
                        height,
                        wanted_hz,
                        chosen_hz,
                        offered: describe_list(&rates, "no rate list"),
                    });
                }
                Some(chosen)
            }
            None => device.params().ok().map(|params| params.interval),
        };
        let interval_ns = interval
            .filter(|f| f.denominator > 0)
            .map(|f| u64::from(f.numerator) * 1_000_000_000 / u64::from(f.denominator));
        let (exposure, gain) = apply_controls(&device, &path, settings)?;
        let mut stream =
            Stream::with_buffers(&device, BufferType::VideoCapture, settings.buffer_count)
                .map_err(io("VIDIOC_REQBUFS / mmap"))?;
        stream.set_timeout(settings.frame_timeout);
        let mut opened = Self {
            stream: Some(stream),
            device,
            path,
            card,
            layout,
            interval_ns,
            exposure,
            gain,
            exposure_us: None,
            gain_value: None,
            frame_timeout: settings.frame_timeout,
        };
        opened.refresh_controls();
        tracing::info!(
            device = %opened.path.display(),
            card = %opened.card,
            format = %format,
            width,
            height,
            stride_bytes = opened.layout.stride_bytes,
            interval_ns = opened.interval_ns,
            buffers = settings.buffer_count,
            exposure_us = opened.exposure_us,
            gain = opened.gain_value,
            "V4L2 device streaming"
        );
        Ok(opened)
    }

    /// Reads the exposure and gain the device runs with now (automatic exposure changes them).
    pub fn refresh_controls(&mut self) {
        if let Some(range) = self.exposure {
            self.exposure_us = read_control(&self.device, range.id)
                .map(|value| value as f32 * EXPOSURE_UNIT_US)
                .or(self.exposure_us);
        }
        if let Some(range) = self.gain {
            self.gain_value = read_control(&self.device, range.id)
                .map(|value| value as f32)
                .or(self.gain_value);
        }
    }

    /// Waits for the next frame and copies it once, converted, into `pixels`.
    pub fn capture(&mut self, pixels: &mut [u8]) -> Result<Captured, V4l2Error> {
        let Some(stream) = self.stream.as_mut() else {
            return Err(V4l2Error::Io {
                path: self.path.clone(),
                operation: "capture",
                source: std::io::Error::from_raw_os_error(ENODEV),
            });
        };
        let (bytes, meta) = match stream.next() {
            Ok(frame) => frame,
            Err(error) if error.kind() == std::io::ErrorKind::TimedOut => {
                return Err(V4l2Error::Timeout {
                    path: self.path.clone(),
                    timeout_ms: self.timeout_ms(),
                })
            }
            Err(error) => {
                return Err(V4l2Error::from_io(
                    self.path.clone(),
                    "VIDIOC_QBUF / VIDIOC_DQBUF",
                    error,
                ))
            }
        };
        if meta.flags.contains(BufferFlags::ERROR) {
            return Err(V4l2Error::CorruptFrame {
                path: self.path.clone(),
                driver_sequence: meta.sequence,
            });
        }
        let used = match meta.bytesused as usize {
            0 => bytes.len(),
            used => used.min(bytes.len()),
        };
        convert_frame(&self.layout, &bytes[..used], pixels).map_err(|error| V4l2Error::Frame {
            path: self.path.clone(),
            error,
        })?;
        let monotonic =
            (meta.flags & BufferFlags::TIMESTAMP_MASK) == BufferFlags::TIMESTAMP_MONOTONIC;
        // time_t is i32 on 32-bit targets.
        #[allow(clippy::unnecessary_cast)]
        let timestamp_ns = monotonic
            .then(|| timeval_to_ns(meta.timestamp.sec as i64, meta.timestamp.usec as i64))
            .flatten();
        Ok(Captured {
            timestamp_ns,
            driver_sequence: meta.sequence,
        })
    }

    fn timeout_ms(&self) -> u64 {
        self.frame_timeout.as_millis() as u64
    }
}

impl Drop for Opened {
    fn drop(&mut self) {
        let Some(mut stream) = self.stream.take() else {
            return;
        };
        // The v4l stream panics in its Drop when VIDIOC_STREAMOFF fails with anything but
        // ENODEV; stop it here first and, if that fails otherwise (a driver in a bad state),
        // leak the buffers and descriptor rather than abort the daemon.
        match stream.stop() {
            Ok(()) => drop(stream),
            Err(error) if error.raw_os_error() == Some(ENODEV) => drop(stream),
            Err(error) => {
                tracing::warn!(device = %self.path.display(), error = %crate::errors::chain(&error), "VIDIOC_STREAMOFF failed; the device's buffers are left mapped");
                std::mem::forget(stream);
            }
        }
    }
}

/// One device as `fisheye-depth devices` shows it.
#[derive(Clone, Debug)]
pub struct DeviceInfo {
    pub path: PathBuf,
    pub driver: String,
    pub card: String,
    pub bus_info: String,
    /// Whether it captures video by streaming (metadata and output nodes do not).
    pub streaming_capture: bool,
    pub formats: Vec<FormatInfo>,
}

#[derive(Clone, Debug)]
pub struct FormatInfo {
    /// Four-character code, e.g. `GREY`.
    pub fourcc: String,
    pub description: String,
    /// Whether this source can read it (GREY, Y10, Y12, Y16, YUYV).
    pub usable: bool,
    pub sizes: Vec<SizeInfo>,
}

#[derive(Clone, Debug)]
pub struct SizeInfo {
    pub size: SizeOffer,
    /// Rates at this size (for a size range, at its largest size).
    pub rates: Vec<RateOffer>,
}

/// A device node and what could be learnt about it.
#[derive(Debug)]
pub struct DeviceListing {
    pub path: PathBuf,
    pub info: Result<DeviceInfo, V4l2Error>,
}

/// Every `/dev/video*` node with its card, bus, formats, sizes and rates.
pub fn list_devices() -> Vec<DeviceListing> {
    device_nodes()
        .into_iter()
        .map(|path| DeviceListing {
            info: describe_device(&path),
            path,
        })
        .collect()
}

fn describe_device(path: &Path) -> Result<DeviceInfo, V4l2Error> {
    let device = open_node(path)?;
    let identity = identify(&device, path)?;
    let formats = if identity.streaming_capture {
        device
            .enum_formats()
            .map_err(|error| V4l2Error::from_io(path.to_owned(), "VIDIOC_ENUM_FMT", error))?
            .into_iter()
            .map(|description| {
                let fourcc = description.fourcc;
                let sizes = size_offers(&device, fourcc)
                    .into_iter()
                    .map(|size| {
                        let (width, height) = match size {
                            SizeOffer::Discrete { width, height } => (width, height),
                            SizeOffer::Stepwise {
                                max_width,
                                max_height,
                                ..
                            } => (max_width, max_height),
                        };
                        SizeInfo {
                            size,
                            rates: rate_offers(&device, fourcc, width, height),
                        }
                    })
                    .collect();
                FormatInfo {
                    fourcc: fourcc_text(fourcc.repr),
                    description: description.description,
                    usable: PixelFormat::from_fourcc(fourcc.repr).is_some(),
                    sizes,
                }
            })
            .collect()
    } else {
        Vec::new()
    };
    Ok(DeviceInfo {
        path: path.to_owned(),
        driver: identity.driver,
        card: identity.card,
        bus_info: identity.bus_info,
        streaming_capture: identity.streaming_capture,
        formats,
    })
}
