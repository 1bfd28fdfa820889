//! Integration tests: one binary, helpers in `common`.

mod calibration;
mod camera_golden;
mod camera_roundtrip;
mod common;
mod daemon;
mod eval;
mod fuzz_corpus;
mod model_contract;
mod model_golden;
mod replay;
mod stream;
mod synth;
