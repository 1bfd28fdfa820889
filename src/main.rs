//! The `fisheye-depth` command line.

use std::process::ExitCode;

use clap::Parser;

mod cli;

// Counts allocations so that `bench` can report them per frame (a few atomic adds each).
#[global_allocator]
static ALLOCATOR: fisheye_depth::allocations::CountingAllocator =
    fisheye_depth::allocations::CountingAllocator;

fn main() -> ExitCode {
    let args = cli::Args::parse();
    if let Err(error) = cli::init_logging(args.log_format) {
        eprintln!("fisheye-depth: cannot start logging: {error:#}");
        return ExitCode::from(2);
    }
    match cli::run(args) {
        Ok(code) => code,
        Err(error) => {
            eprintln!("fisheye-depth: error: {}", error_chain(&error));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by ": ", leaving out a cause whose text the message before it
/// already holds (library errors name their cause in their own message).
fn error_chain(error: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in error.chain() {
        let message = cause.to_string();
        if text.contains(&message) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&message);
    }
    text
}
