"""Train the body VQ-VAE on stride-1 body windows (one process, or many under torchrun).

    python -m dsposer_ros.training.train_vqvae --out out/vqvae --max-minutes 20
    torchrun --nproc_per_node 2 -m dsposer_ros.training.train_vqvae --out out/vqvae --batch 256

--batch is the global batch: under torchrun each of the W processes takes batch / W windows of
every step's batch (dsposer_ros/training/distributed.py), so W processes follow the same loss
curve as one. Writes DIR/ckpt.pt (self-describing: model config, loss weights, training
arguments, normalisation inside the model's buffers, step, optimiser and generator states) and
DIR/log.jsonl; re-running with the same --out resumes from DIR/ckpt.pt, on the checkpoint's LR
schedule, or with --resume-schedule restart on a new warm-up and cosine over this run's
--max-minutes (to continue a finished run: e.g. --lr 1e-3 --warmup 100 --max-minutes 30).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from dsposer_ros.training.body_data import TakeFrames, batch_windows, from_arrays, synthetic_takes
from dsposer_ros.training.body_vqvae import (
    BodyVQVAE,
    LossWeights,
    VQVAEConfig,
    forward_kinematics,
    reconstruction_losses,
)
from dsposer_ros.training.distributed import (
    DistContext,
    all_reduce_max,
    all_reduce_mean,
    exit_process,
    run_trainer,
    shard,
    unwrap,
    wrap_model,
)
from dsposer_ros.training.run_log import RunLog, out_of_time
from dsposer_ros.training.schedule import lr_at

CKPT_NAME = "ckpt.pt"
MIN_STD = 0.01  # floor of the normalisation std (some dims are constant, e.g. upper_chest)
# Arguments that shape the model or the data: a resumed run takes them from the checkpoint.
FIXED_ARGS = ("data", "window", "synthetic_takes", "synthetic_frames", "seed", "val_stride")


def load_frames(split: str, args: argparse.Namespace, stride: int = 1) -> TakeFrames:
    if args.data == "synthetic":
        n = args.synthetic_takes if split == "train" else max(2, args.synthetic_takes // 4)
        takes = synthetic_takes(n, args.synthetic_frames, seed={"train": 0}.get(split, 1))
        return from_arrays(takes, args.window, stride)
    from dsposer_ros.data.windows import load_takes

    takes = load_takes(split, cache_dir=args.cache_dir)
    return from_arrays(
        [(t.name, t.joints, t.joint_rot6d, t.head) for t in takes], args.window, stride
    )


def fit_normalisation(
    data: TakeFrames, n: int = 20000, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-dimension mean/std of body vectors over up to n random training windows."""
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, data.num_windows, (min(n, data.num_windows),), generator=g)
    body, _ = batch_windows(data, data.starts[idx])
    flat = body.reshape(-1, body.shape[-1]).double()
    return flat.mean(0).float(), flat.std(0).clamp(min=MIN_STD).float()


@torch.no_grad()
def evaluate(model: BodyVQVAE, data: TakeFrames, batch: int = 512) -> dict[str, float]:
    """Reconstruction through the codebook on every window of data: MPJPE (cm, FK with the
    window's own bone offsets), codes used and their perplexity."""
    model.eval()
    err_sum, n, counts = 0.0, 0, torch.zeros(model.cfg.codebook_size)
    for i in range(0, data.num_windows, batch):
        body, off = batch_windows(data, data.starts[i : i + batch])
        codes = model.encode(body)
        rec = model.decode(codes)
        d = forward_kinematics(rec, off) - forward_kinematics(body, off)
        err_sum += float(d.norm(dim=-1).mean(dim=(1, 2)).sum())
        n += body.shape[0]
        counts += torch.bincount(codes.flatten(), minlength=counts.numel()).float()
    model.train()
    p = counts / counts.sum().clamp(min=1)
    return {
        "val_mpjpe_cm": 100 * err_sum / max(n, 1),
        "val_codes_used": int((counts > 0).sum()),
        "val_perplexity": float(torch.exp(-(p * torch.log(p + 1e-10)).sum())),
    }


def schedule_origin(ckpt: dict | None, mode: str, step: int, elapsed_s: float) -> tuple[int, float]:
    """Where the LR schedule (and the --max-minutes cap) counts from. "continue" keeps the
    checkpoint's origin (the first run's start), so a resume goes on where the curve was;
    "restart" begins a new warm-up and cosine at the resumed step, over this run's --steps
    (still the total step count) and --max-minutes (this run's training time)."""
    if mode == "restart":
        return step, elapsed_s
    if ckpt is None:
        return 0, 0.0
    origin = ckpt.get("schedule_origin", (0, 0.0))
    return int(origin[0]), float(origin[1])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data", choices=["bandai", "synthetic"], default="bandai")
    p.add_argument("--synthetic-takes", type=int, default=8)
    p.add_argument("--synthetic-frames", type=int, default=120)
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument("--window", type=int, default=40)
    p.add_argument("--val-stride", type=int, default=20, help="window stride of the val split")
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--code-dim", type=int, default=64)
    p.add_argument("--codebook-size", type=int, default=512)
    p.add_argument("--stages", type=int, default=2)
    p.add_argument("--depth", type=int, default=2)
    p.add_argument("--stride", type=int, default=1, help="temporal stride per stage (paper: 1)")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--batch", type=int, default=64, help="global batch (windows per step)")
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--weight-decay", type=float, default=0.0)
    p.add_argument("--w-position", type=float, default=LossWeights.position)
    p.add_argument("--w-velocity", type=float, default=LossWeights.velocity)
    p.add_argument("--w-acceleration", type=float, default=LossWeights.acceleration)
    p.add_argument("--w-commitment", type=float, default=LossWeights.commitment)
    p.add_argument("--eval-every", type=int, default=500)
    p.add_argument(
        "--max-minutes",
        type=float,
        default=None,
        help="stop (and save) after this much training time; also the LR horizon",
    )
    p.add_argument(
        "--resume-schedule",
        choices=["continue", "restart"],
        default="continue",
        help="on resume: continue the checkpoint's LR schedule, or restart warm-up and cosine "
        "at the resumed step, with --max-minutes counting this run's time",
    )
    p.add_argument("--seed", type=int, default=0)
    # One thread: on 2 shared cores a second intra-op thread spins more than it computes.
    p.add_argument("--threads", type=int, default=1, help="torch threads per process")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    p.add_argument("--no-progress", action="store_true")
    return p


def _config(args: argparse.Namespace) -> VQVAEConfig:
    return VQVAEConfig(
        window=args.window,
        width=args.width,
        code_dim=args.code_dim,
        codebook_size=args.codebook_size,
        stages=args.stages,
        depth=args.depth,
        stride=args.stride,
        seed=args.seed,
    )


def _weights(args: argparse.Namespace) -> LossWeights:
    return LossWeights(
        position=args.w_position,
        velocity=args.w_velocity,
        acceleration=args.w_acceleration,
        commitment=args.w_commitment,
    )


def train(args: argparse.Namespace, ctx: DistContext) -> list[dict]:
    """The training loop; returns the records written to log.jsonl by this call."""
    torch.set_num_threads(args.threads)
    ckpt_path = args.out / CKPT_NAME
    ckpt = torch.load(ckpt_path, weights_only=False) if ckpt_path.exists() else None
    if ckpt is not None:  # the checkpoint decides everything that shapes the model and data
        for k in FIXED_ARGS:
            setattr(args, k, ckpt["train_args"][k])
        cfg = VQVAEConfig(**ckpt["model_config"])
        weights = LossWeights(**ckpt["loss_weights"])
    else:
        cfg, weights = _config(args), _weights(args)
    torch.manual_seed(args.seed)
    t0 = time.time()
    train_data = load_frames("train", args)
    val_data = load_frames("val", args, stride=args.val_stride)
    model = BodyVQVAE(cfg)
    if ckpt is None:
        model.set_normalisation(*fit_normalisation(train_data, seed=args.seed))
    if ctx.is_main:
        print(
            f"train {train_data.num_windows} windows ({len(train_data.names)} takes), val "
            f"{val_data.num_windows}, loaded in {time.time() - t0:.0f}s; model "
            f"{model.num_params() / 1e6:.2f} M parameters (decoder "
            f"{model.num_params(model.decoder) / 1e6:.2f} M), world size {ctx.world_size}"
        )
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    batch_gen = torch.Generator().manual_seed(args.seed + 1)  # the global batch, alike on ranks
    code_gen = torch.Generator().manual_seed(args.seed + 2)  # codebook resets, alike on ranks
    step, elapsed_s = 0, 0.0
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        step, elapsed_s = ckpt["step"], ckpt.get("elapsed_s", 0.0)
        batch_gen.set_state(ckpt["batch_generator"])
        code_gen.set_state(ckpt["code_generator"])
        if ctx.is_main:
            print(f"resumed at step {step}")
    origin = schedule_origin(ckpt, args.resume_schedule, step, elapsed_s)
    net = wrap_model(model, ctx)
    t_start = time.time()

    def now() -> float:
        return all_reduce_max(elapsed_s + time.time() - t_start)

    def save() -> None:
        if not ctx.is_main:
            return
        tmp = ckpt_path.with_suffix(".tmp")
        torch.save(
            {
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "step": step,
                "elapsed_s": elapsed_s + time.time() - t_start,
                "model_config": cfg.to_dict(),
                "loss_weights": weights.to_dict(),
                "train_args": {
                    k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
                },
                "world_size": ctx.world_size,
                "schedule_origin": origin,
                "batch_generator": batch_gen.get_state(),
                "code_generator": code_gen.get_state(),
            },
            tmp,
        )
        tmp.replace(ckpt_path)

    run_log = RunLog(args.out, ctx, args, step, "train-vqvae")
    net.train()
    while step < args.steps:
        idx = torch.randint(0, train_data.num_windows, (args.batch,), generator=batch_gen)
        body, offsets = batch_windows(train_data, train_data.starts[shard(idx, ctx)])
        body, offsets = body.to(ctx.device), offsets.to(ctx.device)
        rec, _, commit, perplexity = net(body, code_gen)
        terms = reconstruction_losses(rec, body, offsets, weights)
        loss = terms["total"] + weights.commitment * commit
        elapsed = now()
        for group in opt.param_groups:
            group["lr"] = lr_at(step, args, elapsed, origin)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
        run_log.bar.update(1)
        timed_out = out_of_time(args, elapsed, origin[1])
        if run_log.due(step, timed_out):
            rec_ = {
                "step": step,
                "loss": all_reduce_mean(loss.item()),
                "position_cm": 100 * all_reduce_mean(terms["position"].item()),
                "commitment": all_reduce_mean(commit.item()),
                "perplexity": float(perplexity),
                "lr": opt.param_groups[0]["lr"],
                "elapsed_s": round(elapsed, 1),
            }
            run_log.record(rec_, lambda: evaluate(unwrap(net), val_data), save)
        if timed_out:
            run_log.stopping(step)
            break
    return run_log.close(save)


def main(argv: list[str] | None = None) -> int:
    return run_trainer(train, build_parser().parse_args(argv))


if __name__ == "__main__":
    exit_process(main())
