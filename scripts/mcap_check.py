"""Reads an MCAP file as Foxglove and ROS 2 tools do and prints what each channel holds.

    python scripts/mcap_check.py FILE.mcap

Decodes every message with the `mcap` package's own decoders (`mcap-ros2-support` for CDR with
`ros2msg` schemas, `mcap-protobuf-support` for protobuf with FileDescriptorSet schemas; nothing
compiled in), and prints one JSON object: the file's profile and, per topic, the schema name,
the message count, whether every message's own stamp equals its log time, and a summary of the
last message (image size, encoding and pixel statistics, point count and fields with the value
ranges, calibration, transforms, the depth scale's JSON). Exits non-zero when a message does not decode.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory


def stamp_ns(stamp) -> int:
    """Nanoseconds of a ROS `builtin_interfaces/Time` or a protobuf `Timestamp`."""
    if hasattr(stamp, "nanosec"):
        return stamp.sec * 1_000_000_000 + stamp.nanosec
    return stamp.seconds * 1_000_000_000 + stamp.nanos


def image_summary(m) -> dict:
    encoding = m.encoding
    data = bytes(m.data)
    out = {
        "width": m.width,
        "height": m.height,
        "encoding": encoding,
        "step": m.step,
        "bytes": len(data),
        "frame_id": m.header.frame_id if hasattr(m, "header") else m.frame_id,
    }
    if encoding == "mono8":
        pixels = np.frombuffer(data, dtype=np.uint8)
        out.update(min=int(pixels.min()), max=int(pixels.max()), mean=float(pixels.mean()))
    elif encoding == "32FC1":
        depth = np.frombuffer(data, dtype="<f4")
        finite = depth[np.isfinite(depth)]
        out.update(
            finite=int(finite.size),
            positive=int((finite > 0).sum()),
            median=float(np.median(finite)) if finite.size else None,
        )
    return out


def points_summary(m, ros: bool) -> dict:
    data = bytes(m.data)
    stride = m.point_step if ros else m.point_stride
    fields = [(f.name, f.offset) for f in m.fields]
    count = len(data) // stride if stride else 0
    values = np.frombuffer(data[: count * stride], dtype="<f4").reshape(count, stride // 4)
    out = {
        "count": count,
        "fields": [name for name, _ in fields],
        "point_stride": stride,
        "nan": int(np.isnan(values).sum()),
        "frame_id": m.header.frame_id if ros else m.frame_id,
    }
    for name, offset in fields:
        column = values[:, offset // 4] if count else np.zeros(0)
        out[f"{name}_min"] = float(column.min()) if count else None
        out[f"{name}_max"] = float(column.max()) if count else None
    if ros:
        out.update(
            width=m.width,
            height=m.height,
            row_step=m.row_step,
            is_dense=bool(m.is_dense),
            datatypes=[f.datatype for f in m.fields],
        )
    return out


def calibration_summary(m, ros: bool) -> dict:
    # ROS 2 names the matrices d, k, p; Foxglove's schema D, K, P.
    d, k, p = (m.d, m.k, m.p) if ros else (m.D, m.K, m.P)
    return {
        "width": m.width,
        "height": m.height,
        "distortion_model": m.distortion_model,
        "d": list(d),
        "k": list(k),
        "p": list(p),
        "frame_id": m.header.frame_id if ros else m.frame_id,
    }


def transform_summary(t, ros: bool) -> dict:
    if ros:
        parent, child = t.header.frame_id, t.child_frame_id
        translation, rotation = t.transform.translation, t.transform.rotation
    else:
        parent, child = t.parent_frame_id, t.child_frame_id
        translation, rotation = t.translation, t.rotation
    q = [rotation.x, rotation.y, rotation.z, rotation.w]
    return {
        "parent": parent,
        "child": child,
        "translation": [translation.x, translation.y, translation.z],
        "quaternion_norm": math.sqrt(sum(v * v for v in q)),
    }


class JsonDecoderFactory(McapDecoderFactory):
    """JSON messages (the depth scale), as Foxglove decodes them: the payload is the object."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def summarize(schema_name: str, decoded) -> tuple[dict, list[int]]:
    """A summary of one decoded message and the stamps it carries."""
    ros = "/msg/" in schema_name
    if schema_name in ("sensor_msgs/msg/Image", "foxglove.RawImage"):
        stamp = decoded.header.stamp if ros else decoded.timestamp
        return image_summary(decoded), [stamp_ns(stamp)]
    if schema_name in ("sensor_msgs/msg/PointCloud2", "foxglove.PointCloud"):
        stamp = decoded.header.stamp if ros else decoded.timestamp
        return points_summary(decoded, ros), [stamp_ns(stamp)]
    if schema_name in ("sensor_msgs/msg/CameraInfo", "foxglove.CameraCalibration"):
        stamp = decoded.header.stamp if ros else decoded.timestamp
        return calibration_summary(decoded, ros), [stamp_ns(stamp)]
    if schema_name == "tf2_msgs/msg/TFMessage":
        transforms = [transform_summary(t, True) for t in decoded.transforms]
        return {"transforms": transforms}, [stamp_ns(t.header.stamp) for t in decoded.transforms]
    if schema_name == "foxglove.FrameTransform":
        return {"transforms": [transform_summary(decoded, False)]}, [stamp_ns(decoded.timestamp)]
    if schema_name == "std_msgs/msg/String":
        # The ROS 2 profile's depth scale: the same JSON as the Foxglove profile's, in `data`.
        decoded = json.loads(decoded.data)
        schema_name = "fisheye_depth.DepthScale"
    if schema_name == "fisheye_depth.DepthScale":
        stamp = decoded["timestamp"]
        return decoded, [stamp["sec"] * 1_000_000_000 + stamp["nsec"]]
    return {"unknown_schema": True}, []


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file")
    args = parser.parse_args()
    topics: dict[str, dict] = {}
    with open(args.file, "rb") as stream:
        reader = make_reader(
            stream, decoder_factories=[Ros2DecoderFactory(), ProtobufDecoderFactory(), JsonDecoderFactory()]
        )
        profile = reader.get_header().profile
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            summary, stamps = summarize(schema.name, decoded)
            entry = topics.setdefault(
                channel.topic,
                {
                    "schema": schema.name,
                    "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding,
                    "metadata": dict(channel.metadata),
                    "count": 0,
                    "stamps_are_log_time": True,
                    "log_times_increase": True,
                    "first_log_time": message.log_time,
                    "last_log_time": message.log_time,
                },
            )
            entry["count"] += 1
            entry["stamps_are_log_time"] &= all(s == message.log_time for s in stamps)
            entry["log_times_increase"] &= message.log_time >= entry["last_log_time"]
            entry["last_log_time"] = message.log_time
            entry["last"] = summary
    json.dump({"profile": profile, "topics": topics}, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
