"""Connects to a Foxglove WebSocket server as Foxglove does and prints what it serves.

    python scripts/foxglove_check.py ws://127.0.0.1:8765 [--messages 2] [--timeout-s 30]
    python scripts/foxglove_check.py ws://127.0.0.1:8765 --count-only --seconds 60

Speaks the protocol itself (subprotocol `foxglove.sdk.v1`): reads the server's advertisements,
subscribes to every channel, decodes each message with the protobuf schema the server
advertised (nothing compiled in), and prints one JSON object with, per topic, the schema name
and a summary of the last message: image size and encoding, the decoded pixel statistics, point
counts, calibration and transform fields. `--count-only` decodes nothing and reports messages
and bytes per second per topic over `--seconds` (a viewer that costs this machine little, for
measuring what the bridge sends). Compressed images (`foxglove.CompressedImage`: JPEG,
16-bit PNG depth) are decoded with OpenCV. Exits non-zero when a channel sent nothing in time.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import math
import struct
import sys

import cv2
import numpy as np
import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf import timestamp_pb2  # noqa: F401  (registers the well-known type)

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


def message_class(schema_name: str, schema_b64: str):
    """The protobuf class of an advertised channel, built from its FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64)).file
    pool = descriptor_pool.DescriptorPool()
    pending = list(files)
    names = {f.name for f in files}
    for dependency in {d for f in files for d in f.dependency} - names:
        # A well-known type (google/protobuf/timestamp.proto) the set may leave out.
        proto = descriptor_pb2.FileDescriptorProto()
        descriptor_pool.Default().FindFileByName(dependency).CopyToProto(proto)
        pending.insert(0, proto)
    while pending:  # add each file after its dependencies
        added = [f for f in pending if all(_has_file(pool, d) for d in f.dependency)]
        if not added:
            raise ValueError(f"{schema_name}: unresolved imports {[f.name for f in pending]}")
        for f in added:
            pool.Add(f)
            pending.remove(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def _has_file(pool, name: str) -> bool:
    try:
        pool.FindFileByName(name)
        return True
    except KeyError:
        return False


def finite(values: np.ndarray) -> np.ndarray:
    return values[np.isfinite(values)]


def summarise(schema: str, m) -> dict:
    """The fields a test or a person checks, per schema."""
    if schema == "fisheye_depth.DepthScale":
        return {"source": m["source"], "metric": m["metric"], "factor": m["factor"],
                "stamp_ns": m["timestamp"]["sec"] * 1_000_000_000 + m["timestamp"]["nsec"]}
    stamp = m.timestamp.seconds * 1_000_000_000 + m.timestamp.nanos if m.HasField("timestamp") else 0
    if schema == "foxglove.RawImage":
        out = {"frame_id": m.frame_id, "width": m.width, "height": m.height,
               "encoding": m.encoding, "step": m.step, "bytes": len(m.data), "stamp_ns": stamp}
        if m.encoding == "32FC1":
            depth = np.frombuffer(m.data, "<f4")
            valid = finite(depth)
            out.update(valid=int(valid.size),
                       median=float(np.median(valid)) if valid.size else math.nan)
        elif m.encoding in ("mono8", "rgb8"):
            pixels = np.frombuffer(m.data, np.uint8)
            out.update(mean=float(pixels.mean()), distinct=int(np.unique(pixels).size))
        return out
    if schema == "foxglove.CompressedImage":
        data = bytes(m.data)
        out = {"frame_id": m.frame_id, "format": m.format, "bytes": len(data), "stamp_ns": stamp}
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if image is None:
            return {**out, "decoded": False}
        out.update(decoded=True, width=image.shape[1], height=image.shape[0],
                   channels=1 if image.ndim == 2 else image.shape[2], dtype=str(image.dtype))
        if image.dtype == np.uint16:  # depth in millimetres, 0: none
            valid = image[image > 0]
            out.update(valid=int(valid.size),
                       median_mm=float(np.median(valid)) if valid.size else math.nan)
        else:
            out.update(mean=float(image.mean()), distinct=int(np.unique(image).size))
        return out
    if schema == "foxglove.PointCloud":
        fields = {f.name: f.offset for f in m.fields}
        points = len(m.data) // m.point_stride if m.point_stride else 0
        raw = np.frombuffer(m.data, np.uint8).reshape(points, m.point_stride)
        column = lambda name: raw[:, fields[name]:fields[name] + 4].copy().view("<f4")[:, 0]
        z, intensity = column("z"), column("intensity")
        return {"frame_id": m.frame_id, "fields": sorted(fields), "point_stride": m.point_stride,
                "points": points, "finite_points": int(np.isfinite(z).sum()),
                "intensity_min": float(intensity.min()) if points else math.nan,
                "intensity_max": float(intensity.max()) if points else math.nan, "stamp_ns": stamp}
    if schema == "foxglove.CameraCalibration":
        return {"frame_id": m.frame_id, "width": m.width, "height": m.height,
                "distortion_model": m.distortion_model, "d": list(m.D), "k": list(m.K),
                "p": list(m.P)}
    if schema == "foxglove.FrameTransform":
        t, r = m.translation, m.rotation
        return {"parent": m.parent_frame_id, "child": m.child_frame_id,
                "translation": [t.x, t.y, t.z], "rotation": [r.x, r.y, r.z, r.w]}
    return {"bytes": m.ByteSize()}


async def count_only(url: str, seconds: float) -> dict:
    """Subscribes to every channel and counts messages and bytes per topic for `seconds`."""
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        topics: dict[int, str] = {}
        subscriptions: dict[int, int] = {}
        counts: dict[str, list[int]] = {}
        loop = asyncio.get_running_loop()
        started = loop.time()
        deadline = started + seconds
        while (left := deadline - loop.time()) > 0:
            try:
                frame = await asyncio.wait_for(ws.recv(), left)
            except asyncio.TimeoutError:
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "advertise":
                    new = []
                    for channel in op["channels"]:
                        topics[channel["id"]] = channel["topic"]
                        subscription = len(subscriptions) + 1
                        subscriptions[subscription] = channel["id"]
                        new.append({"id": subscription, "channelId": channel["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if frame[0] != MESSAGE_DATA:
                continue
            (subscription,) = struct.unpack_from("<I", frame, 1)
            entry = counts.setdefault(topics[subscriptions[subscription]], [0, 0])
            entry[0] += 1
            entry[1] += len(frame) - 13
        elapsed = loop.time() - started
        report = {topic: {"messages_per_s": n / elapsed, "megabytes_per_s": b / elapsed / 1e6,
                          "bytes_per_message": b // max(n, 1)}
                  for topic, (n, b) in sorted(counts.items())}
        return {"seconds": elapsed, "topics": report,
                "total_megabytes_per_s": sum(t["megabytes_per_s"] for t in report.values())}


async def check(url: str, messages: int, timeout_s: float, stall_until: str | None = None) -> dict:
    # A stalled viewer: a small receive buffer and no reading once subscribed until the file
    # `stall_until` exists, so the server's queue for it fills and it must drop (not wait, not
    # queue without end).
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None,
                                  max_queue=1 if stall_until else 16) as ws:
        channels: dict[int, dict] = {}
        counts: dict[str, int] = {}
        summaries: dict[str, dict] = {}
        server_name = None
        subscriptions: dict[int, int] = {}

        async def handle(frame) -> None:
            nonlocal server_name
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "serverInfo":
                    server_name = op.get("name")
                elif op.get("op") == "advertise":
                    new = []
                    for channel in op["channels"]:
                        if channel["encoding"] == "json":
                            channel["class"] = None
                        else:
                            channel["class"] = message_class(channel["schemaName"], channel["schema"])
                        channels[channel["id"]] = channel
                        subscription = len(subscriptions) + 1
                        subscriptions[subscription] = channel["id"]
                        new.append({"id": subscription, "channelId": channel["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                return
            if frame[0] != MESSAGE_DATA:
                return
            subscription, log_time = struct.unpack_from("<IQ", frame, 1)
            channel = channels[subscriptions[subscription]]
            if channel["class"] is None:
                message = json.loads(frame[13:])
            else:
                message = channel["class"].FromString(frame[13:])
            topic = channel["topic"]
            counts[topic] = counts.get(topic, 0) + 1
            summaries[topic] = {"schema": channel["schemaName"], "log_time_ns": log_time,
                                **summarise(channel["schemaName"], message)}

        stalled = False

        async def run() -> None:
            nonlocal stalled
            async for frame in ws:
                await handle(frame)
                if stall_until and subscriptions and not stalled:
                    stalled = True
                    while not os.path.exists(stall_until):
                        await asyncio.sleep(0.1)
                    counts.clear()  # count what comes after the stall
                if channels and all(counts.get(c["topic"], 0) >= messages
                                    for c in channels.values()):
                    return

        try:
            await asyncio.wait_for(run(), timeout_s)
            complete = True
        except asyncio.TimeoutError:
            complete = False
        topics = sorted(c["topic"] for c in channels.values())
        return {"server": server_name, "subprotocol": ws.subprotocol, "complete": complete,
                "stalled": stalled,
                "topics": topics, "counts": counts, "messages": summaries}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url")
    parser.add_argument("--messages", type=int, default=2, help="messages to wait for per channel")
    parser.add_argument("--timeout-s", type=float, default=30.0)
    parser.add_argument("--stall-until", metavar="FILE",
                        help="once subscribed, read nothing until FILE exists (a stalled "
                             "viewer), then count only what comes after")
    parser.add_argument("--count-only", action="store_true",
                        help="decode nothing: messages and bytes per second per topic")
    parser.add_argument("--seconds", type=float, default=30.0, help="how long --count-only counts")
    args = parser.parse_args()
    if args.count_only:
        print(json.dumps(asyncio.run(count_only(args.url, args.seconds)), indent=1))
        return 0
    report = asyncio.run(check(args.url, args.messages, args.timeout_s, args.stall_until))
    print(json.dumps(report, indent=1, default=float))
    if not report["complete"]:
        missing = [t for t in report["topics"] if report["counts"].get(t, 0) < args.messages]
        print(f"foxglove_check: no message in {args.timeout_s} s on {missing or 'any channel'}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
