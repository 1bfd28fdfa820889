//! One model and one input through tract (2 threads) and the ONNX Runtime backend (1 and 2
//! intra-op threads): median milliseconds per frame, and how far the outputs differ.
//! scripts/bench_backends.sh runs it next to Python onnxruntime and prints the ratios.
//!
//!   cargo bench --features ort --bench backends -- [MODEL] [--input X.npy] [--runs N]
//!
//! Without `--input` the input is a fixed pattern in [0, 1).

use std::path::PathBuf;
use std::time::Instant;

use fisheye_depth::infer::{DepthRunner, OrtRunner, OrtSettings, TractRunner};

const WARMUP_RUNS: usize = 3;

struct Args {
    model: PathBuf,
    input: Option<PathBuf>,
    runs: usize,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        model: PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../models/student-r18-untrained.onnx"),
        input: None,
        runs: 10,
    };
    let mut words = std::env::args().skip(1);
    while let Some(word) = words.next() {
        match word.as_str() {
            // cargo bench passes `--bench` to every harness-less bench.
            "--bench" => {}
            "--input" => args.input = words.next().map(PathBuf::from),
            "--runs" => {
                args.runs = words
                    .next()
                    .and_then(|n| n.parse().ok())
                    .filter(|&n| n > 0)
                    .ok_or("--runs takes a positive count")?;
            }
            other if other.starts_with("--") => return Err(format!("unknown option {other}")),
            model => args.model = PathBuf::from(model),
        }
    }
    Ok(args)
}

/// Median, min and max of `runs` timed runs after a warm-up, in milliseconds.
fn time_runs(runner: &mut dyn DepthRunner, runs: usize) -> (f64, f64, f64) {
    for _ in 0..WARMUP_RUNS {
        runner.run().expect("runs");
    }
    let mut times_ms: Vec<f64> = (0..runs)
        .map(|_| {
            let started = Instant::now();
            runner.run().expect("runs");
            started.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times_ms.sort_by(f64::total_cmp);
    let middle = times_ms.len() / 2;
    let median = if times_ms.len().is_multiple_of(2) {
        f64::midpoint(times_ms[middle - 1], times_ms[middle])
    } else {
        times_ms[middle]
    };
    (median, times_ms[0], times_ms[times_ms.len() - 1])
}

fn main() {
    let args = match parse_args() {
        Ok(args) => args,
        Err(message) => {
            eprintln!("{message}");
            std::process::exit(2);
        }
    };
    if !args.model.exists() {
        eprintln!("{} missing: run ./scripts/setup.sh", args.model.display());
        std::process::exit(1);
    }
    let mut tract = TractRunner::load(&args.model, 640, 384, None, 2).expect("tract loads");
    let input: Vec<f32> = match &args.input {
        Some(path) => fisheye_depth::npy::read_f32(path).expect("input .npy").1,
        None => (0..tract.input_mut().len())
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
            .collect(),
    };
    assert_eq!(
        input.len(),
        tract.input_mut().len(),
        "the input does not fit the model"
    );
    let mut runners: Vec<(String, Box<dyn DepthRunner>)> = vec![("tract threads=2".into(), {
        tract.input_mut().copy_from_slice(&input);
        Box::new(tract)
    })];
    for threads in [1, 2] {
        let mut ort = OrtRunner::load(
            &args.model,
            640,
            384,
            None,
            threads,
            &OrtSettings::default(),
        )
        .unwrap_or_else(|error| panic!("{error}"));
        if threads == 1 {
            println!("ort library: {}", ort.library().display());
        }
        ort.input_mut().copy_from_slice(&input);
        runners.push((format!("ort threads={threads}"), Box::new(ort)));
    }
    println!(
        "{}: {} timed runs after {WARMUP_RUNS} warm-up runs",
        args.model.display(),
        args.runs
    );
    for (name, runner) in &mut runners {
        let (median, min, max) = time_runs(runner.as_mut(), args.runs);
        println!("{name}: median {median:.1} ms (min {min:.1}, max {max:.1})");
    }
    let reference = runners[0].1.last_output();
    for (name, runner) in &runners[1..] {
        let worst = reference
            .iter()
            .zip(runner.last_output())
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        println!("{name}: max |tract - ort| {worst:.2e}");
    }
}
