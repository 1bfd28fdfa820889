//! Checks a received header against the payload it came with. A header is data from another
//! process: no size in it is trusted, every product is checked for overflow, and a reader indexes
//! the payload only after the header passed.

use crate::headers::{
    Calibration, CloudHeader, DepthHeader, FrameHeader, PixelFormat, PointFormat, ScaleInfo,
};
use crate::{DepthKind, ScaleSource, WIRE_VERSION};

/// Largest width or height any message may claim; far above any camera, far below overflow.
pub const MAX_DIMENSION: u32 = 16_384;

/// Why a message was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WireError {
    #[error("{message}: wire version {found}, this build reads version {expected}")]
    Version {
        message: &'static str,
        expected: u32,
        found: u32,
    },
    #[error("{message}: unknown {field} value {found}")]
    UnknownEnum {
        message: &'static str,
        field: &'static str,
        found: u32,
    },
    #[error("{message}: {field} = {found} is outside 1..={max}")]
    Dimension {
        message: &'static str,
        field: &'static str,
        found: u32,
        max: u32,
    },
    #[error("{message}: {field} = {found} is inconsistent: {why}")]
    Inconsistent {
        message: &'static str,
        field: &'static str,
        found: u32,
        why: &'static str,
    },
    #[error("{message}: header implies {expected} payload elements, the sample holds {found}")]
    PayloadLength {
        message: &'static str,
        expected: usize,
        found: usize,
    },
}

/// A header that can be checked against the length of its payload.
pub trait Validate {
    /// `payload_len` counts slice elements: bytes for frames, `f32` values for depth and clouds.
    fn validate(&self, payload_len: usize) -> Result<(), WireError>;
}

/// Checks `header` against a payload of `payload_len` elements.
pub fn validate<H: Validate>(header: &H, payload_len: usize) -> Result<(), WireError> {
    header.validate(payload_len)
}

fn check_version(message: &'static str, found: u32) -> Result<(), WireError> {
    if found == WIRE_VERSION {
        Ok(())
    } else {
        Err(WireError::Version {
            message,
            expected: WIRE_VERSION,
            found,
        })
    }
}

fn check_dimension(
    message: &'static str,
    field: &'static str,
    found: u32,
) -> Result<(), WireError> {
    if (1..=MAX_DIMENSION).contains(&found) {
        Ok(())
    } else {
        Err(WireError::Dimension {
            message,
            field,
            found,
            max: MAX_DIMENSION,
        })
    }
}

fn check_len(message: &'static str, expected: usize, found: usize) -> Result<(), WireError> {
    if expected == found {
        Ok(())
    } else {
        Err(WireError::PayloadLength {
            message,
            expected,
            found,
        })
    }
}

impl Validate for FrameHeader {
    fn validate(&self, payload_len: usize) -> Result<(), WireError> {
        const MESSAGE: &str = "frame";
        check_version(MESSAGE, self.wire_version)?;
        let format = PixelFormat::from_wire(self.pixel_format).ok_or(WireError::UnknownEnum {
            message: MESSAGE,
            field: "pixel_format",
            found: self.pixel_format,
        })?;
        check_dimension(MESSAGE, "width", self.width)?;
        check_dimension(MESSAGE, "height", self.height)?;
        // Dimensions are capped, so these products fit a usize on every target we build for.
        let row_bytes = self.width as usize * format.bytes_per_pixel();
        if (self.stride_bytes as usize) < row_bytes || self.stride_bytes > 4 * MAX_DIMENSION {
            return Err(WireError::Inconsistent {
                message: MESSAGE,
                field: "stride_bytes",
                found: self.stride_bytes,
                why: "shorter than a row of pixels or beyond the dimension cap",
            });
        }
        check_len(
            MESSAGE,
            self.stride_bytes as usize * self.height as usize,
            payload_len,
        )
    }
}

impl Validate for DepthHeader {
    fn validate(&self, payload_len: usize) -> Result<(), WireError> {
        const MESSAGE: &str = "depth";
        check_version(MESSAGE, self.wire_version)?;
        check_depth_kind(MESSAGE, self.depth_kind)?;
        check_scale(MESSAGE, &self.scale)?;
        check_dimension(MESSAGE, "width", self.width)?;
        check_dimension(MESSAGE, "height", self.height)?;
        check_len(
            MESSAGE,
            self.width as usize * self.height as usize,
            payload_len,
        )
    }
}

fn check_depth_kind(message: &'static str, found: u32) -> Result<DepthKind, WireError> {
    DepthKind::from_wire(found).ok_or(WireError::UnknownEnum {
        message,
        field: "depth_kind",
        found,
    })
}

/// A known source and, for a metric one, a finite positive factor (a reader multiplies by it).
fn check_scale(message: &'static str, scale: &ScaleInfo) -> Result<(), WireError> {
    let source = ScaleSource::from_wire(scale.source).ok_or(WireError::UnknownEnum {
        message,
        field: "scale.source",
        found: scale.source,
    })?;
    if source != ScaleSource::None && !(scale.factor.is_finite() && scale.factor > 0.0) {
        return Err(WireError::Inconsistent {
            message,
            field: "scale.factor (bits)",
            found: scale.factor.to_bits(),
            why: "a metric scale must be finite and positive",
        });
    }
    Ok(())
}

impl Validate for CloudHeader {
    fn validate(&self, payload_len: usize) -> Result<(), WireError> {
        const MESSAGE: &str = "cloud";
        check_version(MESSAGE, self.wire_version)?;
        check_depth_kind(MESSAGE, self.depth_kind)?;
        check_scale(MESSAGE, &self.scale)?;
        let format = PointFormat::from_wire(self.point_format).ok_or(WireError::UnknownEnum {
            message: MESSAGE,
            field: "point_format",
            found: self.point_format,
        })?;
        check_dimension(MESSAGE, "width", self.width)?;
        check_dimension(MESSAGE, "height", self.height)?;
        check_dimension(MESSAGE, "stride", self.stride)?;
        check_dimension(MESSAGE, "columns", self.columns)?;
        check_dimension(MESSAGE, "rows", self.rows)?;
        if self.columns != self.width.div_ceil(self.stride) {
            return Err(WireError::Inconsistent {
                message: MESSAGE,
                field: "columns",
                found: self.columns,
                why: "must be ceil(width / stride)",
            });
        }
        if self.rows != self.height.div_ceil(self.stride) {
            return Err(WireError::Inconsistent {
                message: MESSAGE,
                field: "rows",
                found: self.rows,
                why: "must be ceil(height / stride)",
            });
        }
        check_len(
            MESSAGE,
            self.columns as usize * self.rows as usize * format.floats_per_point(),
            payload_len,
        )
    }
}

impl Calibration {
    /// Checks the version and the image size; the payload has a fixed size, so no length.
    pub fn validate(&self) -> Result<(), WireError> {
        const MESSAGE: &str = "calibration";
        check_version(MESSAGE, self.wire_version)?;
        check_dimension(MESSAGE, "width", self.width)?;
        check_dimension(MESSAGE, "height", self.height)
    }
}

impl FrameHeader {
    pub fn validate(&self, payload_len: usize) -> Result<(), WireError> {
        Validate::validate(self, payload_len)
    }
}

impl DepthHeader {
    pub fn validate(&self, payload_len: usize) -> Result<(), WireError> {
        Validate::validate(self, payload_len)
    }
}

impl CloudHeader {
    pub fn validate(&self, payload_len: usize) -> Result<(), WireError> {
        Validate::validate(self, payload_len)
    }

    /// The number of `f32` values of a cloud of `width x height` pixels decimated by `stride`.
    pub fn payload_len_for(width: u32, height: u32, stride: u32) -> usize {
        let stride = stride.max(1);
        width.div_ceil(stride) as usize * height.div_ceil(stride) as usize * 3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(width: u32, height: u32) -> FrameHeader {
        FrameHeader {
            width,
            height,
            stride_bytes: width,
            ..FrameHeader::default()
        }
    }

    #[test]
    fn a_consistent_frame_passes() {
        assert_eq!(frame(640, 400).validate(640 * 400), Ok(()));
    }

    #[test]
    fn a_frame_whose_size_disagrees_with_the_payload_is_refused() {
        let error = frame(640, 400)
            .validate(640 * 399)
            .expect_err("short payload");
        assert!(matches!(
            error,
            WireError::PayloadLength {
                expected: 256_000,
                found: 255_360,
                ..
            }
        ));
    }

    #[test]
    fn huge_sizes_are_refused_before_any_product() {
        let header = FrameHeader {
            stride_bytes: u32::MAX,
            ..frame(u32::MAX, u32::MAX)
        };
        assert!(matches!(
            header.validate(0),
            Err(WireError::Dimension { field: "width", .. })
        ));
        let header = FrameHeader {
            stride_bytes: u32::MAX,
            ..frame(640, 400)
        };
        assert!(matches!(
            header.validate(0),
            Err(WireError::Inconsistent {
                field: "stride_bytes",
                ..
            })
        ));
    }

    #[test]
    fn another_wire_version_reports_both_versions() {
        let header = FrameHeader {
            wire_version: 9,
            ..frame(4, 4)
        };
        assert_eq!(
            header.validate(16),
            Err(WireError::Version {
                message: "frame",
                expected: WIRE_VERSION,
                found: 9
            })
        );
    }

    #[test]
    fn depth_and_cloud_sizes_are_checked() {
        let depth = DepthHeader {
            width: 8,
            height: 4,
            ..DepthHeader::default()
        };
        assert_eq!(depth.validate(32), Ok(()));
        assert!(depth.validate(31).is_err());
        let unknown_kind = DepthHeader {
            depth_kind: 5,
            ..depth
        };
        assert!(matches!(
            unknown_kind.validate(32),
            Err(WireError::UnknownEnum { found: 5, .. })
        ));
        let mut unknown_scale = depth;
        unknown_scale.scale.source = 7;
        assert!(matches!(
            unknown_scale.validate(32),
            Err(WireError::UnknownEnum {
                field: "scale.source",
                found: 7,
                ..
            })
        ));
        let mut bad_factor = depth;
        bad_factor.scale.source = ScaleSource::Stereo as u32;
        bad_factor.scale.factor = f32::NAN;
        assert!(matches!(
            bad_factor.validate(32),
            Err(WireError::Inconsistent {
                field: "scale.factor (bits)",
                ..
            })
        ));
        bad_factor.scale.factor = 2.5;
        assert_eq!(bad_factor.validate(32), Ok(()));

        let cloud = CloudHeader {
            width: 9,
            height: 4,
            stride: 2,
            columns: 5,
            rows: 2,
            ..CloudHeader::default()
        };
        assert_eq!(CloudHeader::payload_len_for(9, 4, 2), 30);
        assert_eq!(cloud.validate(30), Ok(()));
        assert!(cloud.validate(29).is_err());
        let wrong_columns = CloudHeader {
            columns: 6,
            ..cloud
        };
        assert!(wrong_columns.validate(36).is_err());
    }

    #[test]
    fn calibration_checks_version_and_size() {
        let calibration = Calibration {
            width: 640,
            height: 400,
            ..Calibration::default()
        };
        assert_eq!(calibration.validate(), Ok(()));
        assert!(Calibration::default().validate().is_err());
    }
}
