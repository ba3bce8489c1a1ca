"""VQ-VAE training CLI: runs, writes a self-describing checkpoint, resumes exactly; the export's
ONNX graphs match torch and the onnxruntime codec reconstructs like the torch model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from dsposer_ros.data.body_repr import encode_body
from dsposer_ros.evaluation.body_reconstruction import OnnxBodyCodec, reconstruct
from dsposer_ros.training import export_vqvae
from dsposer_ros.training.body_data import synthetic_takes
from dsposer_ros.training.train_vqvae import main

TINY = [
    "--data",
    "synthetic",
    "--synthetic-takes",
    "4",
    "--synthetic-frames",
    "60",
    "--width",
    "16",
    "--code-dim",
    "8",
    "--codebook-size",
    "16",
    "--depth",
    "1",
    "--batch",
    "8",
    "--eval-every",
    "2",
    "--warmup",
    "2",
    "--threads",
    "1",
    "--no-progress",
    "--device",
    "cpu",
]


def _log(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


def test_train_then_resume_continues_the_same_run(tmp_path: Path) -> None:
    main(["--out", str(tmp_path / "a"), "--steps", "3", *TINY])
    ckpt = torch.load(tmp_path / "a" / "ckpt.pt", weights_only=False)
    assert ckpt["step"] == 3 and ckpt["model_config"]["codebook_size"] == 16
    assert set(ckpt["loss_weights"]) >= {"position", "velocity", "acceleration", "commitment"}
    assert float(ckpt["model"]["body_std"].min()) > 0
    main(["--out", str(tmp_path / "a"), "--steps", "6", *TINY])
    main(["--out", str(tmp_path / "b"), "--steps", "6", *TINY])
    resumed, straight = _log(tmp_path / "a"), _log(tmp_path / "b")
    assert [r["step"] for r in resumed] == [2, 3, 4, 6]
    assert resumed[-1]["loss"] == straight[-1]["loss"]  # seeded, generators in the checkpoint
    assert all(np.isfinite(r["val_mpjpe_cm"]) for r in resumed)


def test_export_parity_and_onnx_codec(tmp_path: Path) -> None:
    main(["--out", str(tmp_path / "run"), "--steps", "4", *TINY])
    export_vqvae.main(["--ckpt", str(tmp_path / "run" / "ckpt.pt"), "--out", str(tmp_path / "m")])
    meta = json.loads((tmp_path / "m" / "body_vqvae.json").read_text())
    assert meta["tokens"] == 40 and meta["codebook_size"] == 16 and meta["body_dim"] == 132
    import onnx

    props = {
        p.key: p.value for p in onnx.load(str(tmp_path / "m" / "body_decoder.onnx")).metadata_props
    }
    assert json.loads(props[export_vqvae.METADATA_KEY])["model_config"]["codebook_size"] == 16
    import onnxruntime as ort

    reach = meta["decoder_reach_frames"]
    assert reach == 1 + 2 * (1 + 1) + 2  # depth 1: one residual block of dilation 1 per stage
    dec = ort.InferenceSession(str(tmp_path / "m" / "body_decoder.onnx"))
    tail = dec.run(None, {"codes": np.arange(40, dtype=np.int64)[None, -(2 + reach) :] % 16})[0]
    whole = dec.run(None, {"codes": np.arange(40, dtype=np.int64)[None] % 16})[0]
    assert tail.shape == (1, 2 + reach, 132)  # the time axis is dynamic
    np.testing.assert_allclose(tail[:, -2:], whole[:, -2:], atol=1e-5)
    # and the decoder on code distributions: one-hot ones decode as their codes
    expected = ort.InferenceSession(str(tmp_path / "m" / meta["expected_decoder_file"]))
    onehot = np.eye(16, dtype=np.float32)[np.arange(40)[None] % 16]
    np.testing.assert_allclose(expected.run(None, {"code_probs": onehot})[0], whole, atol=1e-5)
    model, _ = export_vqvae.load_checkpoint(tmp_path / "run" / "ckpt.pt")
    takes = synthetic_takes(3, 40, seed=9)
    joints = np.stack([t[1] for t in takes])
    rot6d = np.stack([t[2] for t in takes])
    head = np.stack([t[3] for t in takes])
    body = encode_body(joints, rot6d, head).body
    res = export_vqvae.check_parity(model, tmp_path / "m", body)
    assert res["codes_equal_fraction"] == 1.0 and res["max_abs_decoded"] < 1e-4
    codec = OnnxBodyCodec(tmp_path / "m", threads=1)
    pos, rot, codes = reconstruct(codec, joints, rot6d, head)
    assert pos.shape == joints.shape and rot.shape == (3, 40, 22, 3, 3)
    with torch.no_grad():
        assert np.array_equal(codes, model.encode(torch.from_numpy(body)).numpy())


def _cosine(peak: float, progress: float) -> float:
    return peak * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * progress)))


def test_resume_schedule_restart_warms_up_again_from_the_resumed_step(tmp_path: Path) -> None:
    run, plain = tmp_path / "run", tmp_path / "plain"
    for out in (run, plain):
        main(["--out", str(out), "--steps", "4", "--lr", "1e-3", *TINY])
    main(["--out", str(run), "--steps", "8", "--lr", "4e-4", "--resume-schedule", "restart", *TINY])
    main(["--out", str(plain), "--steps", "8", "--lr", "4e-4", *TINY])
    assert torch.load(run / "ckpt.pt", weights_only=False)["schedule_origin"][0] == 4
    restarted = {r["step"]: r["lr"] for r in _log(run)}
    continued = {r["step"]: r["lr"] for r in _log(plain)}
    # step 6 is the 2nd update of the new schedule (warm-up 2): the new peak; step 8 half-way
    assert np.isclose(restarted[6], 4e-4) and np.isclose(restarted[8], _cosine(4e-4, 0.5))
    # the default keeps the first run's origin: step 6 is half-way through steps 2..8
    assert np.isclose(continued[6], _cosine(4e-4, 0.5))
    # a later plain resume keeps the restarted schedule's origin
    main(["--out", str(run), "--steps", "10", "--lr", "4e-4", *TINY])
    assert torch.load(run / "ckpt.pt", weights_only=False)["schedule_origin"][0] == 4
    assert np.isclose(_log(run)[-1]["lr"], _cosine(4e-4, 0.75))
