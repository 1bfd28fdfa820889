//! fisheye-depth: on-device streaming depth for the fisheye cameras of AR glasses.
//!
//! See ARCHITECTURE.md for the data flow and the code map.

pub mod allocations;
pub mod calibration;
pub mod camera;
pub mod capture;
pub mod clock;
pub mod cloud;
pub mod config;
pub mod errors;
pub mod eval;
pub mod files;
pub mod fuzzing;
pub mod infer;
pub mod interop;
pub mod npy;
pub mod output;
pub mod pipeline;
pub mod publish;
pub mod simd;
pub mod stereo;
pub mod synth;
