//! The `[stereo]` section and each camera's `stereo-partner`: which cameras get a metric scale
//! from which partner (docs/stereo.md), and how frames pair up.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{ConfigError, RawCamera};
use crate::calibration::RigCamera;
use crate::stereo::{FilterSettings, PairSettings, StereoScale, SweepSettings};

/// The `[stereo]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct RawStereo {
    /// A partner frame pairs with a camera's frame when their source timestamps are at most this
    /// far apart; otherwise the frame keeps the last good scale, flagged stale.
    pub max_pair_gap_ms: f64,
    /// Measurements less sure than this (0..1) are not used.
    pub min_confidence: f64,
}

impl Default for RawStereo {
    fn default() -> Self {
        let settings = PairSettings::default();
        Self {
            max_pair_gap_ms: settings.max_pair_gap_ns as f64 / 1e6,
            min_confidence: settings.filter.min_confidence,
        }
    }
}

/// The validated section and, per camera in config order, the index of its partner.
pub(super) type Validated = (PairSettings, Vec<Option<usize>>);

pub(super) fn validate_stereo(
    raw: &RawStereo,
    raw_cameras: &[RawCamera],
    cameras: &[RigCamera],
    depth_kind: fisheye_depth_wire::DepthKind,
    path: &Path,
) -> Result<Validated, ConfigError> {
    let bad = super::field_error(path, "stereo");
    if !(raw.max_pair_gap_ms.is_finite() && (0.0..=1000.0).contains(&raw.max_pair_gap_ms)) {
        return Err(bad(
            "max-pair-gap-ms",
            "0 to 1000 milliseconds",
            raw.max_pair_gap_ms.to_string(),
        ));
    }
    if !(0.0..=1.0).contains(&raw.min_confidence) {
        return Err(bad(
            "min-confidence",
            "a number from 0 to 1",
            raw.min_confidence.to_string(),
        ));
    }
    let settings = PairSettings {
        max_pair_gap_ns: (raw.max_pair_gap_ms * 1e6).round() as u64,
        sweep: SweepSettings {
            depth_kind,
            ..SweepSettings::default()
        },
        filter: FilterSettings {
            min_confidence: raw.min_confidence,
            ..FilterSettings::default()
        },
    };
    let mut partners = Vec::with_capacity(cameras.len());
    for (index, (raw_camera, camera)) in raw_cameras.iter().zip(cameras).enumerate() {
        let Some(name) = &raw_camera.stereo_partner else {
            partners.push(None);
            continue;
        };
        let bad = super::field_error(path, format!("camera[{index}]"));
        let Some(partner) = cameras.iter().position(|c| &c.name == name) else {
            let names: Vec<_> = cameras.iter().map(|c| c.name.as_str()).collect();
            return Err(bad(
                "stereo-partner",
                "the name of another camera of this config",
                format!("`{name}`; the config has {}", names.join(", ")),
            ));
        };
        if partner == index {
            return Err(bad(
                "stereo-partner",
                "another camera than this one",
                format!("`{name}`"),
            ));
        }
        for (which, raw_pose) in [(index, raw_camera), (partner, &raw_cameras[partner])] {
            // A pose from the config or the calibration file; the identity filled in for a
            // missing one is no extrinsic.
            if raw_pose.body_from_camera.is_none() && raw_pose.calibration_file.is_none() {
                return Err(bad(
                    "stereo-partner",
                    "both cameras with `body-from-camera` (the extrinsic between them)",
                    format!("camera `{}` has none", cameras[which].name),
                ));
            }
        }
        StereoScale::for_pair(camera, &cameras[partner], settings.sweep).map_err(|error| {
            bad(
                "stereo-partner",
                "a partner whose view overlaps this camera's",
                format!("`{name}`: {error}"),
            )
        })?;
        partners.push(Some(partner));
    }
    Ok((settings, partners))
}
