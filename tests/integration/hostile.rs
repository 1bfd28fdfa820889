//! Hostile inputs, round 2 (issue 24): special files, models that lie about their size or emit
//! NaN, rates and gaps that would sleep for ever, sizes past what a command reserves. Each
//! answers with an error naming the file or flag and the bound, or is handled.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::{binary, repo_path, tiny_model, venv_python, DEADLINE};

/// Runs `command` to its end; a command still running at [`DEADLINE`] is killed and the test
/// fails (it hung: a bound on a broken test, not a timing).
fn finishes(command: &mut Command) -> Output {
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let started = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if started.elapsed() > DEADLINE {
            child.kill().expect("kill");
            panic!("{command:?} hung");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

fn refused(command: &mut Command, wanted: &[&str]) -> String {
    let output = finishes(command);
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(!output.status.success(), "{command:?} succeeded: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for text in wanted {
        assert!(
            stderr.contains(text),
            "{command:?}: no {text:?} in {stderr}"
        );
    }
    stderr
}

/// `cloud` of the depth map `depth` through the ROS camera-info fixture, written to `out`.
fn cloud(depth: &Path, out: &Path) -> Command {
    let mut command = binary();
    command
        .arg("cloud")
        .arg("--calib")
        .arg(repo_path("tests/fixtures/calibration/ros_camera_info.yaml"))
        .arg("--depth")
        .arg(depth)
        .arg("--out")
        .arg(out);
    command
}

fn mkfifo(path: &Path) {
    let status = Command::new("mkfifo").arg(path).status().expect("mkfifo");
    assert!(status.success(), "mkfifo {}", path.display());
}

#[test]
fn every_command_refuses_a_fifo_at_once_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fifo = |name: &str| -> PathBuf {
        let path = dir.path().join(name);
        mkfifo(&path);
        path
    };
    let out = dir.path().join("out");
    let infer = |source: &Path| {
        let mut command = binary();
        command
            .args(["infer", "--frames", "1", "--model"])
            .arg(tiny_model())
            .arg("--source")
            .arg(source)
            .arg("--out")
            .arg(&out);
        command
    };
    for name in ["pipe.raw", "pipe.mcap"] {
        refused(&mut infer(&fifo(name)), &[name, "FIFO", "regular file"]);
    }
    // A FIFO named like a folder of images is not taken for one.
    let yaml = fifo("pipe.yaml");
    refused(
        binary().args(["calib", "check"]).arg(&yaml),
        &["pipe.yaml", "FIFO"],
    );
    let toml = fifo("pipe.toml");
    refused(
        binary()
            .args([
                "infer",
                "--source",
                "synthetic",
                "--frames",
                "1",
                "--config",
            ])
            .arg(&toml)
            .arg("--out")
            .arg(&out),
        &["pipe.toml", "FIFO"],
    );
    // A config naming a FIFO as its calibration file.
    let config = dir.path().join("named.toml");
    std::fs::write(
        &config,
        "[[camera]]\nname = \"cam0\"\ncalibration-file = \"pipe.yaml\"\n",
    )
    .expect("config");
    refused(
        binary()
            .args([
                "infer",
                "--source",
                "synthetic",
                "--frames",
                "1",
                "--config",
            ])
            .arg(&config)
            .arg("--out")
            .arg(&out),
        &["pipe.yaml", "FIFO"],
    );
    let npy = fifo("pipe.npy");
    refused(
        &mut cloud(&npy, &dir.path().join("cloud.ply")),
        &["pipe.npy", "FIFO"],
    );
    let onnx = fifo("pipe.onnx");
    refused(
        binary()
            .args(["infer", "--source", "synthetic", "--frames", "1", "--model"])
            .arg(&onnx)
            .arg("--out")
            .arg(&out),
        &["pipe.onnx", "FIFO"],
    );
    refused(
        binary()
            .arg("teach")
            .arg("--teacher")
            .arg(&onnx)
            .args(["--source", "synthetic", "--frames", "1", "--out"])
            .arg(&out),
        &["pipe.onnx", "FIFO"],
    );
    // A character device is no recording either.
    refused(&mut infer(Path::new("/dev/zero")), &["/dev/zero"]);
}

#[test]
fn a_student_declaring_a_huge_input_is_refused_before_it_is_loaded() {
    let model = repo_path("tests/fixtures/models/huge-input.onnx");
    let dir = tempfile::tempdir().expect("tempdir");
    for backend in ["tract", "auto"] {
        refused(
            binary()
                .args(["infer", "--source", "synthetic", "--frames", "1"])
                .args(["--backend", backend, "--model"])
                .arg(&model)
                .arg("--out")
                .arg(dir.path().join("out")),
            &["huge-input.onnx", "`image`", "200000", "8192"],
        );
    }
}

#[test]
fn replay_rates_outside_their_range_are_refused_naming_the_flag_and_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let raw = dir.path().join("frames.raw");
    std::fs::write(&raw, vec![0u8; 640 * 400 * 2]).expect("raw");
    for rate in ["0.00001", "1e-300", "5000", "NaN"] {
        refused(
            binary()
                .args(["infer", "--frames", "1", "--model"])
                .arg(tiny_model())
                .arg("--source")
                .arg(&raw)
                .args(["--rate-hz", rate, "--out"])
                .arg(dir.path().join("out")),
            &["frames.raw", "rate-hz", "0.1..=1000"],
        );
    }
    let config = dir.path().join("slow.toml");
    std::fs::write(
        &config,
        format!(
            "[[camera]]\nname = \"cam0\"\ncalibration-file = {:?}\n[camera.source]\n\
             recording = {:?}\nrate-hz = 1e-9\n",
            repo_path("tests/fixtures/calibration/ros_camera_info.yaml")
                .display()
                .to_string(),
            raw.display().to_string()
        ),
    )
    .expect("config");
    refused(
        binary()
            .args(["infer", "--frames", "1", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(dir.path().join("out")),
        &["slow.toml", "rate-hz", "0.1..=1000"],
    );
}

#[test]
fn a_gap_of_an_hour_in_a_recording_is_not_slept_through() {
    let dir = tempfile::tempdir().expect("tempdir");
    let recording = dir.path().join("rec");
    let status = binary()
        .args(["synth", "--frames", "2", "--out"])
        .arg(&recording)
        .status()
        .expect("synth");
    assert!(status.success());
    // The second frame an hour after the first.
    let cam = recording.join("mav0/cam0");
    let csv = std::fs::read_to_string(cam.join("data.csv")).expect("csv");
    let stamps: Vec<u64> = csv
        .lines()
        .filter(|line| !line.starts_with('#'))
        .filter_map(|line| line.split(',').next()?.trim().parse().ok())
        .collect();
    let [first, second] = stamps[..] else {
        panic!("{csv}")
    };
    let late = first + 3_600_000_000_000;
    std::fs::rename(
        cam.join(format!("data/{second}.png")),
        cam.join(format!("data/{late}.png")),
    )
    .expect("rename");
    std::fs::write(
        cam.join("data.csv"),
        csv.replace(&second.to_string(), &late.to_string()),
    )
    .expect("csv");
    let prefix = crate::common::unique_prefix("hostile-gap");
    let mut daemon = binary()
        .args(["run", "--loop", "--prefix", &prefix, "--model"])
        .arg(tiny_model())
        .arg("--source")
        .arg(&recording)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("daemon");
    // Both frames come at once: without the cap the second would come an hour later and echo
    // would give up after its idle timeout.
    let echo = binary()
        .args(["echo", "cam0", "frame", "--prefix", &prefix, "--json"])
        .args(["--count", "2", "--idle-timeout-s", "60"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .output()
        .expect("echo");
    crate::common::signal(&daemon, "-TERM");
    assert!(daemon.wait().expect("daemon exits").success());
    assert!(echo.status.success(), "echo got fewer than 2 frames");
    let stamps: Vec<u64> = String::from_utf8_lossy(&echo.stdout)
        .lines()
        .map(|line| {
            let object: serde_json::Value = serde_json::from_str(line).expect("json");
            object["source_timestamp_ns"].as_u64().expect("stamp")
        })
        .collect();
    assert_eq!(stamps.len(), 2);
}

#[test]
fn a_config_past_its_size_cap_is_refused_unread() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("big.toml");
    let text = String::from("[[camera]]\nname = \"cam0\"\n") + &"# padding\n".repeat(200_000);
    std::fs::write(&config, text).expect("config");
    refused(
        binary()
            .args([
                "infer",
                "--source",
                "synthetic",
                "--frames",
                "1",
                "--config",
            ])
            .arg(&config)
            .arg("--out")
            .arg(dir.path().join("out")),
        &["big.toml", "1048576"],
    );
}

#[test]
fn teach_stops_on_a_teacher_whose_output_is_nan_or_constant() {
    let dir = tempfile::tempdir().expect("tempdir");
    let teachers = dir.path().join("teachers");
    let status = Command::new(venv_python())
        .arg(repo_path("tests/fixtures/models/make_hostile_models.py"))
        .arg("--teachers")
        .arg(&teachers)
        .stdout(Stdio::null())
        .status()
        .expect("python");
    assert!(status.success());
    for kind in ["nan", "constant"] {
        let out = dir.path().join(kind);
        refused(
            binary()
                .arg("teach")
                .arg("--teacher")
                .arg(teachers.join(format!("{kind}-teacher.onnx")))
                .args([
                    "--backend",
                    "tract",
                    "--source",
                    "synthetic",
                    "--frames",
                    "20",
                ])
                .arg("--out")
                .arg(&out),
            &["NaN, infinite or constant on 8 of 8 frames"],
        );
        // Nothing was written as training data.
        assert!(!out.join("teach.toml").exists());
        let maps = std::fs::read_dir(out.join("mav0/cam0/teacher")).map_or(0, Iterator::count);
        assert_eq!(maps, 0, "{kind}: maps written");
    }
}

#[test]
fn bench_reports_nan_outputs_refuses_a_huge_preload_and_names_its_source() {
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("bench.json");
    let output = finishes(
        binary()
            .args([
                "bench",
                "--frames",
                "3",
                "--warmup",
                "1",
                "--backend",
                "tract",
            ])
            .arg("--model")
            .arg(repo_path("tests/fixtures/models/nan-student.onnx"))
            .arg("--json")
            .arg(&json),
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parses");
    assert_eq!(report["frames_with_non_finite"], 3, "{report}");
    assert_eq!(report["non_finite_outputs"], 3 * 48 * 80, "{report}");
    assert!(
        stdout.contains("(synthetic)"),
        "the table names its source: {stdout}"
    );
    assert!(
        stdout.contains("non-finite model outputs 11520"),
        "{stdout}"
    );
    refused(
        binary()
            .args(["bench", "--frames", "1", "--preload", "1000000000000"])
            .arg("--model")
            .arg(tiny_model()),
        &["--preload 1000000000000", "MiB"],
    );
}

#[test]
fn an_mcap_chunk_declaring_more_than_a_record_may_hold_is_refused_undecompressed() {
    // A fuzz seed: a zstd chunk whose uncompressed_size field says 1 TiB.
    let seed = repo_path("fuzz/corpus/mcap_file/711839c9e2b3d533012507edd416bf62ff0a244a");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("bomb.mcap");
    std::fs::copy(&seed, &path).expect("copy");
    let Err(error) = fisheye_depth::capture::replay::McapSource::open(
        &path,
        &fisheye_depth::capture::replay::ReplayOptions::default(),
    ) else {
        panic!("opened");
    };
    let text = fisheye_depth::errors::chain(&error).to_string();
    for wanted in ["bomb.mcap", "uncompressed_size 1099511627776", "1073741824"] {
        assert!(text.contains(wanted), "{wanted}: {text}");
    }
}

/// An output named by the user that is a FIFO nobody reads: opening it for writing would block
/// for ever, so it is refused at once, naming it (a pipe with a reader is written as usual).
#[test]
fn an_output_fifo_without_a_reader_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("report.json");
    mkfifo(&json);
    refused(
        binary()
            .args(["bench", "--frames", "1", "--warmup", "0", "--model"])
            .arg(tiny_model())
            .arg("--json")
            .arg(&json),
        &["report.json", "no process reads"],
    );
    let ply = dir.path().join("cloud.ply");
    mkfifo(&ply);
    let npy = dir.path().join("depth.npy");
    let (width, height) = (640usize, 400usize);
    std::fs::write(
        &npy,
        fisheye_depth::npy::encode_f32(&[height, width], &vec![1.5f32; width * height]),
    )
    .expect("depth");
    refused(&mut cloud(&npy, &ply), &["cloud.ply", "no process reads"]);
}

/// An image file past what a replay reads (a sparse 257 MiB "PNG": nothing is written to disk)
/// is refused naming it and the cap, before anything is decoded or sized from it.
#[test]
fn an_image_file_past_the_cap_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).expect("folder");
    let huge = std::fs::File::create(frames.join("000000.png")).expect("file");
    huge.set_len((256 << 20) + 1).expect("sparse length");
    drop(huge);
    refused(
        binary()
            .args(["infer", "--frames", "1", "--model"])
            .arg(tiny_model())
            .arg("--source")
            .arg(&frames)
            .arg("--out")
            .arg(dir.path().join("out")),
        &["000000.png", "268435456 bytes"],
    );
}
