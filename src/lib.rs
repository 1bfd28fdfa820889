//! fisheye-depth: on-device streaming depth for the fisheye cameras of AR glasses.
//!
//! See ARCHITECTURE.md for the data flow and the code map.

pub mod calibration;
pub mod camera;
pub mod capture;
pub mod config;
pub mod publish;
