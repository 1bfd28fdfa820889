import numpy as np
import onnx
import torch

from fisheye_distill.compress import distillation_losses, main, pruned
from fisheye_distill.export import build_onnx, graph_name
from fisheye_distill.networks import DepthStudent, channels
from test_distributed import write_sequence
from test_export import run_onnx, trained_looking_student


def test_pruning_at_full_width_keeps_the_network_exactly():
    wide = trained_looking_student()
    same = pruned(wide, 1.0).eval()
    x = torch.rand(1, 1, 64, 96)
    with torch.no_grad():
        assert torch.equal(wide(x)[0], same(x)[0])


def test_half_width_keeps_the_largest_channels_and_quarter_of_the_work():
    wide = trained_looking_student()
    with torch.no_grad():
        # Make channel 5 of the first stream the strongest by far: it must survive.
        wide.encoder.encoder.conv1.weight[5] *= 100.0
    narrow = pruned(wide, 0.5).eval()
    enc, dec = channels(0.5)
    assert narrow.encoder.encoder.conv1.out_channels == enc[0] == 32
    assert narrow.decoder.convs["dispconv_0"].conv.in_channels == dec[0] == 8
    kept = narrow.encoder.encoder.conv1.weight
    assert any(torch.equal(kept[i], wide.encoder.encoder.conv1.weight[5]) for i in range(32))
    wide_params = sum(p.numel() for p in wide.parameters())
    narrow_params = sum(p.numel() for p in narrow.parameters())
    assert 0.2 < narrow_params / wide_params < 0.3
    with torch.no_grad():
        out = narrow(torch.rand(2, 1, 64, 96))
    assert out[0].shape == (2, 1, 64, 96)


def test_a_half_width_student_exports_with_the_contract_and_matches_torch():
    narrow = pruned(trained_looking_student(), 0.5).eval()
    model = build_onnx(narrow, "test", height_px=96, width_px=160)
    assert model.graph.name == graph_name(0.5) == "student_r18w50"
    x = np.random.default_rng(1).random((1, 1, 96, 160), dtype=np.float32)
    with torch.no_grad():
        expected = narrow(torch.from_numpy(x))[0].numpy()
    got = run_onnx(model, np.repeat(x, 3, axis=1))
    assert got.shape == (1, 1, 96, 160)
    assert np.abs(got - expected).max() < 1e-4


def test_the_losses_vanish_when_the_light_student_matches_the_wide_one_and_the_teacher():
    sigmoid = torch.rand(2, 1, 32, 48) * 0.8 + 0.1
    teacher = 9.99 * sigmoid + 0.01
    teacher[:, :, :4] = float("nan")
    parts = distillation_losses(sigmoid, sigmoid, teacher, 0.5)
    assert float(parts["total"]) < 1e-5
    moved = distillation_losses(sigmoid * 0.5, sigmoid, teacher, 0.5)
    assert float(moved["wide"]) > 0.1 and float(moved["sd"]) > 0.0


def test_the_weights_scale_their_own_terms():
    torch.manual_seed(0)
    sigmoid = torch.rand(2, 1, 32, 48) * 0.8 + 0.1
    wide = torch.rand(2, 1, 32, 48) * 0.8 + 0.1
    teacher = torch.rand(2, 1, 32, 48) * 5.0 + 0.1
    base = distillation_losses(sigmoid, wide, teacher, 0.5)
    teacher_alone = distillation_losses(sigmoid, wide, teacher, 0.5, wide_weight=0.0)
    edges = distillation_losses(sigmoid, wide, teacher, 0.5, gradient_weight=3.0)
    expected = 0.5 * (base["sd"] + base["gm"])
    assert abs(float(teacher_alone["total"] - expected)) < 1e-6
    assert abs(float(edges["total"] - base["total"] - 0.5 * 2.0 * base["gm"])) < 1e-6


def test_the_command_trains_saves_and_resumes(tmp_path):
    synthetic_sequence = tmp_path / "seq"
    write_sequence(synthetic_sequence, frames=6)
    wide = tmp_path / "wide.pt"
    torch.save({"depth": DepthStudent().state_dict(), "step": 0}, wide)
    out = tmp_path / "run"
    args = ["--wide", str(wide), "--data", str(synthetic_sequence), "--out", str(out),
            "--batch", "2", "--image-width", "96", "--image-height", "64", "--threads", "1",
            "--save-every", "2", "--max-frames", "6"]
    assert main(args + ["--steps", "2"]) == 0
    assert main(args + ["--steps", "3", "--resume"]) == 0
    state = torch.load(out / "student.pt", weights_only=False)
    assert state["step"] == 3 and state["width"] == 0.5
    steps = [int(line.split('"step": ')[1].split(",")[0])
             for line in (out / "log.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3]
    # A later run starts from the light checkpoint itself, not from the pruned wide student.
    again = tmp_path / "again"
    args2 = [a if a != str(out) else str(again) for a in args]
    assert main(args2 + ["--steps", "1", "--init", str(out / "depth-00002.pt"),
                         "--lr", "0"]) == 0
    first = torch.load(again / "depth-00001.pt", weights_only=True)["depth"]
    saved = torch.load(out / "depth-00002.pt", weights_only=True)["depth"]
    assert all(torch.equal(first[k], saved[k]) for k in saved)
    # --decoder-lr-scale 0: the encoder learns, the decoder stays as it started.
    frozen = tmp_path / "frozen"
    args3 = [a if a != str(out) else str(frozen) for a in args]
    assert main(args3 + ["--steps", "1", "--init", str(out / "depth-00002.pt"),
                         "--decoder-lr-scale", "0"]) == 0
    after = torch.load(frozen / "depth-00001.pt", weights_only=True)["depth"]
    decoder = [k for k in saved if k.startswith("decoder.") and saved[k].is_floating_point()]
    encoder = [k for k in saved if k.startswith("encoder.") and k.endswith("conv1.weight")]
    assert decoder and encoder
    assert all(torch.equal(after[k], saved[k]) for k in decoder)
    assert any(not torch.equal(after[k], saved[k]) for k in encoder)


def test_int8_stored_weights_run_in_float32_and_come_back_through_import_and_quantize():
    import importlib.util

    from conftest import REPO_ROOT
    from fisheye_distill.export import store_weights_int8
    from fisheye_distill.import_onnx import _initialisers

    narrow = pruned(trained_looking_student(), 0.5).eval()
    full = build_onnx(narrow, "test", height_px=96, width_px=160)
    stored = store_weights_int8(build_onnx(narrow, "test", height_px=96, width_px=160))
    assert any(t.data_type == onnx.TensorProto.INT8 for t in stored.graph.initializer)
    assert stored.ByteSize() < 0.3 * full.ByteSize()
    x = np.repeat(np.random.default_rng(2).random((1, 1, 96, 160), dtype=np.float32), 3, axis=1)
    reference, got = run_onnx(full, x), run_onnx(stored, x)
    # Weights rounded to 1/254 of each channel's range: the output moves by well under 1 %.
    assert 0 < np.abs(got - reference).max() < 0.01
    # The training side reads the dequantized weights back exactly.
    weights = _initialisers(stored)
    name = "encoder.encoder.layer1.0.conv1.weight"
    q = next(t for t in stored.graph.initializer if t.name == f"{name}.int8")
    scale = next(t for t in stored.graph.initializer if t.name == f"{name}.scale")
    expected = onnx.numpy_helper.to_array(q).astype(np.float32) * onnx.numpy_helper.to_array(scale)
    assert np.array_equal(weights[name], expected)
    # models/quantize.py folds the Cast and the Mul into float32 weights before quantizing.
    spec = importlib.util.spec_from_file_location("quantize", REPO_ROOT / "models/quantize.py")
    quantize = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(quantize)
    casts = quantize.fold_float16_casts(stored)
    scales = quantize.fold_constant_muls(stored)
    assert casts == scales > 0
    assert not any(n.op_type in ("Cast", "Mul") for n in stored.graph.node)
    assert np.abs(run_onnx(stored, x) - got).max() < 1e-5
