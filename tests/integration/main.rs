//! Integration tests: one binary, helpers in `common`.

mod camera_golden;
mod common;
