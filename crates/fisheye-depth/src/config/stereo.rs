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
    /// Weigh the sweep's sample pixels so their depths are distributed like the whole view's.
    pub balance_depths: bool,
    /// A sample pixel of the sweep needs at least this intensity gradient (grey levels per
    /// pixel).
    pub min_gradient: f32,
}

impl Default for RawStereo {
    fn default() -> Self {
        let settings = PairSettings::default();
        Self {
            max_pair_gap_ms: settings.max_pair_gap_ns as f64 / 1e6,
            min_confidence: settings.filter.min_confidence,
            balance_depths: settings.sweep.balance_depths,
            min_gradient: settings.sweep.min_gradient,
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
    if !(raw.min_gradient.is_finite() && (0.0..=255.0).contains(&raw.min_gradient)) {
        return Err(bad(
            "min-gradient",
            "0 to 255 grey levels per pixel",
            raw.min_gradient.to_string(),
        ));
    }
    let settings = PairSettings {
        max_pair_gap_ns: (raw.max_pair_gap_ms * 1e6).round() as u64,
        sweep: SweepSettings {
            depth_kind,
            balance_depths: raw.balance_depths,
            min_gradient: raw.min_gradient,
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

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::config::Config;

    /// Two cameras of the built-in lens, cam1 at `cam1_pose` (TOML of `[camera.body-from-camera]`
    /// keys; empty: none), cam0 with partner `partner`.
    fn pair(partner: &str, cam1_pose: &str) -> String {
        let camera = |name: &str| {
            format!(
                "[[camera]]\nname = \"{name}\"\nwidth = 640\nheight = 400\nfx-px = 294.0\n\
                 fy-px = 294.0\ncx-px = 319.2\ncy-px = 200.4\n\
                 distortion = [-0.013, 0.0021, -0.0005, 0.00003]\n"
            )
        };
        let mut text = camera("cam0");
        text += "stereo-partner = \"";
        text += partner;
        text += "\"\n";
        text += "[camera.body-from-camera]\ntranslation-m = [0.0, 0.0, 0.0]\n\
                 rotation-wxyz = [1.0, 0.0, 0.0, 0.0]\n";
        text += &camera("cam1");
        if !cam1_pose.is_empty() {
            text += "[camera.body-from-camera]\n";
            text += cam1_pose;
        }
        text
    }

    const RIGHT: &str = "translation-m = [0.064, 0.0, 0.0]\nrotation-wxyz = [1.0, 0.0, 0.0, 0.0]\n";

    fn error(text: &str) -> String {
        Config::parse(text, Path::new("rig.toml"))
            .expect_err("refused")
            .to_string()
    }

    #[test]
    fn a_partner_is_another_camera_of_the_config() {
        let config = Config::parse(&pair("cam1", RIGHT), Path::new("rig.toml")).expect("valid");
        assert_eq!(config.stereo_partners, vec![Some(1), None]);
        assert_eq!(
            (config.stereo_group(0), config.stereo_group(1)),
            (Some(0), Some(0))
        );
        assert!(config.stereo.max_pair_gap_ns == 5_000_000);
        let message = error(&pair("cam7", RIGHT));
        assert!(
            message.contains("rig.toml")
                && message.contains("camera[0].stereo-partner")
                && message.contains("cam0, cam1"),
            "{message}"
        );
        let message = error(&pair("cam0", RIGHT));
        assert!(message.contains("another camera"), "{message}");
    }

    #[test]
    fn a_pair_without_an_extrinsic_or_overlap_is_refused_with_the_reason() {
        let message = error(&pair("cam1", ""));
        assert!(
            message.contains("body-from-camera") && message.contains("`cam1` has none"),
            "{message}"
        );
        // cam1 looking backwards: nothing of cam0's view reaches it.
        let backwards = "translation-m = [0.064, 0.0, 0.0]\nrotation-wxyz = [0.0, 0.0, 1.0, 0.0]\n";
        let message = error(&pair("cam1", backwards));
        assert!(
            message.contains("camera[0].stereo-partner") && message.contains("do not overlap"),
            "{message}"
        );
        // The same place: no baseline.
        let same = "translation-m = [0.0, 0.0, 0.0]\nrotation-wxyz = [1.0, 0.0, 0.0, 0.0]\n";
        let message = error(&pair("cam1", same));
        assert!(message.contains("baseline"), "{message}");
        let bad_gap = pair("cam1", RIGHT) + "[stereo]\nmax-pair-gap-ms = -1.0\n";
        assert!(error(&bad_gap).contains("stereo.max-pair-gap-ms"));
        let plain = pair("cam1", RIGHT) + "[stereo]\nbalance-depths = false\nmin-gradient = 6.5\n";
        let config = Config::parse(&plain, Path::new("rig.toml")).expect("valid");
        assert!(!config.stereo.sweep.balance_depths);
        assert!((config.stereo.sweep.min_gradient - 6.5).abs() < 1e-6);
        let bad_gradient = pair("cam1", RIGHT) + "[stereo]\nmin-gradient = -1.0\n";
        assert!(error(&bad_gradient).contains("stereo.min-gradient"));
    }
}
