#!/usr/bin/env python3
"""Record the camera a student was trained on in its ONNX file (`training_camera` metadata).

  python models/set_training_camera.py models/student-r18-320x192.onnx \
      --sensor-yaml models/training-camera.yaml

The service resamples a camera whose lens differs into this one and maps the depth back
(crates/fisheye-depth/src/infer/lens.rs, docs/lenses.md). `fisheye_distill.export
--training-camera` writes the same entry at export; this script adds it to a file exported
without it. The graph and the weights are left as they are; the file is rewritten
deterministically in place (or to --out).
"""

from __future__ import annotations

import argparse
import hashlib
import pathlib
import sys

import onnx

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "training"))

from fisheye_distill.data import read_sensor_yaml  # noqa: E402
from fisheye_distill.export import TRAINING_CAMERA_KEY  # noqa: E402


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model", type=pathlib.Path)
    p.add_argument("--sensor-yaml", type=pathlib.Path, required=True,
                   help="EuRoC sensor.yaml of the training frames' camera")
    p.add_argument("--out", type=pathlib.Path, help="default: rewrite MODEL")
    a = p.parse_args(argv)
    camera, _ = read_sensor_yaml(a.sensor_yaml)
    model = onnx.load(str(a.model))
    props = {entry.key: entry.value for entry in model.metadata_props}
    props[TRAINING_CAMERA_KEY] = camera.training_camera_json()
    onnx.helper.set_model_props(model, props)
    data = model.SerializeToString(deterministic=True)
    out = a.out or a.model
    out.write_bytes(data)
    print(f"wrote {out} ({len(data)} bytes, sha256 {hashlib.sha256(data).hexdigest()})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
