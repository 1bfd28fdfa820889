import numpy as np
import onnx
import onnxruntime as ort
import torch

from fisheye_distill.export import build_onnx
from fisheye_distill.networks import DepthStudent


def trained_looking_student() -> DepthStudent:
    """An untrained student with non-trivial BatchNorm statistics, so that folding is tested."""
    torch.manual_seed(3)
    student = DepthStudent()
    for m in student.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.3, 1.0)
            m.bias.data.uniform_(-0.1, 0.1)
    return student.eval()


def run_onnx(model: onnx.ModelProto, x: np.ndarray) -> np.ndarray:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(model.SerializeToString(), options,
                                   providers=["CPUExecutionProvider"])
    return session.run(None, {"image": x})[0]


def test_export_matches_the_contract_and_torch():
    student = trained_looking_student()
    model = build_onnx(student, "test")
    graph = model.graph
    assert [i.name for i in graph.input] == ["image"]
    assert [o.name for o in graph.output] == ["disparity"]
    dims = lambda v: [d.dim_value for d in v.type.tensor_type.shape.dim]  # noqa: E731
    assert dims(graph.input[0]) == [1, 3, 384, 640]
    assert dims(graph.output[0]) == [1, 1, 384, 640]
    assert graph.node[-1].op_type == "Sigmoid"
    assert not any(n.op_type == "BatchNormalization" for n in graph.node)
    x = np.random.default_rng(0).random((1, 1, 384, 640), dtype=np.float32)
    x3 = np.repeat(x, 3, axis=1)
    with torch.no_grad():
        expected = student(torch.from_numpy(x))[0].numpy()
    got = run_onnx(model, x3)
    assert got.shape == (1, 1, 384, 640)
    assert np.abs(got - expected).max() < 1e-4


def test_the_command_exports_at_the_training_size_unless_told_otherwise(tmp_path, capsys):
    import pytest

    from fisheye_distill.export import main

    checkpoint = tmp_path / "depth.pt"
    torch.save({"depth": DepthStudent().state_dict(), "step": 0}, checkpoint)
    out = tmp_path / "student.onnx"
    assert main([str(checkpoint), "--out", str(out), "--trained-at", "320x192"]) == 0
    model = onnx.load(str(out))
    dims = [d.dim_value for d in model.graph.input[0].type.tensor_type.shape.dim]
    assert dims == [1, 3, 192, 320]
    assert {p.key: p.value for p in model.metadata_props}["trained_size"] == "320x192"
    assert "no --training-camera" in capsys.readouterr().err
    # The training camera, for the service's lens resampling (docs/lenses.md).
    import json
    import pathlib
    sensor = pathlib.Path(__file__).resolve().parents[2] / "models" / "training-camera.yaml"
    assert main([str(checkpoint), "--out", str(out), "--trained-at", "320x192",
                 "--training-camera", str(sensor)]) == 0
    props = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    camera = json.loads(props["training_camera"])
    assert camera == {"model": "kannala-brandt", "fx": 294.0, "fy": 294.0, "cx": 319.2,
                      "cy": 200.4, "k": [-0.013, 0.0021, -0.0005, 3e-05], "width": 640,
                      "height": 400}
    # Another size is still possible, with a warning.
    assert main([str(checkpoint), "--out", str(out), "--trained-at", "320x192",
                 "--width", "640", "--height", "384"]) == 0
    assert "depth is worse at another size" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(checkpoint), "--out", str(out), "--trained-at", "320by192"])
