"""Body diffusion training: the denoiser's shapes, the torch noise mirror of the numpy schedule,
the CLI (runs, resumes exactly, two processes follow one), and the export's torch/ONNX parity."""

from __future__ import annotations

import hashlib
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers.generator_windows import K, write_windows

from dsposer_ros.inference.body_condition import COND_DIM
from dsposer_ros.inference.discrete_diffusion import MaskReplaceSchedule
from dsposer_ros.training import export_generator
from dsposer_ros.training.body_diffusion import BodyDenoiser, DiffusionConfig, forward_noise
from dsposer_ros.training.train_generator import main


@pytest.fixture(scope="module")
def windows(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("gen")
    return write_windows(d / "train.npz", 24, 0), write_windows(d / "val.npz", 8, 1)


def tiny(windows: tuple[Path, Path], *extra: str) -> list[str]:
    train, val = windows
    return [
        "--data", str(train), "--val", str(val), "--num-steps", "10", "--width", "16",
        "--layers", "1", "--heads", "2", "--token-dim", "8", "--cond-embed", "8",
        "--batch", "8", "--eval-every", "2", "--mpjpe-every", "2", "--mpjpe-steps", "2",
        "--mpjpe-windows", "4", "--warmup", "2", "--threads", "1", "--no-progress",
        "--device", "cpu", *extra,
    ]  # fmt: skip


def _log(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


def test_denoiser_gives_log_probabilities_per_frame() -> None:
    cfg = DiffusionConfig(codebook_size=32, num_steps=10, width=16, layers=1, heads=2)
    model = BodyDenoiser(cfg).eval()
    tokens = torch.randint(0, 33, (3, 40))
    out = model(tokens, torch.tensor([1, 5, 10]), torch.randn(3, 40, COND_DIM))
    assert out.shape == (3, 40, 32)
    assert torch.allclose(out.exp().sum(-1), torch.ones(3, 40), atol=1e-5)


def test_torch_noise_follows_the_numpy_schedule() -> None:
    schedule = MaskReplaceSchedule(10, 8, 0.9)
    z0 = torch.full((40_000, 4), 3)
    t = torch.full((40_000,), 6)
    zt = forward_noise(z0, t, schedule, torch.Generator().manual_seed(0))
    freq = torch.bincount(zt.flatten(), minlength=9).double() / zt.numel()
    want = schedule.forward_probs(np.array([3]), np.array([6]))[0]
    assert np.allclose(freq.numpy(), want, atol=4e-3)


def test_train_then_resume_continues_the_same_run(
    tmp_path: Path, windows: tuple[Path, Path]
) -> None:
    main(["--out", str(tmp_path / "a"), "--steps", "2", *tiny(windows)])
    ckpt = torch.load(tmp_path / "a" / "ckpt.pt", weights_only=False)
    assert ckpt["step"] == 2 and ckpt["model_config"]["codebook_size"] == K
    assert float(ckpt["model"]["cond_std"].min()) > 0
    main(["--out", str(tmp_path / "a"), "--steps", "4", *tiny(windows)])
    main(["--out", str(tmp_path / "b"), "--steps", "4", *tiny(windows)])
    resumed, straight = _log(tmp_path / "a"), _log(tmp_path / "b")
    assert [r["step"] for r in resumed] == [2, 4]
    assert resumed[-1]["loss"] == straight[-1]["loss"]  # seeded, generator states saved
    assert all(np.isfinite(r["val_mpjpe_cm"]) and 0 <= r["val_token_acc"] <= 1 for r in resumed)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_two_processes_follow_the_one_process_loss_curve(
    tmp_path: Path, windows: tuple[Path, Path]
) -> None:
    args = tiny(windows, "--steps", "4", "--eval-every", "1", "--mpjpe-every", "0")
    args += ["--dropout", "0"]  # dropout masks differ per rank
    main(["--out", str(tmp_path / "one"), *args])
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc_per_node",
        "2", "--master_addr", "127.0.0.1", "--master_port", str(_free_port()), "-m",
        "dsposer_ros.training.train_generator", "--out", str(tmp_path / "two"), *args,
    ]  # fmt: skip
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    one = [r["loss"] for r in _log(tmp_path / "one")]
    two = [r["loss"] for r in _log(tmp_path / "two")]
    assert len(one) == len(two) == 4 and one[0] != one[-1]
    torch.testing.assert_close(torch.tensor(two), torch.tensor(one), rtol=1e-4, atol=1e-6)


def _trained_export(tmp_path: Path, windows: tuple[Path, Path], steps: int) -> Path:
    """Train the tiny model for `steps` into tmp_path/run and export it to tmp_path/model."""
    main(["--out", str(tmp_path / "run"), "--steps", str(steps), *tiny(windows)])
    out = tmp_path / "model"
    export_generator.main(
        ["--ckpt", str(tmp_path / "run" / "ckpt.pt"), "--out", str(out), "--vqvae",
         str(Path("models/body_vqvae").resolve()), "--parity-data", str(windows[1])]
    )  # fmt: skip
    return out


def test_export_parity_and_json(tmp_path: Path, windows: tuple[Path, Path]) -> None:
    out = _trained_export(tmp_path, windows, 2)
    meta = json.loads((out / "body_generator.json").read_text())
    assert meta["kind"] == "diffusion" and meta["window"] == 40
    assert meta["parity"]["max_abs_log_prob"] < 1e-3
    assert np.asarray(meta["default_offsets_m"]).shape == (22, 3)
    assert meta["schedule"]["num_steps"] == 10 and set(meta["defaults"]) == {
        "steps", "samples", "guidance", "uncertainty"
    }  # fmt: skip
    assert (out / meta["vqvae"]["path"] / "body_decoder.onnx").is_file()
    expected = out / meta["vqvae"]["path"] / meta["vqvae"]["expected_decoder_file"]
    assert hashlib.sha256(expected.read_bytes()).hexdigest() == meta["vqvae"][
        "expected_decoder_sha256"]  # fmt: skip
    import onnx

    props = {p.key: p.value for p in onnx.load(str(out / "denoiser.onnx")).metadata_props}
    assert json.loads(props[export_generator.METADATA_KEY])["model_config"]["width"] == 16


def test_init_from_an_export_starts_from_its_weights(
    tmp_path: Path, windows: tuple[Path, Path]
) -> None:
    out = _trained_export(tmp_path, windows, 2)
    trained = torch.load(tmp_path / "run" / "ckpt.pt", weights_only=False)["model"]
    # different architecture flags on the command line: the export's config wins
    main(["--out", str(tmp_path / "tuned"), "--steps", "1", *tiny(windows), "--width", "32",
          "--init-from", str(out), "--lr", "0"])  # fmt: skip
    tuned = torch.load(tmp_path / "tuned" / "ckpt.pt", weights_only=False)
    assert tuned["model_config"]["width"] == 16
    assert tuned["train_args"]["init_from"] == str(out)
    for key, value in trained.items():  # lr 0: one step leaves every weight as exported
        torch.testing.assert_close(tuned["model"][key], value, rtol=0, atol=1e-6, msg=key)


def test_init_from_refuses_a_graph_of_another_model(
    tmp_path: Path, windows: tuple[Path, Path]
) -> None:
    from dsposer_ros.training.onnx_init import OnnxInitError, state_dict_from_onnx

    out = _trained_export(tmp_path, windows, 1)
    other = BodyDenoiser(DiffusionConfig(codebook_size=K, num_steps=10, width=16, layers=2,
                                         heads=2, token_dim=8, cond_dim_embed=8))
    with pytest.raises(OnnxInitError):
        state_dict_from_onnx(other, out / "denoiser.onnx")
