"""Data-parallel training: two CPU processes under torchrun (gloo, loopback) follow the loss curve
of one process on the same global batch."""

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


def test_two_processes_follow_the_one_process_loss_curve(tmp_path: Path) -> None:
    main(["--out", str(tmp_path / "one"), *TINY])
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
        "dsposer_ros.training.train_vqvae",
        "--out",
        str(tmp_path / "two"),
        *TINY,
    ]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    one, two = _losses(tmp_path / "one"), _losses(tmp_path / "two")
    assert len(one) == len(two) == 4
    assert one[0] != one[-1]  # it trains
    torch.testing.assert_close(torch.tensor(two), torch.tensor(one), rtol=1e-4, atol=1e-6)
    a = torch.load(tmp_path / "one" / "ckpt.pt", weights_only=False)
    b = torch.load(tmp_path / "two" / "ckpt.pt", weights_only=False)
    assert b["world_size"] == 2
    torch.testing.assert_close(
        b["model"]["quantiser.codebook"], a["model"]["quantiser.codebook"], rtol=1e-4, atol=1e-5
    )
