"""Data-parallel training: two CPU processes under torchrun (gloo, loopback) follow the loss curve
of one process on the same global batch, for the VQ-VAE, the imputer and the body regressor."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from dsposer_ros.training.distributed import DistContext, all_gather_cat, all_reduce_sum, shard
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
    "--stages",
    "1",
    "--batch",
    "8",
    "--steps",
    "4",
    "--eval-every",
    "1",
    "--warmup",
    "2",
    "--threads",
    "1",
    "--no-progress",
    "--device",
    "cpu",
]


def test_shard_takes_contiguous_equal_shares() -> None:
    batch = torch.arange(12)
    parts = [shard(batch, DistContext(rank=r, world_size=3)) for r in range(3)]
    assert torch.equal(torch.cat(parts), batch)
    with pytest.raises(ValueError):
        shard(torch.arange(7), DistContext(rank=0, world_size=2))
    # one process: the collectives are the identity
    t = torch.ones(3)
    assert torch.equal(all_reduce_sum(t), t) and torch.equal(all_gather_cat(t), t)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _losses(run: Path) -> list[float]:
    return [json.loads(line)["loss"] for line in (run / "log.jsonl").read_text().splitlines()]


def _torchrun(module: str, args: list[str]) -> None:
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nnodes",
        "1",
        "--nproc_per_node",
        "2",
        "--master_addr",
        "127.0.0.1",
        "--master_port",
        str(_free_port()),
        "-m",
        module,
        *args,
    ]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]


def _same_curve(one_dir: Path, two_dir: Path, steps: int) -> tuple[dict, dict]:
    one, two = _losses(one_dir), _losses(two_dir)
    assert len(one) == len(two) == steps
    assert one[0] != one[-1]  # it trains
    torch.testing.assert_close(torch.tensor(two), torch.tensor(one), rtol=1e-4, atol=1e-6)
    a = torch.load(one_dir / "ckpt.pt", weights_only=False)
    b = torch.load(two_dir / "ckpt.pt", weights_only=False)
    assert b["world_size"] == 2
    return a, b


def test_two_processes_follow_the_one_process_loss_curve(tmp_path: Path) -> None:
    main(["--out", str(tmp_path / "one"), *TINY])
    _torchrun("dsposer_ros.training.train_vqvae", ["--out", str(tmp_path / "two"), *TINY])
    a, b = _same_curve(tmp_path / "one", tmp_path / "two", 4)
    torch.testing.assert_close(
        b["model"]["quantiser.codebook"], a["model"]["quantiser.codebook"], rtol=1e-4, atol=1e-5
    )


IMPUTER = ["--data", "synthetic", "--synthetic-n", "32", "--members", "2", "--d-model", "16",
           "--n-heads", "2", "--enc-layers", "1", "--dec-layers", "1", "--batch", "4",
           "--eval-every", "1", "--window", "12", "--threads", "1", "--steps", "4",
           "--device", "cpu"]  # fmt: skip


@pytest.mark.parametrize("formulation", ["residual", "mae"])
def test_imputer_training_in_two_processes_is_the_one_process_run(
    tmp_path: Path, formulation: str
) -> None:
    from dsposer_ros.training import train_imputer

    extra = ["--formulation", formulation, "--reveal-prob", "0.5"]
    train_imputer.main(["--out", str(tmp_path / "one"), *IMPUTER, *extra])
    _torchrun("dsposer_ros.training.train_imputer", ["--out", str(tmp_path / "two"), *IMPUTER,
                                                     *extra])  # fmt: skip
    a, b = _same_curve(tmp_path / "one", tmp_path / "two", 4)
    for k, v in a["model"].items():
        torch.testing.assert_close(b["model"][k], v, rtol=1e-4, atol=1e-5)


def test_regressor_training_in_two_processes_is_the_one_process_run(tmp_path: Path) -> None:
    from helpers.regressor_windows import write_windows

    from dsposer_ros.training import train_regressor

    write_windows(tmp_path / "train.npz", 8, seed=0)
    write_windows(tmp_path / "val.npz", 3, seed=1)
    args = ["--data", str(tmp_path / "train.npz"), "--val", str(tmp_path / "val.npz"),
            "--width", "16", "--layers", "1", "--heads", "2", "--ff", "16", "--batch", "4",
            "--eval-every", "1", "--warmup", "2", "--threads", "1", "--no-progress",
            "--steps", "4", "--dropout", "0", "--device", "cpu"]  # fmt: skip
    train_regressor.main(["--out", str(tmp_path / "one"), *args])
    _torchrun("dsposer_ros.training.train_regressor", ["--out", str(tmp_path / "two"), *args])
    _same_curve(tmp_path / "one", tmp_path / "two", 4)
