"""A tiny exported imputer for inference tests (built once per session with torch)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.inference.hand_window import compute_normalisation


def build_tiny_model(out: Path, hand_dim: int = 9, window: int = 12, members: int = 3,
                     residual: bool = True, perturb: bool = True) -> Path:
    """Export an untrained tiny ensemble with realistic normalisation into `out`.

    residual: the residual imputer (format 2; with perturb, weights perturbed so that the
    residual is not zero), else the paper's MAE (format 1)."""
    torch = pytest.importorskip("torch")
    from dsposer_ros.inference.hand_prior import fit_head_relative_mean
    from dsposer_ros.inference.hand_window import (
        CanonicalisationConfig,
        canonical_frame,
        canonicalise_hands,
        canonicalise_head,
    )
    from dsposer_ros.training.export_imputer import JSON_NAME, ONNX_NAME, export_onnx, metadata
    from dsposer_ros.training.imputer_model import ImputerConfig
    from dsposer_ros.training.residual_imputer import build_imputer
    from dsposer_ros.training.synthetic import make_windows

    torch.manual_seed(0)
    cfg = ImputerConfig(window=window, hand_dim=hand_dim, n_members=members, d_model=16,
                        n_heads=2, n_enc_layers=1, d_dec=16, n_dec_layers=1, residual=residual,
                        head_context=8 if residual else 0,
                        obs_var=(1e-3,) * hand_dim if residual else ())
    model = build_imputer(cfg).eval()
    if residual and perturb:
        with torch.no_grad():
            for p in model.parameters():
                p.add_(0.05 * torch.randn_like(p))
    w = make_windows(64, window, hand_dim, seed=3)
    canon = CanonicalisationConfig()
    frame = canonical_frame(w.head)
    norm = compute_normalisation(canonicalise_head(w.head, frame),
                                 canonicalise_hands(w.hands, frame))
    out.mkdir(parents=True, exist_ok=True)
    export_onnx(model, out / ONNX_NAME)
    ckpt = {"model_config": cfg.to_dict(), "normalisation": norm.to_dict(),
            "canonicalisation": canon.to_dict(), "step": 0, "train_args": {},
            "hand_repr": "position_rot6d" if hand_dim == 9 else "position",
            "prior_offsets": fit_head_relative_mean(w.head, w.hands).tolist()}
    import json

    (out / JSON_NAME).write_text(json.dumps(metadata(ckpt, out / ONNX_NAME)))
    torch.save({"model": model.state_dict(), **ckpt}, out / "ckpt.pt")
    return out


@pytest.fixture(scope="session")
def tiny_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_tiny_model(tmp_path_factory.mktemp("tiny_imputer"))


@pytest.fixture(scope="session")
def tiny_mae_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_tiny_model(tmp_path_factory.mktemp("tiny_mae"), residual=False)


@pytest.fixture(scope="session")
def tiny_model_dir_d3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_tiny_model(tmp_path_factory.mktemp("tiny_imputer_d3"), hand_dim=3)


@pytest.fixture()
def windows() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from dsposer_ros.training.synthetic import make_windows

    w = make_windows(8, 12, 9, seed=7)
    return w.head.astype(np.float64), w.hands.astype(np.float64), w.visible
