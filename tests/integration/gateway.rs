//! `gateway` as a robotics engineer meets it: the daemon and the gateway in their own processes,
//! and a Zenoh peer in a third (scripts/zenoh_check.py: the Python `eclipse-zenoh` package, the
//! same 1.x line as the crate) that connects over loopback, subscribes to both key profiles,
//! checks the wire format as the SDK does and reads the ROS 2 profile with an independent reader
//! (`rosbags`' Jazzy type store: CDR, RIHS01 hashes; OpenCV for the JPEG and compressedDepth
//! images), and lists the liveliness tokens.

use std::process::{Child, Command, Stdio};

use serde_json::Value;

use crate::common::{binary, repo_path, signal, tiny_model, unique_prefix, venv_python};

/// A loopback TCP port nothing listens on now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|listener| listener.local_addr())
        .expect("a free port")
        .port()
}

/// A daemon on the tiny student and what a gateway and its peers need to meet on loopback.
struct Loopback {
    _dir: tempfile::TempDir,
    /// A Zenoh config without multicast scouting: the peers meet on `endpoint` only (tests
    /// run side by side).
    config: std::path::PathBuf,
    prefix: String,
    zenoh_prefix: String,
    endpoint: String,
    daemon: Child,
}

impl Loopback {
    fn start(name: &str) -> Self {
        let dir = tempfile::tempdir().expect("tempdir");
        let config = dir.path().join("zenoh.json5");
        std::fs::write(&config, "{ scouting: { multicast: { enabled: false } } }\n")
            .expect("write");
        let prefix = unique_prefix(name);
        let daemon = binary()
            .args(["run", "--prefix", &prefix])
            .arg("--model")
            .arg(tiny_model())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("daemon starts");
        Self {
            _dir: dir,
            config,
            prefix,
            zenoh_prefix: format!("fd-test-{}", free_port()),
            endpoint: format!("tcp/127.0.0.1:{}", free_port()),
            daemon,
        }
    }

    /// `gateway` from the daemon onto the loopback endpoint, with `extra` arguments.
    fn gateway(&self, extra: &[&str]) -> Child {
        binary()
            .args(["gateway", "--prefix", &self.prefix])
            .args(["--zenoh-prefix", &self.zenoh_prefix])
            .args(["--listen", &self.endpoint])
            .arg("--zenoh-config")
            .arg(&self.config)
            .args(extra)
            .stderr(Stdio::inherit())
            .spawn()
            .expect("gateway starts")
    }

    /// A remote Zenoh peer (scripts/zenoh_check.py) started with `extra`, its stdout kept.
    fn peer(&self, extra: &[&str]) -> Child {
        Command::new(venv_python())
            .arg(repo_path("scripts/zenoh_check.py"))
            .args(["--connect", &self.endpoint, "--prefix", &self.zenoh_prefix])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the Zenoh peer starts")
    }

    /// A peer that waits for 3 messages of every key, and its report.
    fn check(&self, extra: &[&str]) -> (bool, Value) {
        report_of(self.peer(&[&["--count", "3", "--timeout-s", "60"][..], extra].concat()))
    }

    /// Stops the daemon; whether it exited cleanly.
    fn stop(mut self) -> bool {
        signal(&self.daemon, "-TERM");
        self.daemon.wait().expect("daemon exits").success()
    }
}

#[test]
fn a_remote_zenoh_peer_reads_both_profiles() {
    let net = Loopback::start("gateway");
    // Both profiles (the default is ros2 alone): the peer checks each.
    let both = ["--profile", "own,ros2"];
    let mut gateway = net.gateway(&both);
    let (ok, report) = net.check(&[]);
    // Restarted under a running daemon, the gateway serves a new peer again (this time with
    // the raw images).
    signal(&gateway, "-TERM");
    assert!(
        gateway.wait().expect("gateway exits").success(),
        "gateway after SIGTERM"
    );
    gateway = net.gateway(&["--profile", "own,ros2", "--raw"]);
    let (ok_again, again) = net.check(&["--raw"]);
    signal(&gateway, "-TERM");
    let gateway_status = gateway.wait().expect("gateway exits");
    assert!(net.stop(), "daemon after SIGTERM");
    assert!(ok, "{report:#}");
    assert!(ok_again, "after a restart: {again:#}");
    assert!(gateway_status.success());

    // The own profile: the wire format, checked as the SDK checks it.
    let own = &report["own"];
    let depth = &own["depth"]["last"];
    assert_eq!(
        (&depth["width"], &depth["height"]),
        (&Value::from(640), &Value::from(400)),
        "{own:#}"
    );
    assert!(depth["valid"].as_u64() > Some(640 * 400 / 2), "{depth}");
    assert_eq!(depth["scale"]["source"], "none");
    assert_eq!(own["frame"]["last"]["width"], 640);
    assert_eq!(own["calibration"]["last"]["camera"], "cam0");
    assert!((own["calibration"]["last"]["fx_px"].as_f64().expect("fx") - 294.0).abs() < 1e-9);
    assert!(own["cloud"]["last"]["columns"].as_u64() > Some(0));

    // The ROS 2 profile: rmw_zenoh's keys with the type hashes rosbags computes.
    let ros = &report["ros2"];
    check_ros_topics(
        ros,
        &[
            (
                "/cam0/image_raw/compressed",
                "sensor_msgs/msg/CompressedImage",
            ),
            (
                "/cam0/depth/compressedDepth",
                "sensor_msgs/msg/CompressedImage",
            ),
        ],
    );
    check_compressed(ros, own);

    // After the restart with --raw: sensor_msgs/Image, mono8 and 32FC1.
    let raw = &again["ros2"];
    check_ros_topics(
        raw,
        &[
            ("/cam0/image_raw", "sensor_msgs/msg/Image"),
            ("/cam0/depth", "sensor_msgs/msg/Image"),
        ],
    );
    assert_eq!(raw["/cam0/depth"]["last"]["encoding"], "32FC1");
    assert_eq!(raw["/cam0/image_raw"]["last"]["encoding"], "mono8");
    assert_eq!(
        ros["/cam0/points"]["last"]["fields"],
        serde_json::json!(["x", "y", "z", "intensity"])
    );
    assert_eq!(
        ros["/cam0/camera_info"]["last"]["distortion_model"],
        "equidistant"
    );
    assert_eq!(
        ros["/tf_static"]["last"]["transforms"],
        serde_json::json!([["body", "cam0"]])
    );

    check_tokens(&report, &again);
}

fn report_of(peer: Child) -> (bool, Value) {
    let output = peer.wait_with_output().expect("the Zenoh peer ends");
    let text = String::from_utf8_lossy(&output.stdout);
    let report = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"));
    (output.status.success(), report)
}

/// The gateway at its defaults (the ros2 profile alone): a remote that stalls (its receiving
/// thread blocked for 4 s) holds up neither the daemon nor another remote, and gets fresh
/// samples once it reads again; a subscriber that stays while the gateway is restarted is
/// served by the new one (its publisher's sequence number starts again).
#[test]
fn a_stalled_remote_holds_up_no_one_and_a_subscriber_outlives_a_gateway_restart() {
    let net = Loopback::start("gateway-stall");
    let mut gateway = net.gateway(&[]);
    let ros2 = ["--profile", "ros2"];
    let follower = net.peer(&[&ros2[..], &["--count", "1", "--follow-s", "30"]].concat());
    let stalled = net.peer(
        &[
            &ros2[..],
            &["--count", "3", "--stall-s", "4", "--timeout-s", "60"],
        ]
        .concat(),
    );
    let (stalled_ok, stalled) = report_of(stalled);
    // Restarted under the running follower.
    signal(&gateway, "-TERM");
    let first_status = gateway.wait().expect("gateway exits");
    gateway = net.gateway(&[]);
    let (follower_ok, follower) = report_of(follower);
    signal(&gateway, "-TERM");
    let second_status = gateway.wait().expect("gateway exits");
    assert!(net.stop(), "daemon after SIGTERM");
    assert!(first_status.success() && second_status.success());

    // The stalled remote read the whole ros2 profile again after its stall.
    assert!(stalled_ok, "{stalled:#}");
    assert!(
        stalled["own"]
            .as_object()
            .is_some_and(serde_json::Map::is_empty),
        "{stalled:#}"
    );
    let window = |k: &str| {
        stalled["stall"][k]
            .as_f64()
            .unwrap_or_else(|| panic!("{stalled:#}"))
    };
    let (start, end) = (window("start"), window("end"));
    assert!(end - start >= 4.0, "{stalled:#}");

    // The other remote was served while it stalled: depth maps came all through the stall.
    assert!(follower_ok, "{follower:#}");
    let arrivals: Vec<f64> = follower["follow"]["arrivals"]
        .as_array()
        .expect("arrivals")
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    let during: Vec<f64> = arrivals
        .iter()
        .copied()
        .filter(|t| (start..=end).contains(t))
        .collect();
    assert!(
        during.len() >= 3,
        "{} depth maps during the other's 4 s stall: {follower:#}",
        during.len()
    );
    let mut edges = vec![start];
    edges.extend(&during);
    edges.push(end);
    let longest = edges.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    assert!(
        longest < 2.0,
        "a {longest:.2} s gap during the other's stall: {follower:#}"
    );
    // ... and by the restarted gateway afterwards.
    assert!(
        follower["follow"]["sequence_restarts"].as_u64() >= Some(1),
        "{follower:#}"
    );
    assert!(arrivals.iter().any(|&t| t > end + 1.0), "{follower:#}");
}

/// Each of `images` and the topics every run has: the key's type and hash, enough samples, and
/// the attachment's source time equal to the message's stamp.
fn check_ros_topics(ros: &Value, images: &[(&str, &str)]) {
    let always = [
        ("/cam0/points", "sensor_msgs/msg/PointCloud2"),
        ("/cam0/camera_info", "sensor_msgs/msg/CameraInfo"),
        ("/tf_static", "tf2_msgs/msg/TFMessage"),
    ];
    for (topic, ros_type) in images.iter().chain(&always) {
        let entry = &ros[topic];
        assert_eq!(entry["type"], *ros_type, "{topic}: {ros:#}");
        assert_eq!(entry["domain"], "0");
        assert_eq!(entry["hash_matches"], true, "{topic}: {entry}");
        // Sequence gaps are samples Zenoh dropped for a slow reader (congestion control drop);
        // a Python reader of 4 MB clouds at the daemon's rate is one.
        assert!(entry["count"].as_u64() >= Some(3), "{topic}: {entry}");
        // The attachment's source time is the message's stamp.
        let last = &entry["last"];
        assert_eq!(last["source_ns"], last["stamp_ns"], "{topic}: {last}");
    }
}

/// The JPEG frame and the depth in millimetres (ros2 profile), as OpenCV decodes them.
fn check_compressed(ros: &Value, own: &Value) {
    // The JPEG frame and the depth in millimetres, as OpenCV decodes them.
    let image = &ros["/cam0/image_raw/compressed"]["last"];
    assert_eq!(image["format"], "jpeg", "{image}");
    assert_eq!(
        (&image["width"], &image["height"]),
        (&Value::from(640), &Value::from(400))
    );
    assert_eq!(image["channels"], 2, "gray: {image}");
    assert!(
        image["bytes"].as_u64() < Some(640 * 400 / 4),
        "a JPEG, not raw pixels: {image}"
    );
    let depth = &ros["/cam0/depth/compressedDepth"]["last"];
    assert_eq!(depth["format"], "16UC1; compressedDepth png", "{depth}");
    assert_eq!(
        (&depth["width"], &depth["height"]),
        (&Value::from(640), &Value::from(400))
    );
    assert!(depth["valid"].as_u64() > Some(640 * 400 / 2), "{depth}");
    // The same depth map's median, in millimetres (both peers saw the daemon's depth of the
    // same rendered room: within a factor of 2).
    let own_median_mm = own["depth"]["last"]["median"].as_f64().expect("median") * 1000.0;
    let ros_median_mm = depth["median_mm"].as_f64().expect("median_mm");
    assert!(
        (0.5..2.0).contains(&(ros_median_mm / own_median_mm)),
        "{ros_median_mm} mm against {own_median_mm} mm"
    );
    assert!(ros["/cam0/points"]["last"]["points"].as_u64() <= Some(160 * 100));
}

/// Discovery: the node and a publisher token per topic, as `ros2 topic list` reads them; the
/// run with `--raw` declares the raw depth's.
fn check_tokens(report: &Value, again: &Value) {
    let tokens: Vec<&str> = report["tokens"]
        .as_array()
        .expect("tokens")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert!(
        tokens
            .iter()
            .any(|t| t.ends_with("/NN/%/%/fisheye_depth_gateway")),
        "{tokens:#?}"
    );
    let depth_token = tokens
        .iter()
        .find(|t| t.contains("/MP/%/%/fisheye_depth_gateway/%cam0%depth%compressedDepth/"))
        .unwrap_or_else(|| {
            panic!("no publisher token for /cam0/depth/compressedDepth: {tokens:#?}")
        });
    assert!(
        depth_token.ends_with(
            "/sensor_msgs::msg::dds_::CompressedImage_/RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a/2::,5:,:,:,,"
        ),
        "{depth_token}"
    );
    let raw_tokens = again["tokens"].as_array().expect("tokens");
    assert!(
        raw_tokens.iter().filter_map(Value::as_str).any(|t| t.ends_with(
            "%cam0%depth/sensor_msgs::msg::dds_::Image_/RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47/2::,5:,:,:,,"
        )),
        "{raw_tokens:#?}"
    );
}
