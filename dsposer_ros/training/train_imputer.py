"""Train the hand imputer ensemble (residual formulation by default; the paper's MAE on request).

    python -m dsposer_ros.training.train_imputer --out out/imputer --steps 3000

Training windows are cut from whole train-split takes and augmented (training.augment: speed,
mirroring, body size, heading / position, rig offsets); visibility is drawn per (window, hand)
from a mixture of regimes (signals.visibility_regimes) or is the paper's 90 deg cone
(--regimes cone90). --formulation mae --regimes cone90 --no-augment is the paper's setting.
--data synthetic for smoke runs. Writes DIR/ckpt.pt (self-describing: model config, training
arguments, normalisation, canonicalisation, prior, step, optimiser state) and DIR/log.jsonl;
re-running with the same --out resumes from DIR/ckpt.pt.

Data-parallel under torchrun (training.distributed): every rank draws the same global batch
(members x --batch windows, augmentation and visibility seeded alike) and trains on its share of
each member's windows; the loss is normalised by the global count of supervised elements, so a
step is the one a single process takes on the whole batch. Only rank 0 evaluates, logs and saves.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dsposer_ros.data.bandai import source_dataset
from dsposer_ros.inference.hand_prior import PRIOR_KINDS
from dsposer_ros.inference.hand_window import (
    CanonicalisationConfig,
    Normalisation,
    hand_dim,
)
from dsposer_ros.training.augment import AugmentConfig, TakeSampler
from dsposer_ros.training.distributed import (
    DistContext,
    all_reduce_max,
    all_reduce_mean,
    all_reduce_sum,
    exit_process,
    run_trainer,
    shard,
    unwrap,
    wrap_model,
)
from dsposer_ros.training.imputer_data import (
    Batch,
    Preparation,
    TrainBatches,
    fit_preparation,
    val_visibility,
)
from dsposer_ros.training.imputer_model import (
    ImputerConfig,
    beta_nll_loss,
    decompose_uncertainty,
)
from dsposer_ros.training.residual_imputer import build_imputer
from dsposer_ros.training.run_log import RunLog, out_of_time
from dsposer_ros.training.schedule import lr_at

CKPT_NAME = "ckpt.pt"
NORM_SAMPLE = 8192  # augmented windows the normalisation and the prior are fitted on


def load_takes(split: str, args: argparse.Namespace) -> list:
    if args.data == "synthetic":
        from dsposer_ros.training.synthetic import make_takes

        n = {"train": args.synthetic_n}.get(split, max(16, args.synthetic_n // 8))
        return make_takes(n, 3 * args.window, seed={"train": 0, "val": 1}.get(split, 2))
    from dsposer_ros.data.windows import load_takes as load

    return load(split, hand_repr="position_rot6d", cache_dir=args.cache_dir)


def val_windows(args: argparse.Namespace
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fixed val windows: head (N, T, 18), hands (N, T, 2, D), head_pose (N, T, 7) and each
    window's source dataset (N,)."""
    d = hand_dim(args.hand_repr)
    if args.data == "synthetic":
        from dsposer_ros.geometry import matrix_to_quat, rot6d_to_matrix
        from dsposer_ros.training.synthetic import make_windows

        w = make_windows(max(64, args.synthetic_n // 8), args.window, 9, seed=1)
        quat = matrix_to_quat(rot6d_to_matrix(w.head[..., 0:6].astype(np.float64)))
        pose = np.concatenate([w.head[..., 12:15], quat], -1)
        return w.head, w.hands[..., :d], pose, np.full(len(w.head), "synthetic")
    from dsposer_ros.data.windows import load_windows

    w = load_windows("val", window=args.window, stride=args.stride, hand_repr=args.hand_repr,
                     cache_dir=args.cache_dir)
    source = np.array([source_dataset(str(t)) for t in w.take])
    return np.asarray(w.head), np.asarray(w.hands), np.asarray(w.head_pose), source


def observation_variance(norm: Normalisation, args: argparse.Namespace) -> list[float]:
    """Variance published on observed frames, per dimension in normalised units."""
    d = len(norm.hand_std)
    std_m = np.array([args.obs_std_pos] * 3 + [args.obs_std_rot] * (d - 3))
    return [float(v) for v in (std_m / norm.hand_std) ** 2]


def extra_mask(visible: torch.Tensor, prob: float, gen: torch.Generator) -> torch.Tensor:
    """Hide one random contiguous span per (window, hand) with probability prob.

    visible (..., T, 2) -> same shape; the span length is uniform in [1, T].
    """
    if prob <= 0:
        return visible
    *lead, t, _ = visible.shape
    shape = (*lead, 1, 2)
    start = torch.randint(0, t, shape, generator=gen)
    length = torch.randint(1, t + 1, shape, generator=gen)
    apply = torch.rand(shape, generator=gen) < prob
    frames = torch.arange(t).view(*([1] * len(lead)), t, 1)
    hide = (frames >= start) & (frames < start + length) & apply
    return visible & ~hide


def reveal_spans(visible: torch.Tensor, prob: float, gen: torch.Generator) -> torch.Tensor:
    """Reveal one random contiguous span per (window, hand) with probability prob.

    Field-of-view visibility leaves ~4% of hand frames visible, so the model rarely learns to
    carry a visible hand to nearby frames; revealing ground-truth spans (length uniform in
    [1, T/2]) gives it that signal. visible (..., T, 2) -> same shape, a superset.
    """
    if prob <= 0:
        return visible
    *lead, t, _ = visible.shape
    shape = (*lead, 1, 2)
    start = torch.randint(0, t, shape, generator=gen)
    length = torch.randint(1, t // 2 + 1, shape, generator=gen)
    apply = torch.rand(shape, generator=gen) < prob
    frames = torch.arange(t).view(*([1] * len(lead)), t, 1)
    show = (frames >= start) & (frames < start + length) & apply
    return visible | show


@torch.no_grad()
def evaluate(model: nn.Module, data: Batch, norm: Normalisation, batch: int = 256
             ) -> dict[str, float]:
    """Ensemble metrics on invisible frames: position error (cm), NLL, +-2 sigma coverage."""
    model.eval()
    std = torch.tensor(norm.hand_std[:3], dtype=torch.float32)
    err_sum, n_inv, cover2, nll_sum, vis_err, n_vis = 0.0, 0, 0.0, 0.0, 0.0, 0
    for i in range(0, len(data), batch):
        x = data[i:i + batch]
        g, v = x.hands, x.visible
        mu_m, var_m = model(x.head, torch.where(v[..., None], g, 0.0), v, x.prior, x.gap)
        mu, ale, epi = decompose_uncertainty(mu_m, var_m)
        inv = ~v  # (B, T, 2)
        d = (mu[..., :3] - g[..., :3]) * std  # metres, canonical axes (rotation keeps norms)
        tot = (ale[..., :3] + epi[..., :3]) * std**2
        err_sum += float(torch.linalg.norm(d, dim=-1)[inv].sum())
        n_inv += int(inv.sum())
        vis_err += float(torch.linalg.norm(d, dim=-1)[v].sum())
        n_vis += int(v.sum())
        cover2 += float((d.abs() <= 2 * tot.sqrt()).float()[inv].sum())
        nll_sum += float((0.5 * torch.log(tot) + 0.5 * d**2 / tot).sum(-1)[inv].sum())
    model.train()
    n = max(n_inv, 1)
    return {"invisible_pos_err_cm": 100 * err_sum / n, "cover2_total": cover2 / (3 * n),
            "nll_pos": nll_sum / n, "invisible_frames": n_inv,
            "visible_pos_err_cm": 100 * vis_err / max(n_vis, 1)}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data", choices=["bandai", "synthetic"], default="bandai")
    p.add_argument("--synthetic-n", type=int, default=64, help="synthetic takes")
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument("--hand-repr", choices=["position_rot6d", "position"], default="position_rot6d")
    p.add_argument("--window", type=int, default=40)
    p.add_argument("--stride", type=int, default=20, help="stride of the fixed val windows")
    p.add_argument("--formulation", choices=["residual", "mae"], default="residual")
    p.add_argument("--regimes", choices=["mixed", "cone90"], default="mixed")
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--subtract-z", action="store_true",
                   help="canonical frame also relative to the head's height (rig-free height)")
    p.add_argument("--prior", choices=PRIOR_KINDS, default="world",
                   help="the residual's prior where a hand was seen: linear interpolation of "
                        "world positions, or of the hands relative to the head (new runs only)")
    p.add_argument("--head-context", type=int, default=128,
                   help="hidden width of the head-window MLP added to every token (0 = none)")
    p.add_argument("--obs-std-pos", type=float, default=0.005,
                   help="std (m) published on observed frames (residual formulation)")
    p.add_argument("--obs-std-rot", type=float, default=0.01)
    p.add_argument("--members", type=int, default=4)
    p.add_argument("--d-model", type=int, default=64)
    p.add_argument("--n-heads", type=int, default=4)
    p.add_argument("--enc-layers", type=int, default=2)
    p.add_argument("--dec-layers", type=int, default=1)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--batch", type=int, default=32, help="windows per member per step")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--warmup", type=int, default=100)
    p.add_argument("--weight-decay", type=float, default=0.01)
    p.add_argument("--beta", type=float, default=0.5, help="beta of the beta-NLL (paper: 0.5)")
    p.add_argument("--reveal-prob", type=float, default=0.0,
                   help="MAE only: probability of revealing one ground-truth span per hand")
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop (and save) after this much training time; also the LR horizon")
    p.add_argument("--restart-schedule", action="store_true",
                   help="on resume, start the LR schedule (warm-up, cosine) afresh at the "
                   "checkpoint's step; --max-minutes is then this run's training time")
    p.add_argument("--dataset-balance", type=float, default=0.0,
                   help="0: windows drawn in proportion to frames; 1: each source dataset "
                   "(take-name prefix) drawn equally often; between: length x "
                   "dataset_frames^-balance")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    return p


SHAPING_ARGS = ("data", "hand_repr", "window", "stride", "synthetic_n", "seed", "formulation",
                "regimes", "no_augment", "subtract_z", "obs_std_pos", "obs_std_rot")


def setup(args: argparse.Namespace, ckpt: dict | None, ctx: DistContext
          ) -> tuple[ImputerConfig, Preparation, TrainBatches, dict[str, Batch]]:
    d = hand_dim(args.hand_repr)
    t0 = time.time()
    takes = load_takes("train", args)
    aug = AugmentConfig.none() if args.no_augment else AugmentConfig()
    sampler = TakeSampler(takes, args.window, aug, seed=args.seed,
                          dataset_balance=args.dataset_balance)
    del takes
    train = TrainBatches(sampler, d, args.regimes, seed=args.seed + 7)
    if ckpt is not None:
        cfg = ImputerConfig(**ckpt["model_config"])
        prep = Preparation(Normalisation.from_dict(ckpt["normalisation"]),
                           CanonicalisationConfig(**ckpt["canonicalisation"]),
                           np.asarray(ckpt["prior_offsets"]), ckpt.get("prior_kind", "world"))
    else:
        head, hands, _ = train.world(NORM_SAMPLE)
        prep = fit_preparation(head, hands, CanonicalisationConfig(subtract_z=args.subtract_z),
                               args.prior)
        residual = args.formulation == "residual"
        cfg = ImputerConfig(window=args.window, hand_dim=d, n_members=args.members,
                            d_model=args.d_model, n_heads=args.n_heads,
                            n_enc_layers=args.enc_layers, d_dec=args.d_model,
                            n_dec_layers=args.dec_layers, seed=args.seed, residual=residual,
                            head_context=args.head_context,
                            obs_var=tuple(observation_variance(prep.norm, args)) if residual
                            else ())
    vh, vg, vpose, vsource = val_windows(args)
    val = {}
    for r in ("cone90", "mixed"):
        vis = val_visibility(vpose, vg, r)
        val[r] = prep.batch(vh, vg, vis)
        # each source dataset on its own too: the pooled figure is the biggest one's
        for g in sorted(set(vsource)) if len(set(vsource)) > 1 else ():
            keep = vsource == g
            val[f"{r}_{g}"] = prep.batch(vh[keep], vg[keep], vis[keep])
    if ctx.is_main:
        print(f"train {len(sampler.lengths)} takes ({int(sampler.lengths.sum())} frames), val "
              f"{len(vh)} windows, loaded in {time.time() - t0:.0f}s")
    return cfg, prep, train, val


def my_share(head: np.ndarray, hands: np.ndarray, vis: np.ndarray, members: int,
             ctx: DistContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """This rank's share of every member's windows of a global batch (members * B windows)."""
    keep = shard(torch.arange(len(head)).view(members, -1), ctx, dim=1).reshape(-1).numpy()
    return head[keep], hands[keep], vis[keep]


def main(argv: list[str] | None = None) -> int:
    return run_trainer(train, build_parser().parse_args(argv))


def train(args: argparse.Namespace, ctx: DistContext) -> list[dict]:
    torch.set_num_threads(args.threads)
    ckpt_path = args.out / CKPT_NAME
    ckpt = torch.load(ckpt_path, weights_only=False) if ckpt_path.exists() else None
    if ckpt is not None:  # the checkpoint decides everything that shapes the model and data
        for k in SHAPING_ARGS:
            setattr(args, k, ckpt["train_args"].get(k, getattr(args, k)))
        args.prior = ckpt.get("prior_kind", "world")  # so the stored arguments say what was used
    torch.manual_seed(args.seed)
    cfg, prep, train, val = setup(args, ckpt, ctx)
    model = build_imputer(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    step, elapsed_s = 0, 0.0
    gen = torch.Generator().manual_seed(args.seed + 1)
    if ckpt is not None:
        missing, _ = model.load_state_dict(ckpt["model"], strict=False)
        if missing:  # a checkpoint of an earlier model version: new parameters start fresh
            print(f"new parameters {missing}: optimiser state starts afresh")
        else:
            opt.load_state_dict(ckpt["optimizer"])
        step, elapsed_s = ckpt["step"], ckpt.get("elapsed_s", 0.0)
        gen.set_state(ckpt["generator"])
        train.rng = np.random.default_rng(args.seed + 7 + step)
        train.sampler.rng = np.random.default_rng(args.seed + step)
        if ctx.is_main:
            print(f"resumed at step {step}")
    origin = (step, elapsed_s) if args.restart_schedule else (0, 0.0)
    if ctx.is_main:
        print(f"model: {model.num_params() / 1e6:.2f} M parameters ({cfg.n_members} members, "
              f"{args.formulation}, regimes {args.regimes}), world size {ctx.world_size}")
    net = wrap_model(model, ctx)

    def save() -> None:
        if not ctx.is_main:
            return
        torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(), "step": step,
                    "elapsed_s": elapsed_s + time.time() - t_start,
                    "model_config": cfg.to_dict(), "train_args": {
                        k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
                    "normalisation": prep.norm.to_dict(), "canonicalisation": prep.canon.to_dict(),
                    "prior_offsets": prep.prior_offsets.tolist(), "prior_kind": prep.prior_kind,
                    "hand_repr": args.hand_repr, "generator": gen.get_state(),
                    "world_size": ctx.world_size},
                   ckpt_path.with_suffix(".tmp"))
        ckpt_path.with_suffix(".tmp").replace(ckpt_path)

    m = cfg.n_members
    b = args.batch // ctx.world_size
    t_start = time.time()

    def validation() -> dict:
        return {f"val_{regime}_{k}": v for regime, data in val.items()
                for k, v in evaluate(unwrap(net), data, prep.norm).items()}  # fmt: skip

    run_log = RunLog(args.out, ctx, args, step, "train")
    net.train()
    while step < args.steps:
        head, hands, vis = train.world(m * args.batch)  # own windows per member
        if not cfg.residual:  # drawn on the global batch, so the draws do not depend on ranks
            shown = reveal_spans(torch.from_numpy(vis).view(m, args.batch, *vis.shape[1:]),
                                 args.reveal_prob, gen)
            shown = shard(shown, ctx, dim=1).to(ctx.device)
        x = prep.batch(*my_share(head, hands, vis, m, ctx)).view(m, b).to(ctx.device)
        vis_in = x.visible if cfg.residual else shown
        hands_in = torch.where(vis_in[..., None], x.hands, 0.0)
        mean, var = net(x.head, hands_in, vis_in, x.prior, x.gap)  # (M, B, T, 2, D)
        # residual: observed frames publish the observation, only the others can be learnt
        weight = (~vis_in if cfg.residual else torch.ones_like(vis_in))[..., None].float()
        # normalised by the global count, times the world size: DDP averages the gradients
        total = all_reduce_sum(weight.expand_as(mean).sum()) / ctx.world_size
        loss = beta_nll_loss(mean, var, x.hands, weight, beta=args.beta, total_weight=total)
        elapsed = all_reduce_max(elapsed_s + time.time() - t_start)
        for g in opt.param_groups:
            g["lr"] = lr_at(step, args, elapsed, origin)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
        run_log.bar.update(1)
        run_log.bar.set_postfix(loss=f"{loss.item():.3f}", refresh=False)
        timed_out = out_of_time(args, elapsed, origin[1])
        if run_log.due(step, timed_out):
            rec = {"step": step, "loss": all_reduce_mean(loss.item()),
                   "lr": opt.param_groups[0]["lr"], "elapsed_s": round(elapsed, 1)}
            run_log.record(rec, validation, save)
        if timed_out:
            run_log.stopping(step)
            break
    return run_log.close(save)


if __name__ == "__main__":
    exit_process(main())
