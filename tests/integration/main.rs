//! Integration tests: one binary, helpers in `common`.

mod camera_golden;
mod camera_roundtrip;
mod common;
mod synth;
