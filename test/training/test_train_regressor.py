"""Body regressor: the training CLI runs, resumes exactly, exports an ONNX graph that matches torch,
and the run-time RegressionBodyGenerator (through load_body_generator) gives the torch model's
bodies."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers.regressor_windows import write_windows

from dsposer_ros import skeleton
from dsposer_ros.errors import ModelError
from dsposer_ros.inference.body_condition import COND_DIM, condition_features
from dsposer_ros.inference.body_generator import GENERATOR_JSON, load_body_generator
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.training import export_regressor
from dsposer_ros.training.train_regressor import main

TINY = [
    "--width", "16", "--layers", "1", "--heads", "2", "--ff", "16", "--batch", "4",
    "--eval-every", "2", "--warmup", "2", "--threads", "1", "--no-progress",
]  # fmt: skip


@pytest.fixture()
def windows(tmp_path: Path) -> tuple[Path, Path]:
    write_windows(tmp_path / "train.npz", 8, seed=0)
    write_windows(tmp_path / "val.npz", 3, seed=1)
    return tmp_path / "train.npz", tmp_path / "val.npz"


def _log(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


def _args(windows: tuple[Path, Path], out: Path, steps: int, *extra: str) -> list[str]:
    data, val = windows
    return ["--data", str(data), "--val", str(val), "--out", str(out), "--steps", str(steps),
            *TINY, *extra]  # fmt: skip


def test_train_then_resume_continues_the_same_run(windows, tmp_path: Path) -> None:
    main(_args(windows, tmp_path / "a", 3))
    ckpt = torch.load(tmp_path / "a" / "ckpt.pt", weights_only=False)
    assert ckpt["step"] == 3 and ckpt["model_config"]["width"] == 16
    assert float(ckpt["model"]["cond_std"].min()) > 0
    main(_args(windows, tmp_path / "a", 6))
    main(_args(windows, tmp_path / "b", 6))
    resumed, straight = _log(tmp_path / "a"), _log(tmp_path / "b")
    assert [r["step"] for r in resumed] == [2, 3, 4, 6]
    assert resumed[-1]["loss"] == straight[-1]["loss"]  # seeded, generators in the checkpoint
    assert {"val_mean_cm", "val_head_only_cm"} <= set(resumed[-1])


def test_unknown_guidance_is_refused(windows, tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="unknown mode"):
        main(_args(windows, tmp_path / "x", 2, "--guidance", "mean,guess"))


def test_export_parity_and_the_runtime_generator(windows, tmp_path: Path) -> None:
    data, val = windows
    main(_args(windows, tmp_path / "run", 4, "--guidance", "mean,embedding"))
    out = tmp_path / "m"
    export_regressor.main(["--ckpt", str(tmp_path / "run" / "ckpt.pt"), "--data", str(data),
                           "--val", str(val), "--out", str(out)])  # fmt: skip
    meta = json.loads((out / GENERATOR_JSON).read_text())
    assert meta["kind"] == "regression" and meta["window"] == 40 and meta["fps"] == 30.0
    assert np.asarray(meta["default_offsets_m"]).shape == (22, 3)
    assert meta["parity"]["max_abs_body"] < 1e-4
    assert meta["guidance"] == "mean" and meta["guidance_modes_trained"] == ["mean", "embedding"]
    gen = load_body_generator(out, threads=1)
    assert gen.kind == "regression" and gen.window == 40
    train = np.load(data)
    head, mean = train["head"][:2], train["mean"][:2]
    imputed = ImputedHands(mean, train["aleatoric"][:2], train["epistemic"][:2],
                           np.ones(mean.shape[:-1], bool))  # fmt: skip
    got = gen.generate(head, imputed, train["offsets"][:2])
    model, _ = export_regressor.load_checkpoint(tmp_path / "run" / "ckpt.pt")
    cond = condition_features(head, mean, np.zeros_like(mean), "mean")
    assert cond.shape == (2, 40, COND_DIM)
    with torch.no_grad():
        want = model(torch.from_numpy(cond)).numpy()
    assert np.abs(got.body - want).max() < 1e-4
    assert got.joints_m.shape == (2, 40, 22, 3) and got.num_samples == 1
    # the head joint sits on the headset
    assert np.abs(got.joints_m[:, :, skeleton.HEAD] - head[..., 12:15]).max() < 1e-5
    assert load_body_generator(out, threads=1, guidance="embedding").guidance == "embedding"
    head_only = gen.generate_head_only(head, train["offsets"][:2])
    assert head_only.joints_m.shape == (2, 40, 22, 3)


def test_generator_refuses_untrained_embedding_and_a_changed_graph(windows, tmp_path) -> None:
    data, val = windows
    main(_args(windows, tmp_path / "run", 2))
    out = tmp_path / "m"
    export_regressor.main(["--ckpt", str(tmp_path / "run" / "ckpt.pt"), "--data", str(data),
                           "--val", str(val), "--out", str(out)])  # fmt: skip
    with pytest.raises(ModelError, match="embedding"):
        load_body_generator(out, threads=1, guidance="embedding")
    with pytest.raises(ModelError, match="guidance"):
        load_body_generator(out, threads=1, guidance="guess")
    with (out / export_regressor.ONNX_NAME).open("ab") as f:
        f.write(b"\0")
    with pytest.raises(ModelError, match="sha256"):
        load_body_generator(out, threads=1)


def test_resume_schedule_restart_warms_up_again(windows, tmp_path: Path) -> None:
    run = tmp_path / "run"
    main(_args(windows, run, 4))
    main(_args(windows, run, 8, "--lr", "4e-4", "--resume-schedule", "restart"))
    lr = {r["step"]: r["lr"] for r in _log(run)}
    assert torch.load(run / "ckpt.pt", weights_only=False)["schedule_origin"][0] == 4
    # step 6 is the second update of the new schedule (warm-up 2): the new peak
    assert np.isclose(lr[6], 4e-4) and lr[8] < lr[6]
