//! Integration tests: one binary, helpers in `common`.

mod common;
mod replay;
