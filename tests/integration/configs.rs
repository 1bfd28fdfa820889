//! Every example config in configs/ runs after the set-up: it loads, and its model (the int8
//! file of the real-time configs, which scripts/setup.sh derives) loads on its backend and
//! gives a depth map of the network's size.
#![cfg(all(feature = "openvino", feature = "ort"))]

use fisheye_depth::config::Config;
use fisheye_depth::infer::{load_runner, Precision};

use crate::common::repo_path;

#[test]
fn every_example_config_loads_and_runs_its_model() {
    let mut configs: Vec<_> = std::fs::read_dir(repo_path("configs"))
        .expect("configs/")
        .map(|entry| entry.expect("entry").path())
        .filter(|path| path.extension().is_some_and(|e| e == "toml"))
        .collect();
    configs.sort();
    assert!(configs.len() >= 5, "{configs:?}");
    let mut int8 = 0;
    for path in &configs {
        let config =
            Config::load(path).unwrap_or_else(|error| panic!("{}: {error}", path.display()));
        int8 += usize::from(config.model.precision == Precision::Int8);
        let mut runner = load_runner(&config.model).unwrap_or_else(|error| {
            panic!(
                "{}: {error} (run ./scripts/setup.sh: it derives the int8 files)",
                path.display()
            )
        });
        runner.input_mut().fill(0.5);
        let output = runner.run().expect("runs");
        let expected = (config.model.network_width * config.model.network_height) as usize;
        assert_eq!(output.len(), expected, "{}", path.display());
        assert!(output.iter().all(|v| v.is_finite()), "{}", path.display());
    }
    assert!(int8 >= 2, "the real-time configs run int8");
}
