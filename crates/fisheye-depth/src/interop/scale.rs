//! The metric scale of a depth map (the wire's `ScaleInfo`) as a JSON message beside the depth
//! image, `/<camera>/depth_scale`: viewers and recordings carry what the depth numbers are (a
//! Foxglove plot of `factor`, a script reading the recording). JSON with a JSON Schema, as
//! Foxglove reads custom messages.

use fisheye_depth_wire::{ScaleInfo, ScaleSource};

/// The schema's name.
pub const SCALE_SCHEMA_NAME: &str = "fisheye_depth.DepthScale";

/// The message's JSON Schema.
pub const SCALE_JSON_SCHEMA: &str = r#"{
  "title": "fisheye_depth.DepthScale",
  "description": "The metric scale of a depth map (docs/wire.md, ScaleInfo)",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
    "frame_id": {"type": "string"},
    "frame_sequence": {"type": "integer"},
    "source": {"type": "string", "enum": ["none", "stereo", "unknown"]},
    "metric": {"type": "boolean"},
    "stale": {"type": "boolean"},
    "factor": {"type": "number", "description": "metric depth = factor x the student's depth (applied)"},
    "confidence": {"type": "number"},
    "log_sigma": {"type": "number"},
    "points": {"type": "integer"},
    "age_ms": {"type": "number"}
  }
}"#;

/// The JSON message of `scale` for the depth map of frame `frame_sequence` at `timestamp_ns`.
pub fn scale_json(
    scale: &ScaleInfo,
    camera: &str,
    frame_sequence: u64,
    timestamp_ns: u64,
) -> String {
    let source = scale.source();
    let finite = |v: f32| if v.is_finite() { f64::from(v) } else { 0.0 };
    serde_json::json!({
        "timestamp": {"sec": timestamp_ns / 1_000_000_000, "nsec": timestamp_ns % 1_000_000_000},
        "frame_id": camera,
        "frame_sequence": frame_sequence,
        "source": source.map_or("unknown", ScaleSource::name),
        "metric": source.is_some_and(|s| s != ScaleSource::None),
        "stale": scale.is_stale(),
        "factor": finite(scale.factor),
        "confidence": finite(scale.confidence),
        "log_sigma": finite(scale.log_sigma),
        "points": scale.points,
        "age_ms": scale.age_ns as f64 / 1e6,
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_message_follows_its_schema() {
        let schema: serde_json::Value = serde_json::from_str(SCALE_JSON_SCHEMA).expect("schema");
        let scale = ScaleInfo {
            source: ScaleSource::Stereo as u32,
            flags: ScaleInfo::STALE,
            factor: 2.5,
            confidence: 0.3,
            log_sigma: 0.02,
            points: 400,
            age_ns: 66_000_000,
        };
        let message: serde_json::Value =
            serde_json::from_str(&scale_json(&scale, "cam0", 7, 1_500_000_000)).expect("json");
        let properties = schema["properties"].as_object().expect("properties");
        for key in message.as_object().expect("object").keys() {
            assert!(properties.contains_key(key), "{key} not in the schema");
        }
        assert_eq!(message["source"], "stereo");
        assert_eq!(message["metric"], true);
        assert_eq!(message["stale"], true);
        assert_eq!(message["timestamp"]["nsec"], 500_000_000);
        assert!((message["age_ms"].as_f64().expect("a number") - 66.0).abs() < 1e-9);
    }
}
