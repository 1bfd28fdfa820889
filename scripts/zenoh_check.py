"""A remote Zenoh peer for `fisheye-depth gateway`: subscribes to both key profiles and prints
what came, as JSON.

    python scripts/zenoh_check.py --connect tcp/127.0.0.1:7448 [--prefix fisheye-depth]
        [--camera cam0] [--domain 0] [--count 3] [--timeout-s 30] [--raw] [--profile own,ros2]
        [--stall-s S] [--follow-s T]

The own profile (`<prefix>/<camera>/<stream>`) is checked as the SDK checks shared memory: the
header's version, sizes and payload length, read with a mirror of docs/wire.md. The ros2 profile
(rmw_zenoh's keys) is read with an independent ROS 2 reader: `rosbags`' Jazzy type store
deserializes the CDR and computes each type's RIHS01 hash, which must equal the key's; the
33-byte attachment (sequence, source time, GID) is checked against the message's stamp; the
liveliness tokens under `@ros2_lv/<domain>` are listed. Compressed images
(`sensor_msgs/CompressedImage`: JPEG frames, compressedDepth PNGs) are decoded with OpenCV. The
ros2 topics waited for are the gateway's defaults (`image_raw/compressed`,
`depth/compressedDepth`) or, with `--raw`, `image_raw` and `depth`; `--profile ros2` waits for
the ros2 profile alone (the gateway's default). Exits non-zero when something does not decode or
check.

Two behaviours for the back-pressure tests: `--stall-s S` is a remote that stalls (its first
sample's callback blocks Zenoh's receiving thread for S seconds; the counts then start again, so
the run completes only with samples that came after the stall, and the report gives the stall's
CLOCK_MONOTONIC window); `--follow-s T` stays subscribed for T seconds whatever came and reports
the ros2 depth topic's arrival times (CLOCK_MONOTONIC, comparable with another process's on the
same host) and how often its publisher's sequence number started again (a gateway restarted
under this subscriber).
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
import time

import cv2
import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore

WIRE_VERSION = 4
FRAME = struct.Struct("<IIQQQQIfIIII")  # 64 bytes
DEPTH_FIELDS = struct.Struct("<IIQQQQQIfIIfI32sQQQ")  # 128 bytes
CLOUD_FIELDS = struct.Struct("<IIQQQQQIfIIfIIIII32sQQQ")  # 144 bytes
SCALE = struct.Struct("<IIfffIQ")  # 32 bytes
CALIBRATION = struct.Struct("<IIII16s4d4dd16d")  # 232 bytes
SCALE_SOURCES = {0: "none", 1: "stereo"}

assert FRAME.size == 64 and DEPTH_FIELDS.size == 128 and CLOUD_FIELDS.size == 144
assert SCALE.size == 32 and CALIBRATION.size == 232


class Invalid(Exception):
    pass


def scale_of(data: bytes, offset: int) -> dict:
    source, flags, factor, confidence, log_sigma, points, age_ns = SCALE.unpack_from(data, offset)
    if source not in SCALE_SOURCES:
        raise Invalid(f"unknown scale source {source}")
    return {"source": SCALE_SOURCES[source], "stale": bool(flags & 1), "factor": factor,
            "points": points}


def own_message(stream: str, data: bytes) -> dict:
    """The summary of one own-profile message, after the checks the SDK makes."""
    if stream == "calibration":
        if len(data) != CALIBRATION.size:
            raise Invalid(f"calibration of {len(data)} bytes")
        fields = CALIBRATION.unpack(data)
        version, width, height, _, name = fields[:5]
        if version != WIRE_VERSION:
            raise Invalid(f"wire version {version}")
        return {"width": width, "height": height, "camera": name.rstrip(b"\0").decode(),
                "fx_px": fields[5]}
    if stream == "frame":
        f = FRAME.unpack_from(data)
        version, width, height, stride = f[0], f[8], f[9], f[10]
        if version != WIRE_VERSION or len(data) != FRAME.size + stride * height:
            raise Invalid(f"frame: version {version}, {width}x{height} stride {stride}, {len(data)} bytes")
        return {"sequence": f[2], "width": width, "height": height,
                "stamp_ns": f[4] or f[3]}  # realtime, else monotonic
    if stream == "depth":
        f = DEPTH_FIELDS.unpack_from(data)
        version, kind, width, height = f[0], f[1], f[9], f[10]
        header = DEPTH_FIELDS.size + SCALE.size
        if version != WIRE_VERSION or kind not in (0, 1) or len(data) != header + 4 * width * height:
            raise Invalid(f"depth: version {version}, {width}x{height}, {len(data)} bytes")
        depth = np.frombuffer(data, "<f4", offset=header)
        finite = depth[np.isfinite(depth)]
        return {"sequence": f[2], "frame_sequence": f[3], "width": width, "height": height,
                "model": f[13].rstrip(b"\0").decode(), "valid": int(finite.size),
                "median": float(np.median(finite)) if finite.size else None,
                "scale": scale_of(data, DEPTH_FIELDS.size), "stamp_ns": f[5] or f[4]}
    if stream == "cloud":
        f = CLOUD_FIELDS.unpack_from(data)
        version, width, height, stride, columns, rows = f[0], f[9], f[10], f[12], f[13], f[14]
        header = CLOUD_FIELDS.size + SCALE.size
        consistent = (stride >= 1 and columns == -(-width // stride) and rows == -(-height // stride))
        if version != WIRE_VERSION or not consistent or len(data) != header + 12 * columns * rows:
            raise Invalid(f"cloud: version {version}, {columns}x{rows}, {len(data)} bytes")
        return {"sequence": f[2], "columns": columns, "rows": rows, "stride": stride,
                "scale": scale_of(data, CLOUD_FIELDS.size)}
    raise Invalid(f"unknown stream {stream}")


def ros_type(dds_name: str) -> str:
    """`sensor_msgs::msg::dds_::Image_` -> `sensor_msgs/msg/Image`."""
    package, kind, _, message = dds_name.split("::")
    return f"{package}/{kind}/{message.rstrip('_')}"


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ros_message(store, name: str, data: bytes, attachment: bytes | None) -> dict:
    if attachment is None or len(attachment) != 33 or attachment[16] != 16:
        raise Invalid(f"{name}: attachment {attachment!r}")
    sequence, source_ns = struct.unpack_from("<qq", attachment)
    m = store.deserialize_cdr(data, name)
    out = {"sequence": sequence, "source_ns": source_ns, "gid": attachment[17:].hex()}
    if name == "sensor_msgs/msg/Image":
        if len(m.data) != m.step * m.height:
            raise Invalid(f"Image: {len(m.data)} bytes for step {m.step} x {m.height}")
        out.update(width=m.width, height=m.height, encoding=m.encoding, frame_id=m.header.frame_id,
                   stamp_ns=stamp_ns(m.header.stamp))
    elif name == "sensor_msgs/msg/CompressedImage":
        data = bytes(m.data)
        out.update(format=m.format, bytes=len(data), frame_id=m.header.frame_id,
                   stamp_ns=stamp_ns(m.header.stamp))
        if m.format == "jpeg":
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            if image is None:
                raise Invalid("CompressedImage: not a JPEG")
            out.update(height=image.shape[0], width=image.shape[1], channels=image.ndim,
                       mean=float(image.mean()))
        elif m.format == "16UC1; compressedDepth png":
            # compressed_depth_image_transport: int32 format, two float32 parameters, the PNG.
            if len(data) <= 12:
                raise Invalid("compressedDepth: no PNG after the 12-byte header")
            depth = cv2.imdecode(np.frombuffer(data[12:], np.uint8), cv2.IMREAD_UNCHANGED)
            if depth is None or depth.dtype != np.uint16:
                raise Invalid("compressedDepth: not a 16-bit PNG")
            valid = depth[depth > 0]
            out.update(height=depth.shape[0], width=depth.shape[1], valid=int(valid.size),
                       median_mm=float(np.median(valid)) if valid.size else None)
        else:
            raise Invalid(f"CompressedImage: unknown format {m.format!r}")
    elif name == "sensor_msgs/msg/PointCloud2":
        if len(m.data) != m.row_step * m.height:
            raise Invalid("PointCloud2: data size")
        out.update(points=m.width * m.height, fields=[f.name for f in m.fields],
                   point_step=m.point_step, frame_id=m.header.frame_id,
                   stamp_ns=stamp_ns(m.header.stamp))
    elif name == "sensor_msgs/msg/CameraInfo":
        out.update(width=m.width, height=m.height, distortion_model=m.distortion_model,
                   fx=float(m.k[0]), d=len(m.d), stamp_ns=stamp_ns(m.header.stamp))
    elif name == "tf2_msgs/msg/TFMessage":
        out.update(transforms=[(t.header.frame_id, t.child_frame_id) for t in m.transforms],
                   stamp_ns=stamp_ns(m.transforms[0].header.stamp) if m.transforms else None)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", required=True)
    parser.add_argument("--prefix", default="fisheye-depth")
    parser.add_argument("--camera", default="cam0")
    parser.add_argument("--domain", type=int, default=0)
    parser.add_argument("--count", type=int, default=3, help="messages per key before stopping")
    parser.add_argument("--timeout-s", type=float, default=30.0)
    parser.add_argument("--raw", action="store_true",
                        help="wait for the raw image topics (gateway --raw), not the compressed")
    parser.add_argument("--profile", default="own,ros2",
                        help="the profiles to wait for, comma-separated (own, ros2)")
    parser.add_argument("--stall-s", type=float, default=0.0,
                        help="block the first sample's callback this long, then count afresh")
    parser.add_argument("--follow-s", type=float, default=0.0,
                        help="stay subscribed this long and report the depth topic's arrivals")
    args = parser.parse_args()
    profiles = set(args.profile.split(","))

    store = get_typestore(Stores.ROS2_JAZZY)
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("connect/endpoints", json.dumps([args.connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)

    lock = threading.Lock()
    own: dict[str, dict] = {}
    ros: dict[str, dict] = {}
    errors: list[str] = []
    stall: dict[str, float] = {}
    depth_topic = f"/{args.camera}/{'depth' if args.raw else 'depth/compressedDepth'}"
    arrivals: list[float] = []
    resets = [0]

    def stall_once() -> None:
        """The first sample blocks this callback (Zenoh's receiving thread) for --stall-s."""
        if args.stall_s <= 0 or stall:
            return
        stall["start"] = time.monotonic()
        time.sleep(args.stall_s)
        with lock:
            stall["end"] = time.monotonic()
            own.clear()
            ros.clear()

    def on_own(sample) -> None:
        stall_once()
        stream = str(sample.key_expr).rsplit("/", 1)[-1]
        try:
            summary = own_message(stream, sample.payload.to_bytes())
        except (Invalid, struct.error) as error:
            with lock:
                errors.append(f"{sample.key_expr}: {error}")
            return
        with lock:
            entry = own.setdefault(stream, {"count": 0})
            entry["count"] += 1
            entry["last"] = summary

    def on_ros(sample) -> None:
        stall_once()
        arrived = time.monotonic()
        key = str(sample.key_expr)
        parts = key.split("/")
        domain, type_part, hash_part = parts[0], parts[-2], parts[-1]
        topic = "/" + "/".join(parts[1:-2])
        try:
            name = ros_type(type_part)
            expected_hash = store.hash_rihs01(name)
            attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
            summary = ros_message(store, name, sample.payload.to_bytes(), attachment)
        except Exception as error:  # noqa: BLE001  (any decoding failure is a finding)
            with lock:
                errors.append(f"{key}: {type(error).__name__}: {error}")
            return
        with lock:
            entry = ros.setdefault(topic, {"count": 0, "type": name, "domain": domain,
                                           "hash_matches": True, "sequence_gaps": 0})
            entry["hash_matches"] &= hash_part == expected_hash
            previous = entry.get("last")
            if previous is not None and summary["sequence"] <= previous["sequence"]:
                if topic == depth_topic:
                    resets[0] += 1  # a new publisher: the gateway was restarted
            elif previous is not None and summary["sequence"] != previous["sequence"] + 1:
                entry["sequence_gaps"] += 1
            if topic == depth_topic:
                arrivals.append(arrived)
            entry["count"] += 1
            entry["last"] = summary

    subscribers = [
        session.declare_subscriber(f"{args.prefix}/{args.camera}/*", on_own),
        session.declare_subscriber(f"{args.domain}/{args.camera}/**", on_ros),
        session.declare_subscriber(f"{args.domain}/tf_static/**", on_ros),
    ]
    own_wanted = ["frame", "depth", "cloud", "calibration"] if "own" in profiles else []
    images = (["image_raw", "depth"] if args.raw
              else ["image_raw/compressed", "depth/compressedDepth"])
    ros_wanted = [f"/{args.camera}/{topic}" for topic in images] + [
        f"/{args.camera}/points", f"/{args.camera}/camera_info", "/tf_static"]
    if "ros2" not in profiles:
        ros_wanted = []
    started = time.monotonic()
    deadline = started + max(args.timeout_s, args.follow_s + 1.0)
    complete = False
    while time.monotonic() < deadline:
        if args.follow_s > 0:
            # Following: stay for the whole time; complete once each key came.
            time.sleep(0.05)
            if time.monotonic() - started < args.follow_s:
                continue
        with lock:
            # The calibration comes once per subscription (history) and again on changes.
            complete = (all(own.get(s, {}).get("count", 0) >= (1 if s == "calibration" else args.count)
                            for s in own_wanted)
                        and all(ros.get(t, {}).get("count", 0) >= args.count for t in ros_wanted))
        if complete and (args.stall_s <= 0 or "end" in stall):
            break
        if args.follow_s <= 0:
            time.sleep(0.05)
        else:
            break
    tokens = []
    for reply in session.liveliness().get(f"@ros2_lv/{args.domain}/**", timeout=5):
        if reply.ok is not None:
            tokens.append(str(reply.ok.key_expr))
    for subscriber in subscribers:
        subscriber.undeclare()
    session.close()
    with lock:
        report = {"complete": complete, "own": own, "ros2": ros, "tokens": sorted(tokens),
                  "errors": errors}
        if args.stall_s > 0:
            report["stall"] = stall
        if args.follow_s > 0:
            report["follow"] = {"topic": depth_topic, "arrivals": arrivals,
                                "sequence_restarts": resets[0]}
    json.dump(report, sys.stdout, indent=1)
    print()
    return 0 if complete and not errors else 1


if __name__ == "__main__":
    sys.exit(main())
