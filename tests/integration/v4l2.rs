//! The V4L2 source as far as a machine without a V4L2 device can take it: the `devices` listing,
//! the errors of missing and non-V4L2 devices, and `[camera.source]` sections reaching the
//! daemon. Frame capture itself is covered by the unit tests of the pure conversion code and of
//! the reconnection logic (a scripted device). The build machines cannot give a virtual device:
//! their kernel (6.18, a Firecracker VM) is built without module loading (`# CONFIG_MODULES is
//! not set`, no /lib/modules, no modprobe) and without media support (`# CONFIG_MEDIA_SUPPORT is
//! not set`), so neither vivid nor v4l2loopback (DKMS) can be had, and CUSE is off too.

use std::path::{Path, PathBuf};

use fisheye_depth::capture::v4l2::{DeviceSelector, V4l2Error, V4l2Settings, V4l2Source};

use crate::common::{binary, repo_path, tiny_model, unique_prefix};

/// A `/dev/videoN` that does not exist here.
fn absent_device() -> PathBuf {
    (90..1000)
        .map(|n| PathBuf::from(format!("/dev/video{n}")))
        .find(|path| !path.exists())
        .expect("some /dev/videoN is free")
}

fn open(selector: DeviceSelector) -> Result<V4l2Source, V4l2Error> {
    V4l2Source::open(V4l2Settings::new(selector), 64, 48, Some(1))
}

#[test]
fn devices_lists_or_says_there_are_none_and_exits_0() {
    let output = binary().arg("devices").output().expect("runs");
    assert!(output.status.success(), "{output:?}");
    let stdout = String::from_utf8_lossy(&output.stdout);
    if fisheye_depth::capture::v4l2::device_nodes().is_empty() {
        assert!(stdout.contains("no V4L2 devices"), "{stdout}");
    } else {
        assert!(stdout.contains("/dev/video"), "{stdout}");
    }
}

#[test]
fn a_missing_device_is_named_and_the_listing_suggested() {
    let path = absent_device();
    let error = open(DeviceSelector::Path(path.clone()))
        .err()
        .expect("missing");
    let message = error.to_string();
    assert!(matches!(error, V4l2Error::NotFound { .. }), "{message}");
    assert!(
        message.contains(&*path.to_string_lossy()) && message.contains("fisheye-depth devices"),
        "{message}"
    );
}

#[test]
fn a_node_that_is_not_v4l2_is_refused_by_querycap() {
    let error = open(DeviceSelector::Path(PathBuf::from("/dev/null")))
        .err()
        .expect("not V4L2");
    assert!(matches!(error, V4l2Error::NotV4l2 { .. }), "{error}");
}

#[test]
fn an_unmatched_card_lists_what_was_found() {
    let error = open(DeviceSelector::Card("No Such Fisheye Camera".to_owned()))
        .err()
        .expect("no match");
    let message = error.to_string();
    assert!(
        matches!(error, V4l2Error::NoMatch { .. }) && message.contains("No Such Fisheye Camera"),
        "{message}"
    );
}

#[test]
fn run_and_infer_take_a_device_path_as_source() {
    let path = absent_device();
    let out = tempfile::tempdir().expect("temp dir");
    let prefix = unique_prefix("v4l2-source");
    for args in [
        vec!["run", "--frames", "1", "--prefix", prefix.as_str()],
        vec!["infer", "--frames", "1", "--out"],
    ] {
        let mut command = binary();
        command.args(&args);
        if args[0] == "infer" {
            command.arg(out.path());
        }
        let output = command
            .arg("--source")
            .arg(&path)
            .arg("--model")
            .arg(tiny_model())
            .output()
            .expect("runs");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{args:?}: {stderr}");
        assert!(
            stderr.contains(&*path.to_string_lossy()) && stderr.contains("no such V4L2 device"),
            "{args:?}: {stderr}"
        );
    }
}

#[test]
fn run_reads_each_cameras_source_section() {
    let path = absent_device();
    let dir = tempfile::tempdir().expect("temp dir");
    let config = dir.path().join("v4l2.toml");
    let example = std::fs::read_to_string(repo_path("configs/glasses-v4l2.toml")).expect("example");
    // The example names cards; point the first camera at a node instead.
    let text = example.replacen(
        "card = \"Fisheye Left\"",
        &format!("device = \"{}\"", path.display()),
        1,
    );
    std::fs::write(&config, text).expect("write config");
    let prefix = unique_prefix("v4l2-config");
    let output = binary()
        .args(["run", "--frames", "1", "--prefix", &prefix])
        .arg("--config")
        .arg(&config)
        .arg("--model")
        .arg(tiny_model())
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    assert!(
        stderr.contains("camera `cam0`") && stderr.contains(&*path.to_string_lossy()),
        "{stderr}"
    );
}

#[test]
fn the_example_v4l2_config_is_valid() {
    let config =
        fisheye_depth::config::Config::load(Path::new(&repo_path("configs/glasses-v4l2.toml")))
            .expect("valid");
    assert_eq!(config.sources.len(), 2);
    assert!(config.sources.iter().all(Option::is_some));
}
