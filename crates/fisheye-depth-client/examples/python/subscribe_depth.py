"""Subscribes to a fisheye-depth camera's depth stream from Python, zero-copy into numpy.

    pip install iceoryx2==0.10.0 numpy
    python subscribe_depth.py --camera cam0 [--prefix fisheye-depth] [--count 100]

Opens the same iceoryx2 services as the Rust client by their cross-language type names
(docs/wire.md); the ctypes mirror below must match the Rust `#[repr(C)]` layout exactly.
"""

import argparse
import ctypes
import sys
import time

import numpy as np

import iceoryx2 as iox2

WIRE_VERSION = 4
WIRE_VERSION_KEY = "fisheye-depth.wire-version"


class ScaleInfo(ctypes.Structure):
    """Mirror of `fisheye_depth_wire::ScaleInfo` (32 bytes, align 8): the metric scale."""

    SOURCES = {0: "none", 1: "stereo"}
    STALE = 1

    _fields_ = [
        ("source", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("factor", ctypes.c_float),
        ("confidence", ctypes.c_float),
        ("log_sigma", ctypes.c_float),
        ("points", ctypes.c_uint32),
        ("age_ns", ctypes.c_uint64),
    ]

    def describe(self) -> str:
        source = self.SOURCES.get(self.source)
        if source is None:
            return f"scale source {self.source}"
        if source == "none":
            return "relative"
        stale = f" stale {self.age_ns / 1e6:.0f} ms" if self.flags & self.STALE else ""
        return f"metric ({source} x{self.factor:.3f} conf {self.confidence:.2f}{stale})"


assert ctypes.sizeof(ScaleInfo) == 32 and ctypes.alignment(ScaleInfo) == 8


class DepthHeader(ctypes.Structure):
    """Mirror of `fisheye_depth_wire::DepthHeader` (160 bytes, align 8)."""

    _fields_ = [
        ("wire_version", ctypes.c_uint32),
        ("depth_kind", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("frame_sequence", ctypes.c_uint64),
        ("capture_timestamp_monotonic_ns", ctypes.c_uint64),
        ("capture_timestamp_realtime_ns", ctypes.c_uint64),
        ("source_timestamp_ns", ctypes.c_uint64),
        ("exposure_us", ctypes.c_uint32),
        ("gain", ctypes.c_float),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("scale_units_per_m", ctypes.c_float),
        ("non_finite_outputs", ctypes.c_uint32),
        ("model_id", ctypes.c_uint8 * 32),
        ("capture_to_inference_start_ns", ctypes.c_uint64),
        ("inference_ns", ctypes.c_uint64),
        ("postprocess_ns", ctypes.c_uint64),
        ("scale", ScaleInfo),
    ]

    @staticmethod
    def type_name() -> str:
        """The cross-language type name the Rust side declares."""
        return "fisheye_depth_DepthHeader_v4"


assert ctypes.sizeof(DepthHeader) == 160 and ctypes.alignment(DepthHeader) == 8


def open_depth(node, prefix: str, camera: str):
    """Opens the depth service and its event service; None while the service is not running."""
    name = iox2.ServiceName.new(f"{prefix}/{camera}/depth")
    verifier = iox2.AttributeVerifier.new().require(
        iox2.AttributeKey.new(WIRE_VERSION_KEY), iox2.AttributeValue.new(str(WIRE_VERSION))
    )
    try:
        service = (
            node.service_builder(name)
            .publish_subscribe(iox2.Slice[ctypes.c_float])
            .user_header(DepthHeader)
            .open_with_attributes(verifier)
        )
        event = node.service_builder(name).event().open()
    except iox2.PublishSubscribeOpenError as error:
        if "DoesNotExist" in str(error) or "DoesNotExist" in repr(error):
            return None
        raise
    except iox2.EventOpenError:
        return None
    return service, service.subscriber_builder().create(), event.listener_builder().create()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", default="fisheye-depth")
    parser.add_argument("--camera", default="cam0")
    parser.add_argument("--count", type=int, default=100, help="messages to receive (0: forever)")
    parser.add_argument("--timeout-s", type=float, default=10.0, help="give up after this long")
    parser.add_argument(
        "--idle-timeout-s", type=float, default=0.0, help="stop after this long without a message (0: never)"
    )
    parser.add_argument("--every", type=int, default=50, help="print every n-th message")
    args = parser.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    # An explicit default config: iceoryx2 then reads no config file and does not warn that it
    # found none (the Rust service and client do the same).
    node = iox2.NodeBuilder.new().config(iox2.config.default()).create(iox2.ServiceType.Ipc)

    received = lost = invalid = 0
    last_sequence = None
    deadline = time.monotonic() + args.timeout_s
    last_message = time.monotonic()
    connection = None
    # Ctrl-C ends the loop and still prints the summary (where iceoryx2 leaves SIGINT to Python).
    try:
        while (args.count == 0 or received < args.count) and time.monotonic() < deadline:
            if args.idle_timeout_s > 0 and time.monotonic() - last_message > args.idle_timeout_s:
                break
            if connection is None:
                connection = open_depth(node, args.prefix, args.camera)
                if connection is None:
                    time.sleep(0.05)
                    continue
            _service, subscriber, listener = connection
            sample = subscriber.receive()
            if sample is None:
                listener.timed_wait(iox2.Duration.from_millis(100))
                continue
            header = sample.user_header().contents
            # The element count from iceoryx2's own sample header: in iceoryx2 0.10 the
            # Python `sample.payload().len()` of a slice is its size in bytes, and a memoryview
            # built from it would reach past the payload.
            elements = sample.header.number_of_elements
            # Never trust the header's sizes: check them against the payload before indexing.
            if (
                header.wire_version != WIRE_VERSION
                or header.width * header.height != elements
                or header.scale.source not in ScaleInfo.SOURCES
            ):
                invalid += 1
                print(
                    f"invalid seq {header.sequence} wire_version {header.wire_version} "
                    f"{header.width}x{header.height} elements {elements}",
                    flush=True,
                )
                sample.delete()
                continue
            # A zero-copy view into shared memory, valid until the sample is released.
            values = (ctypes.c_float * elements).from_address(sample.payload_ptr)
            depth = np.ctypeslib.as_array(values).reshape(header.height, header.width)
            if last_sequence is not None and header.sequence > last_sequence:
                lost += header.sequence - last_sequence - 1
            last_sequence = header.sequence
            last_message = time.monotonic()
            received += 1
            if received == 1 or received % max(args.every, 1) == 0:
                print(
                    f"seq {header.sequence} {header.width}x{header.height} "
                    f"median {float(np.nanmedian(depth)):.3f} {header.scale.describe()} "
                    f"inference {header.inference_ns / 1e6:.2f} ms",
                    flush=True,
                )
            del depth, values
            sample.delete()
    except KeyboardInterrupt:
        pass

    print(f"RESULT received={received} lost={lost} invalid={invalid}")
    if args.count == 0:
        return 0 if received > 0 else 1
    return 0 if received >= args.count else 1


if __name__ == "__main__":
    sys.exit(main())
