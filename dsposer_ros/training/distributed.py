"""Data-parallel training under ``torchrun`` (DistributedDataParallel), for any trainer here.

    torchrun --nproc_per_node 4 -m dsposer_ros.training.train_vqvae --out DIR ...

One process per device; gloo on CPU, NCCL on GPUs. Without torchrun's environment (RANK,
WORLD_SIZE, ...) everything here degrades to one process, so a trainer has one code path.

A trainer draws each step's *global* batch of indices with a generator seeded alike on every rank,
and each rank keeps its contiguous share (``shard``). DDP averages gradients over ranks, so with
equal shares and mean-reduced losses a step is the same step one process takes on the whole
global batch (up to floating-point summation order). Only rank 0 writes checkpoints and logs.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
import torch.distributed as dist
from torch import Tensor, nn


@dataclass(frozen=True)
class DistContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    backend: str = ""  # "" when not distributed

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str = "auto", timeout_s: float = 300.0) -> DistContext:
    """Join the process group torchrun describes (env://), or return a one-process context.

    device: "auto" (CUDA when present, one GPU per local rank, else CPU), "cpu" or "cuda".
    The backend follows the device: NCCL for CUDA, gloo for CPU.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    use_cuda = torch.cuda.is_available() if device == "auto" else device == "cuda"
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    dev = torch.device(f"cuda:{local_rank}" if use_cuda else "cpu")
    if use_cuda:
        torch.cuda.set_device(dev)
    if world <= 1:
        return DistContext(device=dev)
    backend = "nccl" if use_cuda else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(
            backend, init_method="env://", timeout=datetime.timedelta(seconds=timeout_s)
        )
    return DistContext(dist.get_rank(), dist.get_world_size(), local_rank, dev, backend)


def cleanup(ctx: DistContext, finished: bool = True) -> None:
    """Leave the process group; after a finished run, once every rank is done (so no rank tears
    gloo down while rank 0 still saves). After an error, leave at once: a failed rank would never
    reach the barrier."""
    if ctx.distributed and dist.is_initialized():
        if finished:
            dist.barrier()
        dist.destroy_process_group()


def run_trainer(train: Callable[[argparse.Namespace, DistContext], object],
                args: argparse.Namespace) -> int:
    """A trainer's main: join the process group (or not), make args.out on rank 0, check that
    --batch splits over the ranks, train, and leave the group (after a barrier if it finished)."""
    ctx = init_distributed(args.device)
    if ctx.is_main:
        args.out.mkdir(parents=True, exist_ok=True)
    if args.batch % ctx.world_size:
        raise SystemExit(
            f"--batch {args.batch} must be divisible by the world size {ctx.world_size}"
        )
    finished = False
    try:
        train(args, ctx)
        finished = True
    finally:
        cleanup(ctx, finished)
    return 0


def exit_process(code: int) -> None:
    """End a trainer run from ``__main__``. Under torchrun, skip the interpreter's teardown: with
    torch 2.13 a gloo rank that has left its process group still aborts in C++ static destructors
    about one run in twenty ("terminate called without an active exception", exit -6), after its
    work is saved, and torchrun then reports the whole run as failed. Files are closed by then."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def shard(global_batch: Tensor, ctx: DistContext, dim: int = 0) -> Tensor:
    """This rank's contiguous share of a global batch along ``dim`` (size divisible by world)."""
    n = global_batch.shape[dim]
    if n % ctx.world_size:
        raise ValueError(f"global batch {n} is not divisible by the world size {ctx.world_size}")
    size = n // ctx.world_size
    return global_batch.narrow(dim, ctx.rank * size, size)


def wrap_model(model: nn.Module, ctx: DistContext) -> nn.Module:
    """DDP around the model when distributed (buffers are kept in step by the model itself)."""
    model.to(ctx.device)
    if not ctx.distributed:
        return model
    ids = [ctx.device.index] if ctx.device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids, broadcast_buffers=False)


def unwrap(model: nn.Module) -> nn.Module:
    """The module inside a DDP wrapper (for state_dict, export, evaluation)."""
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def _active() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def all_reduce_sum(t: Tensor) -> Tensor:
    """Sum of t over ranks (t itself in one process)."""
    if _active():
        t = t.clone()
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t


def all_reduce_mean(value: float, device: torch.device | None = None) -> float:
    """Mean of a Python scalar over ranks (for logging)."""
    if not _active():
        return float(value)
    t = torch.tensor([float(value)], dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return float(t.item()) / dist.get_world_size()


def all_reduce_max(value: float, device: torch.device | None = None) -> float:
    """Largest value of a Python scalar over ranks (e.g. elapsed time, so ranks agree)."""
    if not _active():
        return float(value)
    t = torch.tensor([float(value)], dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return float(t.item())


def all_gather_cat(t: Tensor, dim: int = 0) -> Tensor:
    """Rank-ordered concatenation of equal-shaped tensors from every rank (t in one process)."""
    if not _active():
        return t
    parts = [torch.empty_like(t) for _ in range(dist.get_world_size())]
    dist.all_gather(parts, t.contiguous())
    return torch.cat(parts, dim=dim)


def barrier(ctx: DistContext) -> None:
    if ctx.distributed:
        dist.barrier()
