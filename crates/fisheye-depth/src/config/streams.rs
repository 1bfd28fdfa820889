//! The `[streams]` section: the shared-memory services' sizes.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::ConfigError;
use crate::publish::StreamSettings;

/// The `[streams]` section: the shared-memory services. iceoryx2 preallocates every sample these
/// counts allow when a service is created; the daemon logs the resulting budget at start.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct RawStreams {
    /// Services are named `<prefix>/<camera>/<stream>`.
    pub prefix: String,
    /// Subscribers one stream accepts at once.
    pub max_subscribers: usize,
    /// Samples queued per subscriber; when full, the oldest is overwritten (latest wins).
    pub subscriber_buffer_size: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_max_borrowed_samples: usize,
    /// Frame, depth and cloud samples a late subscriber gets at once (0: none).
    pub history_size: usize,
    /// Processes that may open one service.
    pub max_nodes: usize,
    /// Point cloud decimation: one point every `cloud-stride` pixels in each direction.
    pub cloud_stride: u32,
}

impl Default for RawStreams {
    fn default() -> Self {
        let settings = StreamSettings::default();
        Self {
            prefix: settings.service_prefix,
            max_subscribers: settings.max_subscribers,
            subscriber_buffer_size: settings.subscriber_buffer_size,
            subscriber_max_borrowed_samples: settings.subscriber_max_borrowed_samples,
            history_size: settings.data_history_size,
            max_nodes: settings.max_nodes,
            cloud_stride: 1,
        }
    }
}

pub(super) fn validate_streams(
    raw: &RawStreams,
    path: &Path,
) -> Result<StreamSettings, ConfigError> {
    let bad = super::field_error(path, "streams");
    let valid_prefix = !raw.prefix.is_empty()
        && raw.prefix.len() <= 64
        && raw
            .prefix
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '/'));
    if !valid_prefix {
        return Err(bad(
            "prefix",
            "1 to 64 letters, digits, '_', '-' or '/'",
            format!("{:?}", raw.prefix),
        ));
    }
    for (field, value, range, expected) in [
        ("max-subscribers", raw.max_subscribers, 1..=64, "1 to 64"),
        // Up to 2 s of frames at 30 Hz, for recorders and tests that must lose nothing.
        (
            "subscriber-buffer-size",
            raw.subscriber_buffer_size,
            1..=64,
            "1 to 64",
        ),
        (
            "subscriber-max-borrowed-samples",
            raw.subscriber_max_borrowed_samples,
            1..=16,
            "1 to 16",
        ),
        ("history-size", raw.history_size, 0..=16, "0 to 16"),
        ("max-nodes", raw.max_nodes, 2..=64, "2 to 64"),
        ("cloud-stride", raw.cloud_stride as usize, 1..=64, "1 to 64"),
    ] {
        if !range.contains(&value) {
            return Err(bad(field, expected, value.to_string()));
        }
    }
    Ok(StreamSettings {
        service_prefix: raw.prefix.clone(),
        max_subscribers: raw.max_subscribers,
        subscriber_buffer_size: raw.subscriber_buffer_size,
        subscriber_max_borrowed_samples: raw.subscriber_max_borrowed_samples,
        data_history_size: raw.history_size,
        max_nodes: raw.max_nodes,
        ..StreamSettings::default()
    })
}
