//! Integration tests: one binary, helpers in `common`.

mod calibration;
mod common;
