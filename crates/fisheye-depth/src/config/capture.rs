//! The `[capture]` section: how a failing source is tried again.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::ConfigError;
use crate::capture::retry::RetrySettings;

/// The `[capture]` section: how a failing source is tried again. After an error (an unreadable
/// replay frame, a lost V4L2 device) the next try waits `retry-initial-ms`, doubling per failure up
/// to `retry-max-ms`; the first frame that comes through starts the schedule over. A source is
/// retried for as long as the daemon runs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", default)]
pub struct RawCapture {
    pub retry_initial_ms: u64,
    pub retry_max_ms: u64,
}

impl Default for RawCapture {
    fn default() -> Self {
        let retry = RetrySettings::default();
        Self {
            retry_initial_ms: duration_ms(retry.initial),
            retry_max_ms: duration_ms(retry.max),
        }
    }
}

fn duration_ms(duration: std::time::Duration) -> u64 {
    u64::try_from(duration.as_millis()).unwrap_or(u64::MAX)
}

/// The longest wait `[capture]` allows between tries: a minute.
const MAX_RETRY_MS: u64 = 60_000;

pub(super) fn validate_capture(
    raw: &RawCapture,
    path: &Path,
) -> Result<RetrySettings, ConfigError> {
    let bad = super::field_error(path, "capture");
    if !(1..=MAX_RETRY_MS).contains(&raw.retry_initial_ms) {
        return Err(bad(
            "retry-initial-ms",
            "1 to 60000 milliseconds",
            raw.retry_initial_ms.to_string(),
        ));
    }
    if !(raw.retry_initial_ms..=MAX_RETRY_MS).contains(&raw.retry_max_ms) {
        return Err(bad(
            "retry-max-ms",
            "retry-initial-ms to 60000 milliseconds",
            raw.retry_max_ms.to_string(),
        ));
    }
    Ok(RetrySettings {
        initial: std::time::Duration::from_millis(raw.retry_initial_ms),
        max: std::time::Duration::from_millis(raw.retry_max_ms),
    })
}
