"""Train the uncertainty-aware MAE hand imputer ensemble.

    python -m dsposer_ros.training.train_imputer --out out/imputer --steps 3000

Windows come from dsposer_ros.data.windows.load_windows (Bandai-Namco), or --data synthetic for
smoke runs. Masking = the data's field-of-view visibility, plus optional random extra spans
(--extra-mask-prob). Writes DIR/ckpt.pt (self-describing: model config, training arguments,
normalisation, canonicalisation, step, optimiser state) and DIR/log.jsonl; re-running with the same
--out resumes from DIR/ckpt.pt.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dsposer_ros.inference.hand_window import (
    CanonicalisationConfig,
    Normalisation,
    canonical_frame,
    canonicalise_hands,
    canonicalise_head,
    compute_normalisation,
    hand_dim,
    prepare_model_inputs,
)
from dsposer_ros.training.imputer_model import (
    HandImputer,
    ImputerConfig,
    beta_nll_loss,
    decompose_uncertainty,
)

CKPT_NAME = "ckpt.pt"


@dataclass
class Split:
    """Prepared tensors of one split: model inputs plus canonical normalised targets."""

    head: torch.Tensor  # (N, T, 18) normalised canonical
    hands: torch.Tensor  # (N, T, 2, D) normalised canonical, ground truth for every frame
    visible: torch.Tensor  # (N, T, 2) bool


def load_raw(split: str, args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame (head, hands, visible) arrays of one split."""
    if args.data == "synthetic":
        from dsposer_ros.training.synthetic import make_windows

        n = {"train": args.synthetic_n, "val": max(64, args.synthetic_n // 8)}.get(split, 256)
        seed = {"train": 0, "val": 1}.get(split, 2)
        w = make_windows(n, args.window, hand_dim(args.hand_repr), seed=seed)
        return w.head, w.hands, w.visible
    from dsposer_ros.data.windows import load_windows

    w = load_windows(split, window=args.window, stride=args.stride, hand_repr=args.hand_repr,
                     cache_dir=args.cache_dir)
    return np.asarray(w.head), np.asarray(w.hands), np.asarray(w.visible, dtype=bool)


def prepare_split(raw: tuple[np.ndarray, np.ndarray, np.ndarray], norm: Normalisation,
                  canon: CanonicalisationConfig) -> Split:
    head, hands, visible = raw
    all_visible = np.ones_like(visible)
    head_n, hands_n, _ = prepare_model_inputs(head, hands, all_visible, norm, canon)
    return Split(torch.from_numpy(head_n), torch.from_numpy(hands_n),
                 torch.from_numpy(visible.copy()))


def fit_normalisation(raw: tuple[np.ndarray, np.ndarray, np.ndarray],
                      canon: CanonicalisationConfig) -> Normalisation:
    head, hands, _ = raw
    frame = canonical_frame(head, canon.forward_axis, canon.subtract_z)
    return compute_normalisation(canonicalise_head(head, frame), canonicalise_hands(hands, frame))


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
def evaluate(model: HandImputer, data: Split, norm: Normalisation, batch: int = 256
             ) -> dict[str, float]:
    """Ensemble metrics on invisible frames: position error (cm), NLL, +-2 sigma coverage."""
    model.eval()
    std = torch.tensor(norm.hand_std[:3], dtype=torch.float32)
    err_sum, n_inv, cover2, nll_sum, vis_err, n_vis = 0.0, 0, 0.0, 0.0, 0.0, 0
    for i in range(0, data.head.shape[0], batch):
        h, g, v = data.head[i:i + batch], data.hands[i:i + batch], data.visible[i:i + batch]
        mu_m, var_m = model(h, g, v)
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
    return {"val_invisible_pos_err_cm": 100 * err_sum / n, "val_cover2_total": cover2 / (3 * n),
            "val_nll_pos": nll_sum / n, "val_invisible_frames": n_inv,
            "val_visible_pos_err_cm": 100 * vis_err / max(n_vis, 1)}


def lr_at(step: int, args: argparse.Namespace, elapsed_s: float = 0.0) -> float:
    """Linear warm-up, then cosine to 5% of --lr; progress is the larger of the step fraction
    and, with --max-minutes, the time fraction, so a time-capped run still anneals."""
    if step < args.warmup:
        return args.lr * (step + 1) / args.warmup
    p = (step - args.warmup) / max(1, args.steps - args.warmup)
    if args.max_minutes:
        p = max(p, elapsed_s / (60 * args.max_minutes))
    p = min(1.0, p)
    return args.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * p)))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data", choices=["bandai", "synthetic"], default="bandai")
    p.add_argument("--synthetic-n", type=int, default=2048)
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument("--hand-repr", choices=["position_rot6d", "position"], default="position_rot6d")
    p.add_argument("--window", type=int, default=40)
    p.add_argument("--stride", type=int, default=20)
    p.add_argument("--members", type=int, default=4)
    p.add_argument("--d-model", type=int, default=64)
    p.add_argument("--n-heads", type=int, default=4)
    p.add_argument("--enc-layers", type=int, default=3)
    p.add_argument("--dec-layers", type=int, default=2)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--batch", type=int, default=32, help="windows per member per step")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--warmup", type=int, default=100)
    p.add_argument("--weight-decay", type=float, default=0.01)
    p.add_argument("--beta", type=float, default=0.5, help="beta of the beta-NLL (paper: 0.5)")
    p.add_argument("--loss-on", choices=["invisible", "all"], default="all",
                   help="hand frames that enter the loss")
    p.add_argument("--extra-mask-prob", type=float, default=0.0,
                   help="probability of hiding one extra random span per window and hand")
    p.add_argument("--reveal-prob", type=float, default=0.0,
                   help="probability of revealing one extra ground-truth span per window and hand")
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop (and save) after this much training time; also the LR horizon")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    return p


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    ckpt_path = args.out / CKPT_NAME
    ckpt = torch.load(ckpt_path, weights_only=False) if ckpt_path.exists() else None
    if ckpt is not None:  # the checkpoint decides everything that shapes the model and data
        saved = ckpt["train_args"]
        for k in ("data", "hand_repr", "window", "stride", "synthetic_n", "seed"):
            setattr(args, k, saved[k])
        cfg = ImputerConfig(**ckpt["model_config"])
        canon = CanonicalisationConfig(**ckpt["canonicalisation"])
        norm = Normalisation.from_dict(ckpt["normalisation"])
    else:
        cfg = ImputerConfig(window=args.window, hand_dim=hand_dim(args.hand_repr),
                            n_members=args.members, d_model=args.d_model, n_heads=args.n_heads,
                            n_enc_layers=args.enc_layers, d_dec=args.d_model,
                            n_dec_layers=args.dec_layers, seed=args.seed)
        canon = CanonicalisationConfig()
        norm = None
    torch.manual_seed(args.seed)
    t0 = time.time()
    raw_train = load_raw("train", args)
    if norm is None:
        norm = fit_normalisation(raw_train, canon)
    train = prepare_split(raw_train, norm, canon)
    val = prepare_split(load_raw("val", args), norm, canon)
    del raw_train
    print(f"train {train.head.shape[0]} windows, val {val.head.shape[0]}, "
          f"visible hand frames {float(train.visible.float().mean()):.3f}, "
          f"loaded in {time.time() - t0:.0f}s")

    model = HandImputer(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    step, elapsed_s = 0, 0.0
    gen = torch.Generator().manual_seed(args.seed + 1)
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        step, elapsed_s = ckpt["step"], ckpt.get("elapsed_s", 0.0)
        gen.set_state(ckpt["generator"])
        print(f"resumed at step {step}")
    print(f"model: {model.num_params() / 1e6:.2f} M parameters ({cfg.n_members} members)")

    def save() -> None:
        torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(), "step": step,
                    "elapsed_s": elapsed_s + time.time() - t_start,
                    "model_config": cfg.to_dict(), "train_args": {
                        k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
                    "normalisation": norm.to_dict(), "canonicalisation": canon.to_dict(),
                    "hand_repr": args.hand_repr, "generator": gen.get_state()},
                   ckpt_path.with_suffix(".tmp"))
        ckpt_path.with_suffix(".tmp").replace(ckpt_path)

    log = (args.out / "log.jsonl").open("a")
    n_train, m = train.head.shape[0], cfg.n_members
    t_start = time.time()
    bar = tqdm(total=args.steps, initial=step, desc="train", mininterval=5.0)
    model.train()
    while step < args.steps:
        idx = torch.randint(0, n_train, (m, args.batch), generator=gen)  # own batch per member
        head, hands, vis = train.head[idx], train.hands[idx], train.visible[idx]
        vis_in = extra_mask(reveal_spans(vis, args.reveal_prob, gen),
                            args.extra_mask_prob, gen)
        mean, var = model(head, hands, vis_in)  # (M, B, T, 2, D)
        weight = (~vis_in if args.loss_on == "invisible" else torch.ones_like(vis_in))
        loss = beta_nll_loss(mean, var, hands, weight[..., None].float(), beta=args.beta)
        for g in opt.param_groups:
            g["lr"] = lr_at(step, args, elapsed_s + time.time() - t_start)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
        bar.update(1)
        bar.set_postfix(loss=f"{loss.item():.3f}", refresh=False)
        timed_out = (args.max_minutes is not None
                     and elapsed_s + time.time() - t_start > 60 * args.max_minutes)
        if step % args.eval_every == 0 or step == args.steps or timed_out:
            metrics = evaluate(model, val, norm)
            rec = {"step": step, "loss": loss.item(), "lr": opt.param_groups[0]["lr"],
                   "elapsed_s": round(elapsed_s + time.time() - t_start, 1), **metrics}
            log.write(json.dumps(rec) + "\n")
            log.flush()
            tqdm.write(json.dumps(rec))
            save()
        if timed_out:
            tqdm.write(f"stopping at step {step}: --max-minutes reached")
            break
    bar.close()
    save()


if __name__ == "__main__":
    main()
