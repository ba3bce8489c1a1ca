"""Training CLI: runs, writes a self-describing checkpoint, resumes; extra masking only hides."""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from dsposer_ros.training.train_imputer import (
    build_parser,
    extra_mask,
    lr_at,
    main,
    reveal_spans,
)

TINY = ["--data", "synthetic", "--synthetic-n", "64", "--members", "2", "--d-model", "16",
        "--n-heads", "2", "--enc-layers", "1", "--dec-layers", "1", "--batch", "4",
        "--eval-every", "2", "--window", "12", "--threads", "1"]


def test_train_then_resume(tmp_path: Path) -> None:
    out = tmp_path / "run"
    main(["--out", str(out), "--steps", "3", *TINY])
    ckpt = torch.load(out / "ckpt.pt", weights_only=False)
    assert ckpt["step"] == 3
    assert ckpt["model_config"]["n_members"] == 2 and ckpt["model_config"]["window"] == 12
    assert set(ckpt["normalisation"]) == {"head_mean", "head_std", "hand_mean", "hand_std"}
    w0 = ckpt["model"]["head_mean.weight"].clone()
    main(["--out", str(out), "--steps", "5", *TINY])
    ckpt = torch.load(out / "ckpt.pt", weights_only=False)
    assert ckpt["step"] == 5
    assert not torch.equal(ckpt["model"]["head_mean.weight"], w0)
    steps = [json.loads(line)["step"] for line in (out / "log.jsonl").read_text().splitlines()]
    assert steps == [2, 3, 4, 5]


def test_lr_schedule_restarts_at_its_origin() -> None:
    args = build_parser().parse_args(["--out", "x", "--steps", "100000", "--lr", "5e-4",
                                      "--warmup", "100", "--max-minutes", "28"])
    origin = (3916, 2100.0)
    assert math.isclose(lr_at(3916, args, 2100.0, origin), 5e-4 / 100)  # warm-up afresh
    assert math.isclose(lr_at(4016, args, 2100.0, origin), 5e-4)  # top of a fresh cosine
    assert math.isclose(lr_at(5000, args, 2100.0 + 14 * 60, origin), 5e-4 * (0.05 + 0.95 / 2))
    assert math.isclose(lr_at(9000, args, 2100.0 + 28 * 60, origin), 5e-4 * 0.05)
    # without an origin the same step and time are past the 28 min horizon: the floor
    assert math.isclose(lr_at(3916, args, 2100.0), 5e-4 * 0.05)


def test_resume_with_restart_schedule_warms_up_again(tmp_path: Path) -> None:
    out = tmp_path / "run"
    main(["--out", str(out), "--steps", "3", "--warmup", "10", *TINY])
    main(["--out", str(out), "--steps", "5", "--warmup", "10", "--restart-schedule", *TINY])
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    lr = {r["step"]: r["lr"] for r in log}
    assert math.isclose(lr[2], 1e-3 * 2 / 10)  # lr of the step that ended there (step 1)
    assert math.isclose(lr[4], 1e-3 * 1 / 10)  # step 3 is the first of the new warm-up


def test_extra_mask_only_hides() -> None:
    g = torch.Generator().manual_seed(0)
    vis = torch.rand(2, 50, 40, 2, generator=g) < 0.5
    assert torch.equal(extra_mask(vis, 0.0, g), vis)
    out = extra_mask(vis, 1.0, g)
    assert not (out & ~vis).any()  # never reveals
    assert out.sum() < vis.sum()


def test_reveal_spans_only_reveals_contiguous_spans() -> None:
    g = torch.Generator().manual_seed(1)
    vis = torch.zeros(300, 40, 2, dtype=torch.bool)
    assert torch.equal(reveal_spans(vis, 0.0, g), vis)
    out = reveal_spans(vis, 1.0, g)
    assert out.any(1).all()  # every (window, hand) got a span
    assert (out.sum(1) <= 20).all()  # at most T/2 frames
    # one contiguous run: at most one rising edge per (window, hand)
    rises = (out[:, 1:] & ~out[:, :-1]).sum(1) + out[:, 0]
    assert (rises == 1).all()
    some = torch.rand(300, 40, 2, generator=g) < 0.3
    assert not (some & ~reveal_spans(some, 0.5, g)).any()  # never hides


def test_a_head_relative_prior_travels_from_training_to_the_node(tmp_path: Path) -> None:
    """--prior head_relative: in the checkpoint, kept on resume (with the observation std, in the
    stored arguments too), in the exported JSON, and the loaded imputer feeds the network that
    prior."""
    import numpy as np

    from dsposer_ros.inference.hand_prior import prior_inputs
    from dsposer_ros.inference.imputer import HandTrajectoryImputer
    from dsposer_ros.training.export_imputer import main as export
    from dsposer_ros.training.synthetic import make_windows

    out = tmp_path / "run"
    main(["--out", str(out), "--steps", "2", "--prior", "head_relative", "--obs-std-pos", "0.02",
          *TINY])
    main(["--out", str(out), "--steps", "3", *TINY])  # resumed: the checkpoint's prior
    ckpt = torch.load(out / "ckpt.pt", weights_only=False)
    assert ckpt["step"] == 3 and ckpt["prior_kind"] == "head_relative"
    assert ckpt["train_args"]["prior"] == "head_relative"  # the record says what was used
    assert ckpt["train_args"]["obs_std_pos"] == 0.02
    export(["--ckpt", str(out / "ckpt.pt"), "--out", str(tmp_path / "m"), "--parity-windows",
            "0"])
    assert json.loads((tmp_path / "m" / "hand_imputer.json").read_text())["prior_kind"] == (
        "head_relative")
    imp = HandTrajectoryImputer.from_directory(tmp_path / "m")
    assert imp.prior_kind == "head_relative"
    w = make_windows(2, 12, 9, seed=3)
    vis = np.zeros((2, 12, 2), bool)
    vis[:, [1, 10], 0] = True
    feed, frame = imp.model_feed(w.head, w.hands, vis)
    want, _ = prior_inputs(w.head, w.hands, vis, imp.prior_offsets, imp.norm, frame,
                           imp.canon.forward_axis, kind="head_relative")
    world, _ = prior_inputs(w.head, w.hands, vis, imp.prior_offsets, imp.norm, frame,
                            imp.canon.forward_axis)
    np.testing.assert_array_equal(feed["prior"], want)
    assert np.abs(feed["prior"] - world).max() > 1e-3
