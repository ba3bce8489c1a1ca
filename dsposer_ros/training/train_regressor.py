"""Train the deterministic body regressor (training/body_regressor.py) on the prebuilt generator
windows (training/generator_data.py: imputed hands under mixed visibility regimes).

    nice -n 10 python -m dsposer_ros.training.train_regressor \
        --data out/generator/train.npz --val out/generator/val.npz --out out/regressor \
        --max-minutes 15

Conditions come from inference.body_condition on the imputed hands, per window one of the
--guidance modes (default "mean": deterministic), with --head-only-share of the windows given
no hand at all (head_only_condition), so one model also gives the head-only row. Writes
DIR/ckpt.pt (self-describing: config, loss weights, training arguments, normalisation in the
model's buffers, step, optimiser and generator states) and DIR/log.jsonl; re-running with the same
--out resumes from DIR/ckpt.pt, on the checkpoint's LR schedule or, with --resume-schedule
restart, on a new warm-up and cosine over this run's --max-minutes (as train_vqvae).

Data-parallel under torchrun (training.distributed): every rank draws the same global batch and
its conditions, and trains on its share; only rank 0 evaluates, logs and saves.

With --refine-data (and --refine-val) the model is the body refiner (training/body_refiner.py)
instead: it gets, beside the conditions, the diffusion generator's body for the window (from
training/refiner_data.py: per window one of its settings at random, with --borrow-residuals made
as wrong as the generator is off its training windows) and learns the correction. With
--init-from-regressor it starts as that trained regressor instead and gives the body itself
(training/body_refiner.py, output form "body"); the model's size then comes from that checkpoint.

    nice -n 10 python -m dsposer_ros.training.train_regressor \
        --data out/refine/train.npz --val out/refine/val.npz --out out/refiner \
        --refine-data out/refine/train_generated.npz \
        --refine-val out/refine/val_generated.npz --head-only-share 0 --batch 64 \
        --eval-every 500 --max-minutes 35 --borrow-residuals 2
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from dsposer_ros.inference.body_condition import (
    GUIDANCE_MODES,
    UNCERTAINTY_TYPES,
    condition_features,
    head_only_condition,
    select_variance,
)
from dsposer_ros.training.body_model_start import starting_model
from dsposer_ros.training.body_refiner import borrowed_residuals
from dsposer_ros.training.body_regressor import RegressorConfig
from dsposer_ros.training.body_vqvae import LossWeights, forward_kinematics, reconstruction_losses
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
from dsposer_ros.training.train_vqvae import schedule_origin

CKPT_NAME = "ckpt.pt"
KEYS = ("head", "mean", "aleatoric", "epistemic", "body", "offsets")
COND_STD_FLOOR = 0.05
BODY_STD_FLOOR = 0.01  # as the VQ-VAE: some 6D dims are constant
FIXED_ARGS = ("data", "guidance", "embedding_uncertainty", "head_only_share", "seed",
              "refine_data", "init_from_regressor", "init_from")  # fmt: skip
GENERATED = "generated/"  # key prefix of the generator's bodies (refiner training)


def load_windows(
    path: Path, limit: int | None = None, generated: Path | None = None
) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:
        data = {k: f[k][:limit] for k in KEYS}
    if generated is not None:
        with np.load(generated, allow_pickle=False) as f:
            for k in f.files:
                data[GENERATED + k] = f[k][:limit]
                if len(data[GENERATED + k]) != len(data["head"]):
                    raise SystemExit(f"{generated}: {k} does not match the windows of {path}")
    return data


def settings_of(data: dict[str, np.ndarray]) -> list[str]:
    return sorted(k[len(GENERATED):] for k in data if k.startswith(GENERATED))


def generated_bodies(
    data: dict[str, np.ndarray], idx: np.ndarray, rng: np.random.Generator | None,
    setting: str | None = None,
) -> np.ndarray:  # fmt: skip
    """The generator's bodies (len(idx), T, 132) of windows idx: of `setting`, or per window one
    of the file's settings at random."""
    if setting is not None:
        return data[GENERATED + setting][idx].astype(np.float32)
    settings = settings_of(data)
    pick = rng.integers(0, len(settings), size=len(idx))  # type: ignore[union-attr]
    stacked = np.stack([data[GENERATED + s][idx] for s in settings])
    return stacked[pick, np.arange(len(idx))].astype(np.float32)


def window_conditions(
    data: dict[str, np.ndarray],
    idx: np.ndarray,
    modes: tuple[str, ...],
    head_only_share: float,
    rng: np.random.Generator,
    uncertainty: str = "random",
) -> np.ndarray:
    """Conditions (len(idx), T, 62) of windows idx: each a random one of `modes`, a share of
    them head only. uncertainty: the variance type of sampled/embedded modes, or "random"."""
    head = data["head"][idx]
    mean = data["mean"][idx]
    out = np.empty((*head.shape[:-1], 62), dtype=np.float32)
    choice = rng.integers(0, len(modes), size=len(idx))
    for m, mode in enumerate(modes):
        sel = np.flatnonzero(choice == m)
        if not sel.size:
            continue
        kind = UNCERTAINTY_TYPES[rng.integers(0, 3)] if uncertainty == "random" else uncertainty
        var = select_variance(data["aleatoric"][idx[sel]], data["epistemic"][idx[sel]], kind)
        out[sel] = condition_features(head[sel], mean[sel], var, mode, rng)
    blind = rng.uniform(size=len(idx)) < head_only_share
    if blind.any():
        out[blind] = head_only_condition(head[blind])
    return out


def fit_normalisation(
    data: dict[str, np.ndarray], args: argparse.Namespace, n: int = 4096
) -> tuple[torch.Tensor, ...]:
    rng = np.random.default_rng(args.seed + 10)
    idx = rng.choice(len(data["head"]), size=min(n, len(data["head"])), replace=False)
    cond = window_conditions(data, idx, args.guidance, args.head_only_share, rng)
    cond = cond.reshape(-1, cond.shape[-1]).astype(np.float64)
    body = data["body"][idx].reshape(-1, data["body"].shape[-1]).astype(np.float64)
    if settings_of(data):  # the refiner: statistics of its input body and of the residual
        body_in = generated_bodies(data, idx, rng).reshape(body.shape).astype(np.float64)
        body, residual = body_in, body - body_in
    stats = [cond.mean(0), np.maximum(cond.std(0), COND_STD_FLOOR), body.mean(0),
             np.maximum(body.std(0), BODY_STD_FLOOR)]  # fmt: skip
    if settings_of(data):
        stats.append(np.maximum(residual.std(0), BODY_STD_FLOOR))
    return tuple(torch.tensor(x, dtype=torch.float32) for x in stats)


def predict(
    model: torch.nn.Module, cond: torch.Tensor, generated: torch.Tensor | None
) -> torch.Tensor:
    return model(cond) if generated is None else model(cond, generated)


@torch.no_grad()
def val_mpjpe_cm(
    model: torch.nn.Module | None, data: dict, cond: np.ndarray, batch: int = 512,
    generated: np.ndarray | None = None,
) -> float:  # fmt: skip
    """MPJPE (cm) of the model on conditions cond (N, T, 62) of the windows in data (the head
    joint on the headset; a yaw turn does not change distances, so this is the world figure).
    generated: the generator's bodies (N, T, 132), for the refiner; model None scores those."""
    if model is not None:
        model.eval()
    err, n = 0.0, 0
    for i in range(0, len(cond), batch):
        gen = None if generated is None else torch.from_numpy(generated[i : i + batch])
        pred = gen if model is None else predict(model, torch.from_numpy(cond[i : i + batch]), gen)
        body = torch.from_numpy(data["body"][i : i + batch].astype(np.float32))
        off = torch.from_numpy(data["offsets"][i : i + batch])
        d = forward_kinematics(pred, off) - forward_kinematics(body, off)
        err += float(d.norm(dim=-1).mean(dim=(1, 2)).sum())
        n += len(pred)
    if model is not None:
        model.train()
    return 100 * err / max(n, 1)


def val_conditions(val: dict, args: argparse.Namespace) -> dict[str, np.ndarray]:
    idx = np.arange(len(val["head"]))
    out = {"mean": window_conditions(val, idx, ("mean",), 0.0, np.random.default_rng(0))}
    out["head_only"] = head_only_condition(val["head"])
    for mode in args.guidance:
        if mode != "mean":
            rng = np.random.default_rng(0)
            out[mode] = window_conditions(val, idx, (mode,), 0.0, rng, args.val_uncertainty)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True, help="training windows (.npz)")
    p.add_argument("--val", type=Path, required=True, help="validation windows (.npz)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--limit", type=int, default=None, help="at most this many training windows")
    p.add_argument(
        "--guidance",
        type=lambda s: tuple(s.split(",")),
        default=("mean",),
        help=f"comma-separated modes mixed in training, of {GUIDANCE_MODES}",
    )
    p.add_argument(
        "--embedding-uncertainty",
        default="random",
        choices=("random", *UNCERTAINTY_TYPES),
        help="variance type of the embedding/sample/dropout windows in training",
    )
    p.add_argument("--val-uncertainty", default="total", choices=UNCERTAINTY_TYPES)
    p.add_argument("--head-only-share", type=float, default=0.05)
    p.add_argument("--refine-data", type=Path, default=None,
                   help="the generator's bodies for --data (training/refiner_data.py): train the "
                   "refiner instead of the regressor")  # fmt: skip
    p.add_argument("--refine-val", type=Path, default=None,
                   help="the generator's bodies for --val (with --refine-data)")
    p.add_argument("--borrow-residuals", type=float, default=0.0, metavar="MAX",
                   help="refiner: add to each training body another window's generator "
                   "residual scaled by U(0, MAX) (training/body_refiner.py)")  # fmt: skip
    p.add_argument("--init-from-regressor", type=Path, default=None, metavar="CKPT",
                   help="refiner: start as this trained regressor (its ckpt.pt) and give the "
                   "body itself, not a residual (training/body_refiner.py)")  # fmt: skip
    p.add_argument("--init-from", type=Path, default=None, metavar="CKPT",
                   help="fine-tune: start from this run's checkpoint (a regressor, or a refiner "
                   "with --refine-data), its config, loss weights and normalisation, on --data, "
                   "with a fresh optimiser and LR schedule")  # fmt: skip
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--layers", type=int, default=3)
    p.add_argument("--heads", type=int, default=4)
    p.add_argument("--ff", type=int, default=256)
    p.add_argument("--dropout", type=float, default=0.05)
    p.add_argument("--steps", type=int, default=100000)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--w-position", type=float, default=LossWeights.position)
    p.add_argument("--w-velocity", type=float, default=LossWeights.velocity)
    p.add_argument("--w-acceleration", type=float, default=LossWeights.acceleration)
    p.add_argument("--eval-every", type=int, default=500)
    p.add_argument(
        "--max-minutes", type=float, default=None, help="training time cap; also the LR horizon"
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
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    return p


def _config(args: argparse.Namespace) -> RegressorConfig:
    return RegressorConfig(
        width=args.width,
        layers=args.layers,
        heads=args.heads,
        ff=args.ff,
        dropout=args.dropout,
        seed=args.seed,
    )


def _weights(args: argparse.Namespace) -> LossWeights:
    return LossWeights(
        position=args.w_position,
        velocity=args.w_velocity,
        acceleration=args.w_acceleration,
        commitment=0.0,
    )


def train(args: argparse.Namespace, ctx: DistContext | None = None) -> list[dict]:
    """The training loop; returns the records written to log.jsonl by this call."""
    ctx = ctx or DistContext()
    torch.set_num_threads(args.threads)
    ckpt_path = args.out / CKPT_NAME
    ckpt = torch.load(ckpt_path, weights_only=False) if ckpt_path.exists() else None
    if ckpt is not None:
        for k in FIXED_ARGS:
            value = ckpt["train_args"].get(k)  # refine_data: absent before the refiner
            setattr(args, k, tuple(value) if k == "guidance" else value)
    for mode in args.guidance:
        if mode not in GUIDANCE_MODES:
            raise SystemExit(f"--guidance: unknown mode {mode!r}; expected {GUIDANCE_MODES}")
    torch.manual_seed(args.seed)
    t0 = time.time()
    refine = args.refine_data is not None
    if refine and args.refine_val is None:
        raise SystemExit("--refine-data needs --refine-val (the generator's bodies for --val)")
    data = load_windows(args.data, args.limit, args.refine_data)
    val = load_windows(args.val, None, args.refine_val if refine else None)
    val_cond = val_conditions(val, args)
    model, cfg, weights, fresh = starting_model(args, ckpt, refine, _config(args), _weights(args))
    if fresh:
        model.set_normalisation(*fit_normalisation(data, args))
    cfg = model.cfg
    if ctx.is_main:
        print(
            f"train {len(data['head'])} windows, val {len(val['head'])}, loaded in "
            f"{time.time() - t0:.0f}s; model {model.num_params() / 1e6:.3f} M parameters; "
            f"guidance {','.join(args.guidance)}; world size {ctx.world_size}"
        )
        for setting in settings_of(val):  # what the refiner starts from
            gen = generated_bodies(val, np.arange(len(val["head"])), None, setting)
            print(f"val, the generator's own ({setting}): "
                  f"{val_mpjpe_cm(None, val, val_cond['mean'], generated=gen):.3f} cm")  # fmt: skip
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    batch_gen = torch.Generator().manual_seed(args.seed + 1)
    cond_rng = np.random.default_rng(args.seed + 2)
    step, elapsed_s = 0, 0.0
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        step, elapsed_s = ckpt["step"], ckpt.get("elapsed_s", 0.0)
        batch_gen.set_state(ckpt["batch_generator"])
        cond_rng.bit_generator.state = ckpt["cond_rng"]
        if "torch_rng" in ckpt:
            torch.set_rng_state(ckpt["torch_rng"])
        if ctx.is_main:
            print(f"resumed at step {step}")
    origin = schedule_origin(ckpt, args.resume_schedule, step, elapsed_s)
    net = wrap_model(model, ctx)
    t_start = time.time()

    def now() -> float:  # ranks agree on the time, so on the LR and on when to stop
        return all_reduce_max(elapsed_s + time.time() - t_start)

    def save() -> None:
        if not ctx.is_main:
            return
        tmp = ckpt_path.with_suffix(".tmp")
        torch.save(
            {
                "model": model.state_dict(),
                "model_kind": "refiner" if refine else "regressor",
                "refiner_output": getattr(model, "output", None),
                "optimizer": opt.state_dict(),
                "step": step,
                "elapsed_s": elapsed_s + time.time() - t_start,
                "model_config": cfg.to_dict(),
                "loss_weights": weights.to_dict(),
                "train_args": {
                    k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
                },
                "batch_generator": batch_gen.get_state(),
                "cond_rng": cond_rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),  # dropout
                "schedule_origin": origin,
                "world_size": ctx.world_size,
            },
            tmp,
        )
        tmp.replace(ckpt_path)

    def validation() -> dict:
        if refine:  # the generator's bodies of each setting, refined with the mean conditions
            every = np.arange(len(val["head"]))
            return {f"val_{s}_cm": round(val_mpjpe_cm(
                unwrap(net), val, val_cond["mean"], generated=generated_bodies(val, every, None, s)
            ), 4) for s in settings_of(val)}  # fmt: skip
        return {f"val_{name}_cm": round(val_mpjpe_cm(unwrap(net), val, c), 4)
                for name, c in val_cond.items()}  # fmt: skip

    run_log = RunLog(args.out, ctx, args, step, "train-regressor")
    model.train()
    n = len(data["head"])
    while step < args.steps:
        idx = torch.randint(0, n, (args.batch,), generator=batch_gen).numpy()
        # the whole global batch's conditions on every rank, so the draws do not depend on it
        cond = window_conditions(data, idx, args.guidance, args.head_only_share, cond_rng)
        mine = shard(torch.arange(args.batch), ctx).numpy()
        body = torch.from_numpy(data["body"][idx[mine]].astype(np.float32)).to(ctx.device)
        offsets = torch.from_numpy(data["offsets"][idx[mine]]).to(ctx.device)
        gen = generated_bodies(data, idx, cond_rng) if refine else None
        if gen is not None:
            body_all = data["body"][idx].astype(np.float32)
            gen = borrowed_residuals(gen, body_all, cond_rng, args.borrow_residuals)
        gen = None if gen is None else torch.from_numpy(gen[mine]).to(ctx.device)
        pred = predict(net, torch.from_numpy(cond[mine]).to(ctx.device), gen)
        terms = reconstruction_losses(pred, body, offsets, weights)
        loss = terms["total"]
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
            rec = {
                "step": step,
                "loss": all_reduce_mean(loss.item()),
                "position_cm": 100 * all_reduce_mean(terms["position"].item()),
                "lr": opt.param_groups[0]["lr"],
                "elapsed_s": round(elapsed, 1),
            }
            run_log.record(rec, validation, save)
        if timed_out:
            run_log.stopping(step)
            break
    return run_log.close(save)


def main(argv: list[str] | None = None) -> int:
    return run_trainer(train, build_parser().parse_args(argv))


if __name__ == "__main__":
    exit_process(main())
