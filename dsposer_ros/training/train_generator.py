"""Train the body diffusion model (VQ-Diffusion over the body VQ-VAE's codes) on prebuilt windows.

    python -m dsposer_ros.training.train_generator --data out/generator/train.npz \
        --val out/generator/val.npz --out out/diffusion --max-minutes 35
    torchrun --nproc_per_node 2 -m dsposer_ros.training.train_generator ... --batch 128

Windows come from training/generator_data.py (imputed hands under mixed visibility, VQ-VAE codes
per frame). Each step draws a global batch (alike on every rank, each rank keeps its share:
training/distributed.py), builds its conditions in the run-time mix (training/diffusion_batches.py),
noises the codes with the mask-and-replace schedule and minimises the cross-entropy of z0 on the
frames outside the clean prefix. Writes DIR/ckpt.pt (model config, condition normalisation in the
model's buffers, training arguments, step, optimiser and generator states) and DIR/log.jsonl;
re-running with the same --out resumes. Validation: token accuracy and cross-entropy at seeded
noise (guidance "sample", aleatoric), and every --mpjpe-every evaluations the MPJPE of sampled
bodies (--mpjpe-steps steps, one sample) decoded by the VQ-VAE (--vqvae) and FK.
"""

from __future__ import annotations

import argparse
import json
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch

from dsposer_ros.training.body_diffusion import BodyDenoiser, DiffusionConfig
from dsposer_ros.training.diffusion_batches import (
    TRAIN_KEYS,
    condition_stats,
    fixed_conditions,
    mixed_conditions,
    noised_batch,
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
from dsposer_ros.training.onnx_init import OnnxInitError, state_dict_from_onnx
from dsposer_ros.training.run_log import RunLog, out_of_time
from dsposer_ros.training.schedule import lr_at

CKPT_NAME = "ckpt.pt"
FIXED_ARGS = ("data", "val", "seed", "limit", "val_limit")
VAL_KEYS = (*TRAIN_KEYS, "joints", "offsets")


def load_windows(path: Path, keys: tuple[str, ...], limit: int | None) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:  # only the keys needed: the file is large
        n = len(f["codes"]) if limit is None else min(limit, len(f["codes"]))
        return {k: f[k][:n] for k in keys}


@torch.no_grad()
def token_metrics(
    model: BodyDenoiser, val: dict, cond: np.ndarray, seed: int = 0, batch: int = 512
) -> dict[str, float]:
    """Cross-entropy and argmax accuracy of z0 on the noised val tokens (seeded noise)."""
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    codes = torch.from_numpy(val["codes"].astype(np.int64))
    ce_sum, hit, masked_hit, masked_n, n = 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(0, len(codes), batch):
        z0 = codes[i : i + batch]
        z_t, t, _ = noised_batch(z0, model.cfg.schedule, gen, prefix_share=0.0)
        logp = model(z_t, t, torch.from_numpy(cond[i : i + batch]))
        ce_sum += float(-logp.gather(-1, z0[..., None]).sum())
        right = logp.argmax(-1) == z0
        hit += float(right.sum())
        masked = z_t == model.cfg.codebook_size
        masked_hit += float((right & masked).sum())
        masked_n += float(masked.sum())
        n += z0.numel()
    model.train()
    return {
        "val_ce": ce_sum / n,
        "val_token_acc": hit / n,
        "val_masked_acc": masked_hit / max(masked_n, 1.0),
    }


@torch.no_grad()
def sampled_mpjpe(
    model: BodyDenoiser, val: dict, cond: np.ndarray, vqvae: Path, steps: int, windows: int
) -> float:
    """MPJPE (cm) of one sampled body per val window (first `windows`) through the VQ-VAE + FK."""
    from dsposer_ros.evaluation.body_reconstruction import OnnxBodyCodec
    from dsposer_ros.inference.body_generator import assemble_bodies
    from dsposer_ros.inference.discrete_diffusion import generate_codes

    model.eval()
    codec = OnnxBodyCodec(vqvae, threads=1)
    n = min(windows, len(val["codes"]))
    c = torch.from_numpy(cond[:n])

    def denoise(tokens: np.ndarray, step: np.ndarray) -> np.ndarray:
        return model(torch.from_numpy(tokens), torch.from_numpy(step), c).double().numpy()

    rng = np.random.default_rng(0)
    codes = generate_codes(denoise, model.cfg.schedule, (n, model.cfg.window), steps, rng)
    body = codec.decode(codes)
    out = assemble_bodies(body[None], val["offsets"][:n].astype(np.float64), val["head"][:n])
    model.train()
    err = np.linalg.norm(out.joints_m - val["joints"][:n].astype(np.float64), axis=-1)
    return float(100 * err.mean())


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True, help="training windows (.npz)")
    p.add_argument("--val", type=Path, required=True, help="validation windows (.npz)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--vqvae", type=Path, default=Path("models/body_vqvae"))
    p.add_argument("--limit", type=int, default=None, help="use at most this many train windows")
    p.add_argument("--val-limit", type=int, default=None)
    p.add_argument("--num-steps", type=int, default=100, help="diffusion steps T")
    p.add_argument("--gamma-end", type=float, default=0.9)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--layers", type=int, default=4)
    p.add_argument("--heads", type=int, default=4)
    p.add_argument("--mlp-ratio", type=int, default=2)
    p.add_argument("--token-dim", type=int, default=64)
    p.add_argument("--cond-embed", type=int, default=64)
    p.add_argument("--dropout", type=float, default=0.1)
    p.add_argument("--head-only-share", type=float, default=0.05)
    p.add_argument("--prefix-share", type=float, default=0.5)
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--batch", type=int, default=64, help="global batch (windows per step)")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--weight-decay", type=float, default=0.01)
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--mpjpe-every", type=int, default=4, help="in evaluations; 0: never")
    p.add_argument("--mpjpe-steps", type=int, default=8)
    p.add_argument("--mpjpe-windows", type=int, default=256)
    p.add_argument("--max-minutes", type=float, default=None, help="also the LR horizon")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--init-from", type=Path, default=None,
                   help="start from an exported generator's folder (its config and weights; "
                        "fine-tuning); ignored when --out already holds a checkpoint")
    p.add_argument("--threads", type=int, default=1, help="torch threads per process")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    p.add_argument("--no-progress", action="store_true")
    return p


def _config(args: argparse.Namespace, window: int, codebook_size: int) -> DiffusionConfig:
    return DiffusionConfig(
        window=window,
        codebook_size=codebook_size,
        num_steps=args.num_steps,
        gamma_end=args.gamma_end,
        width=args.width,
        layers=args.layers,
        heads=args.heads,
        mlp_ratio=args.mlp_ratio,
        token_dim=args.token_dim,
        cond_dim_embed=args.cond_embed,
        dropout=args.dropout,
        seed=args.seed,
    )


def initial_model(folder: Path, cond: np.ndarray, tolerance: float = 1e-4) -> BodyDenoiser:
    """The exported generator in FOLDER as a torch model (its config, weights and condition
    normalisation), checked against its graph on some of the given conditions."""
    import onnxruntime as ort

    meta = json.loads((folder / "body_generator.json").read_text())
    model = BodyDenoiser(DiffusionConfig(**meta["model_config"]))
    graph = folder / meta["denoiser_file"]
    model.load_state_dict(state_dict_from_onnx(model, graph))
    rng = np.random.default_rng(0)
    n, cfg = min(16, len(cond)), model.cfg
    tokens = rng.integers(0, cfg.codebook_size + 1, (n, cfg.window)).astype(np.int64)
    step = rng.integers(0, cfg.num_steps, n).astype(np.int64)
    feed = {"tokens": tokens, "step": step, "cond": cond[:n].astype(np.float32)}
    want = ort.InferenceSession(str(graph), providers=["CPUExecutionProvider"]).run(None, feed)[0]
    model.eval()
    with torch.no_grad():
        got = model(*(torch.from_numpy(feed[k]) for k in ("tokens", "step", "cond"))).numpy()
    model.train()
    worst = float(np.abs(got - want).max())
    if worst > tolerance:
        raise OnnxInitError(f"{graph}: torch and ONNX differ by {worst:.2e} after loading")
    return model


def _codebook_size(vqvae: Path) -> int:
    return int(json.loads((vqvae / "body_vqvae.json").read_text())["codebook_size"])


def train(args: argparse.Namespace, ctx: DistContext) -> list[dict]:
    torch.set_num_threads(args.threads)
    ckpt_path = args.out / CKPT_NAME
    ckpt = torch.load(ckpt_path, weights_only=False) if ckpt_path.exists() else None
    if ckpt is not None:
        for k in FIXED_ARGS:
            setattr(args, k, ckpt["train_args"][k])
    t0 = time.time()
    data = load_windows(args.data, TRAIN_KEYS, args.limit)
    val = load_windows(args.val, VAL_KEYS, args.val_limit)
    val_cond = fixed_conditions(val, "sample", "aleatoric", seed=args.seed)
    if ckpt is not None:
        cfg = DiffusionConfig(**ckpt["model_config"])
        model = BodyDenoiser(cfg)
    elif args.init_from is not None:
        model = initial_model(args.init_from, val_cond)
        cfg = model.cfg
    else:
        cfg = _config(args, data["codes"].shape[1], _codebook_size(args.vqvae))
        model = BodyDenoiser(cfg)
        model.set_normalisation(*condition_stats(data, seed=args.seed))
    if ctx.is_main:
        print(
            f"train {len(data['codes'])} windows, val {len(val['codes'])}, loaded in "
            f"{time.time() - t0:.0f}s; model {model.num_params() / 1e6:.2f} M parameters, "
            f"world size {ctx.world_size}"
        )
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    batch_gen = torch.Generator().manual_seed(args.seed + 1)  # global batch, alike on ranks
    noise_gen = torch.Generator().manual_seed(args.seed + 2)
    cond_rng = np.random.default_rng(args.seed + 3)
    step, elapsed_s, evals = 0, 0.0, 0
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        step, elapsed_s, evals = ckpt["step"], ckpt.get("elapsed_s", 0.0), ckpt.get("evals", 0)
        batch_gen.set_state(ckpt["batch_generator"])
        noise_gen.set_state(ckpt["noise_generator"])
        cond_rng.bit_generator.state = ckpt["condition_rng"]
        if "torch_rng" in ckpt:  # dropout
            torch.set_rng_state(ckpt["torch_rng"])
        if ctx.is_main:
            print(f"resumed at step {step}")
    net = wrap_model(model, ctx)
    t_start = time.time()
    codes_all = torch.from_numpy(data["codes"].astype(np.int64))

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
                "evals": evals,
                "elapsed_s": elapsed_s + time.time() - t_start,
                "model_config": cfg.to_dict(),
                "train_args": {
                    k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
                },
                "world_size": ctx.world_size,
                "batch_generator": batch_gen.get_state(),
                "noise_generator": noise_gen.get_state(),
                "condition_rng": cond_rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
            },
            tmp,
        )
        tmp.replace(ckpt_path)

    def validation(with_mpjpe: bool) -> dict:
        rec = token_metrics(unwrap(net), val, val_cond, seed=args.seed)
        if with_mpjpe:
            rec["val_mpjpe_cm"] = sampled_mpjpe(
                unwrap(net), val, val_cond, args.vqvae, args.mpjpe_steps, args.mpjpe_windows
            )
        return rec

    run_log = RunLog(args.out, ctx, args, step, "train-generator")
    net.train()
    while step < args.steps:
        idx = torch.randint(0, len(codes_all), (args.batch,), generator=batch_gen)
        cond = torch.from_numpy(mixed_conditions(data, idx.numpy(), cond_rng, args.head_only_share))
        z_t, t, in_loss = noised_batch(codes_all[idx], cfg.schedule, noise_gen, args.prefix_share)
        z0 = codes_all[idx]
        z_t, t, in_loss, z0, cond = (
            shard(x, ctx).to(ctx.device) for x in (z_t, t, in_loss, z0, cond)
        )
        logp = net(z_t, t, cond)
        nll = -logp.gather(-1, z0[..., None]).squeeze(-1)
        # divided by all tokens (a constant), so DDP's gradient average over equal shares is
        # the one-process step on the global batch
        loss = (nll * in_loss).sum() / in_loss.numel()
        elapsed = now()
        for group in opt.param_groups:
            group["lr"] = lr_at(step, args, elapsed)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
        run_log.bar.update(1)
        timed_out = out_of_time(args, elapsed)
        if run_log.due(step, timed_out):
            evals += 1
            last = step == args.steps or timed_out
            with_mpjpe = bool(args.mpjpe_every) and (evals % args.mpjpe_every == 0 or last)
            rec = {
                "step": step,
                "loss": all_reduce_mean(loss.item()),
                "lr": opt.param_groups[0]["lr"],
                "elapsed_s": round(elapsed, 1),
            }
            run_log.record(rec, partial(validation, with_mpjpe), save)
        if timed_out:
            run_log.stopping(step)
            break
    return run_log.close(save)


def main(argv: list[str] | None = None) -> int:
    return run_trainer(train, build_parser().parse_args(argv))


if __name__ == "__main__":
    exit_process(main())
