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
            eprintln!("fisheye-depth: error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
