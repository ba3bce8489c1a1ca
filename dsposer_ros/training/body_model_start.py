"""Where a regressor or refiner run starts (training/train_regressor.py): resumed from its own
checkpoint, fine-tuned from another run's (`--init-from`: new data, fresh optimiser and LR
schedule), started as a trained regressor (the refiner's `--init-from-regressor`), or fresh.

Fine-tuning takes the model's config, loss weights and normalisation from the checkpoint it starts
from: the weights only mean something with them. Why it exists: when the imputer upstream changes,
the windows the body models learn from change, and a run from a trained model adapts in a fraction
of the time a fresh one needs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from dsposer_ros.training.body_refiner import BodyRefiner, from_regressor
from dsposer_ros.training.body_regressor import BodyRegressor, RegressorConfig
from dsposer_ros.training.body_vqvae import LossWeights


def load_checkpoint(path: Path, kind: str) -> dict:
    """A train_regressor checkpoint of `kind` ("regressor" or "refiner"), or a clear exit."""
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    found = ckpt.get("model_kind", "regressor") if isinstance(ckpt, dict) else None
    if found != kind or "model" not in ckpt:
        raise SystemExit(f"{path} is not a {kind} checkpoint of train_regressor (found {found})")
    return ckpt


def starting_model(
    args: argparse.Namespace, ckpt: dict | None, refine: bool, new_config: RegressorConfig,
    new_weights: LossWeights,
) -> tuple[torch.nn.Module, RegressorConfig, LossWeights, bool]:  # fmt: skip
    """(model, config, loss weights, whether its normalisation still has to be fitted)."""
    kind = "refiner" if refine else "regressor"
    init_from = getattr(args, "init_from", None)
    if args.init_from_regressor is not None and not refine:
        raise SystemExit("--init-from-regressor is for the refiner (with --refine-data)")
    if init_from is not None and args.init_from_regressor is not None and ckpt is None:
        raise SystemExit("--init-from and --init-from-regressor exclude each other")
    start = ckpt
    if start is None and init_from is not None:
        start = load_checkpoint(init_from, kind)
    if start is not None:  # resumed or fine-tuned: the checkpoint's form, config and weights
        cfg = RegressorConfig(**start["model_config"])
        weights = LossWeights(**start["loss_weights"])
        if refine:
            model = BodyRefiner(cfg, output=start.get("refiner_output") or "residual")
        else:
            model = BodyRegressor(cfg)
        if ckpt is None:  # fine-tuning; a resume loads its state with the optimiser's
            model.load_state_dict(start["model"])
        return model, cfg, weights, False
    if args.init_from_regressor is not None:
        regressor_ckpt = load_checkpoint(args.init_from_regressor, "regressor")
        regressor = BodyRegressor(RegressorConfig(**regressor_ckpt["model_config"]))
        regressor.load_state_dict(regressor_ckpt["model"])
        return from_regressor(regressor), regressor.cfg, new_weights, False
    model = BodyRefiner(new_config) if refine else BodyRegressor(new_config)
    return model, new_config, new_weights, True
