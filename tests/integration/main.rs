//! Integration tests: one binary, helpers in `common`.

mod bench;
mod bridge;
mod calibration;
mod camera_golden;
mod camera_roundtrip;
mod common;
mod configs;
mod daemon;
mod eval;
mod faults;
mod fuzz_corpus;
mod gateway;
mod hostile;
mod int8;
mod lens;
mod model_contract;
mod model_golden;
mod openvino_backend;
mod ort_backend;
mod record;
mod replay;
mod stereo;
mod stream;
mod synth;
mod teach;
mod v4l2;
