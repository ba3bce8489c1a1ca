"""The body refiner: it starts as the identity, trains and resumes through train_regressor
--refine-data, exports beside a diffusion generator, and the generator's `refine` option applies
it as torch does (whole windows and newest frames alike)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers.regressor_windows import write_windows

from dsposer_ros.errors import ModelError
from dsposer_ros.inference.body_condition import COND_DIM, condition_features
from dsposer_ros.inference.body_generator import GENERATOR_JSON, load_body_generator
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.training import export_refiner, export_regressor
from dsposer_ros.training.body_refiner import BodyRefiner, borrowed_residuals, from_regressor
from dsposer_ros.training.body_regressor import RegressorConfig
from dsposer_ros.training.train_regressor import main

MODELS = Path(__file__).resolve().parents[2] / "models"
TINY = [
    "--width", "16", "--layers", "1", "--heads", "2", "--ff", "16", "--batch", "4",
    "--eval-every", "2", "--warmup", "2", "--threads", "1", "--no-progress",
    "--head-only-share", "0",
]  # fmt: skip


def _windows_with_generated(path: Path, n: int, seed: int) -> tuple[Path, Path]:
    """Windows and a stand-in for the generator's bodies of them: the true body plus noise, one
    noise per setting."""
    data = write_windows(path / f"w{seed}.npz", n, seed=seed)
    rng = np.random.default_rng(seed)
    body = data["body"].astype(np.float32)
    gen = {s: (body + rng.normal(0, 0.05, body.shape)).astype(np.float16)
           for s in ("offline", "live")}  # fmt: skip
    np.savez(path / f"g{seed}.npz", **gen)
    return path / f"w{seed}.npz", path / f"g{seed}.npz"


@pytest.fixture()
def files(tmp_path: Path) -> dict[str, Path]:
    data, gen = _windows_with_generated(tmp_path, 8, 0)
    val, val_gen = _windows_with_generated(tmp_path, 3, 1)
    return {"data": data, "gen": gen, "val": val, "val_gen": val_gen}


def _args(f: dict[str, Path], out: Path, steps: int, *extra: str) -> list[str]:
    return ["--data", str(f["data"]), "--val", str(f["val"]), "--out", str(out),
            "--refine-data", str(f["gen"]), "--refine-val", str(f["val_gen"]),
            "--steps", str(steps), *TINY, *extra]  # fmt: skip


def test_an_untrained_refiner_returns_the_generated_body() -> None:
    model = BodyRefiner(RegressorConfig(width=16, layers=1, heads=2, ff=16)).eval()
    cond, body = torch.randn(2, 40, COND_DIM), torch.randn(2, 40, 132)
    with torch.no_grad():
        assert torch.equal(model(cond, body), body)


def test_borrowed_residuals_add_another_windows_scaled_error() -> None:
    rng = np.random.default_rng(0)
    truth = rng.normal(size=(8, 40, 132)).astype(np.float32)
    generated = truth + 0.1 * rng.normal(size=truth.shape).astype(np.float32)
    assert borrowed_residuals(generated, truth, rng, 0.0) is generated
    out = borrowed_residuals(generated, truth, rng, 2.0)
    added = out - generated
    residual = (truth - generated).reshape(8, -1)
    for i in range(8):  # a multiple in [0, 2] of one other window's residual, never its own
        flat = added[i].reshape(-1)
        j = int(np.argmax(np.abs(residual @ flat)))
        scale = float(flat @ residual[j] / (residual[j] @ residual[j]))
        assert j != i and 0.0 <= scale <= 2.0
        np.testing.assert_allclose(flat, scale * residual[j], atol=1e-5)


def test_refiner_trains_with_borrowed_residuals(files, tmp_path: Path) -> None:
    main(_args(files, tmp_path / "a", 2, "--borrow-residuals", "2"))
    ckpt = torch.load(tmp_path / "a" / "ckpt.pt", weights_only=False)
    assert ckpt["train_args"]["borrow_residuals"] == 2.0


def test_refiner_training_learns_resumes_and_records_its_kind(files, tmp_path: Path) -> None:
    # 3 steps: the schedules of a 3- and a 6-step run agree up to there (warm-up 2)
    main(_args(files, tmp_path / "a", 3, "--lr", "3e-3"))
    main(_args(files, tmp_path / "a", 6, "--lr", "3e-3"))
    main(_args(files, tmp_path / "b", 6, "--lr", "3e-3"))
    ckpt = torch.load(tmp_path / "a" / "ckpt.pt", weights_only=False)
    assert ckpt["model_kind"] == "refiner" and ckpt["step"] == 6
    assert float(ckpt["model"]["residual_std"].min()) > 0
    log = [json.loads(x) for x in (tmp_path / "a" / "log.jsonl").read_text().splitlines()]
    straight = [json.loads(x) for x in (tmp_path / "b" / "log.jsonl").read_text().splitlines()]
    assert log[-1]["loss"] == straight[-1]["loss"]  # the resumed run is the straight one
    assert {"val_offline_cm", "val_live_cm"} <= set(log[-1])
    with pytest.raises(SystemExit, match="refine-val"):
        main(["--data", str(files["data"]), "--val", str(files["val"]), "--out",
              str(tmp_path / "c"), "--refine-data", str(files["gen"]), *TINY])  # fmt: skip


@pytest.fixture()
def generator_copy(tmp_path: Path) -> Path:
    """The committed generator and its VQ-VAE, copied (the refiner is written beside it)."""
    for name in ("body_generator", "body_vqvae"):
        shutil.copytree(MODELS / name, tmp_path / "models" / name)
    meta_path = tmp_path / "models" / "body_generator" / GENERATOR_JSON
    meta = json.loads(meta_path.read_text())
    meta.pop("refiner", None)
    meta["defaults"].pop("refine", None)
    (tmp_path / "models" / "body_generator" / export_refiner.ONNX_NAME).unlink(missing_ok=True)
    meta_path.write_text(json.dumps(meta))
    return tmp_path / "models" / "body_generator"


def _export(files: dict[str, Path], ckpt: Path, generator: Path) -> None:
    export_refiner.main(["--ckpt", str(ckpt), "--val", str(files["val"]), "--refine-val",
                         str(files["val_gen"]), "--generator", str(generator)])  # fmt: skip


def _inputs(files: dict[str, Path]) -> tuple[np.ndarray, ImputedHands, np.ndarray]:
    d = np.load(files["val"])
    hands = ImputedHands(d["mean"], d["aleatoric"], d["epistemic"],
                         np.ones(d["mean"].shape[:-1], bool))  # fmt: skip
    return d["head"].astype(np.float64), hands, d["offsets"].astype(np.float64)


def test_the_generator_applies_the_refiner(files, generator_copy: Path, tmp_path) -> None:
    with pytest.raises(ModelError, match="refiner"):
        load_body_generator(generator_copy, threads=1, refine=True)
    head, hands, offsets = _inputs(files)
    plain = load_body_generator(generator_copy, threads=1, guidance="mean")
    want = plain.generate(head, hands, offsets, np.random.default_rng(0))

    # an untrained refiner (lr 0: the identity) changes nothing
    main(_args(files, tmp_path / "zero", 1, "--lr", "0"))
    _export(files, tmp_path / "zero" / "ckpt.pt", generator_copy)
    meta = json.loads((generator_copy / GENERATOR_JSON).read_text())
    assert meta["refiner"]["parity"]["max_abs_body"] < 1e-4
    same = load_body_generator(generator_copy, threads=1, guidance="mean", refine=True)
    got = same.generate(head, hands, offsets, np.random.default_rng(0))
    assert np.abs(got.joints_m - want.joints_m).max() < 1e-5
    assert np.allclose(got.position_std_m, want.position_std_m, atol=1e-6)

    # a trained one: the generator's body through the torch model, the draws moved with it
    main(_args(files, tmp_path / "run", 6, "--lr", "3e-3"))
    _export(files, tmp_path / "run" / "ckpt.pt", generator_copy)
    gen = load_body_generator(generator_copy, threads=1, guidance="mean", refine=True)
    got = gen.generate(head, hands, offsets, np.random.default_rng(0))
    model, _ = export_refiner.load_refiner(tmp_path / "run" / "ckpt.pt")
    cond = condition_features(head, hands.mean, hands.aleatoric, "mean")
    with torch.no_grad():
        refined = model(torch.from_numpy(cond), torch.from_numpy(want.body)).numpy()
    assert np.abs(got.body - refined).max() < 1e-4
    assert np.abs(got.body - want.body).max() > 1e-3  # it did change the body
    # the spread moves only a little (FK is not linear in the 6D residual the draws get)
    assert np.allclose(got.position_std_m, want.position_std_m, rtol=0.05, atol=1e-3)
    newest = gen.generate(head, hands, offsets, np.random.default_rng(0), newest=2)
    assert np.abs(newest.joints_m - got.joints_m[:, -2:]).max() < 1e-6
    # head-only conditions were never refined in training: that row is the generator's own
    alone = gen.generate_head_only(head, offsets)
    assert np.abs(alone.joints_m - plain.generate_head_only(head, offsets).joints_m).max() < 1e-9
    # with sample guidance the refiner still gets the mean conditions
    sampled = load_body_generator(generator_copy, threads=1, refine=True)
    sampled_out = sampled.generate(head, hands, offsets, np.random.default_rng(0))
    assert sampled_out.body.shape == (3, 40, 132)

    with (generator_copy / export_refiner.ONNX_NAME).open("ab") as f:
        f.write(b"\0")
    with pytest.raises(ModelError, match="sha256"):
        load_body_generator(generator_copy, threads=1)


def test_a_node_asking_for_refine_serves_a_model_without_a_refiner(generator_copy) -> None:
    from dsposer_ros.inference.body_generator import load_with_options

    gen, ignored = load_with_options(generator_copy, 1, {"refine": True, "samples": 2})
    assert ignored == ["refine"] and gen.refiner is None and gen.samples == 2


def test_the_refiner_data_are_the_unrefined_generators_bodies() -> None:
    from dsposer_ros.training.refiner_data import setting_options

    live = setting_options("live")  # config/live.yaml refines; the data must not
    assert live["refine"] is False and live["decode_expected"] is True
    assert setting_options("offline") == {"refine": False}


def test_a_refiner_started_from_a_regressor_gives_the_regressors_body(
    files, generator_copy: Path, tmp_path: Path
) -> None:
    reg_args = ["--data", str(files["data"]), "--val", str(files["val"]), "--out",
                str(tmp_path / "reg"), "--steps", "4", "--lr", "3e-3", *TINY]  # fmt: skip
    main(reg_args)
    regressor, _ = export_regressor.load_checkpoint(tmp_path / "reg" / "ckpt.pt")
    model = from_regressor(regressor).eval()
    cond, body = torch.randn(2, 40, COND_DIM), torch.randn(2, 40, 132)
    with torch.no_grad():  # whatever the generated body: the regressor's answer
        np.testing.assert_allclose(model(cond, body).numpy(), regressor(cond).numpy(), atol=1e-5)
        assert torch.equal(model(cond, body), model(cond, 2 * body))

    # trained from it: the size is the regressor's, the output form travels with the checkpoint
    start = ["--init-from-regressor", str(tmp_path / "reg" / "ckpt.pt"), "--lr", "3e-3"]
    main(_args(files, tmp_path / "a", 3, *start, "--width", "32"))
    main(_args(files, tmp_path / "a", 6, *start))
    main(_args(files, tmp_path / "b", 6, *start))
    ckpt = torch.load(tmp_path / "a" / "ckpt.pt", weights_only=False)
    assert ckpt["refiner_output"] == "body" and ckpt["model_config"]["width"] == 16
    log = [json.loads(x) for x in (tmp_path / "a" / "log.jsonl").read_text().splitlines()]
    straight = [json.loads(x) for x in (tmp_path / "b" / "log.jsonl").read_text().splitlines()]
    assert log[-1]["loss"] == straight[-1]["loss"]
    trained, _ = export_refiner.load_refiner(tmp_path / "a" / "ckpt.pt")
    with torch.no_grad():  # it learnt to use the generated body
        assert not torch.equal(trained(cond, body), trained(cond, 2 * body))
    _export(files, tmp_path / "a" / "ckpt.pt", generator_copy)
    meta = json.loads((generator_copy / GENERATOR_JSON).read_text())
    assert meta["refiner"]["output"] == "body" and meta["refiner"]["parity"]["max_abs_body"] < 1e-4
    with pytest.raises(SystemExit, match="refiner"):
        main([*reg_args[:5], str(tmp_path / "c"), *start, *TINY])


def test_fine_tuning_starts_from_a_checkpoint_on_new_data(files, tmp_path: Path) -> None:
    main(_args(files, tmp_path / "a", 3, "--lr", "3e-3"))
    start = torch.load(tmp_path / "a" / "ckpt.pt", weights_only=False)
    new_data, new_gen = _windows_with_generated(tmp_path, 8, 2)  # other windows, other statistics
    tuned_args = [*_args(files, tmp_path / "ft", 2), "--width", "32",
                  "--init-from", str(tmp_path / "a" / "ckpt.pt")]  # fmt: skip
    tuned_args[tuned_args.index("--data") + 1] = str(new_data)
    tuned_args[tuned_args.index("--refine-data") + 1] = str(new_gen)
    main(tuned_args)
    tuned = torch.load(tmp_path / "ft" / "ckpt.pt", weights_only=False)
    # the starting run's size, form and normalisation; a schedule of its own from step 0
    assert tuned["step"] == 2 and tuned["model_config"] == start["model_config"]
    assert tuned["train_args"]["init_from"] == str(tmp_path / "a" / "ckpt.pt")
    for key in ("cond_mean", "cond_std", "residual_std"):
        assert torch.equal(tuned["model"][key], start["model"][key])
    assert not torch.equal(tuned["model"]["embed.weight"], start["model"]["embed.weight"])
    fresh_args = tuned_args[:-2]  # without --init-from
    fresh_args[fresh_args.index("--out") + 1] = str(tmp_path / "fresh")
    main(fresh_args)
    fresh = torch.load(tmp_path / "fresh" / "ckpt.pt", weights_only=False)
    assert not torch.equal(fresh["model"]["cond_mean"], start["model"]["cond_mean"])

    # a regressor is fine-tuned the same way; the kinds do not mix
    reg = ["--data", str(files["data"]), "--val", str(files["val"]), "--steps", "2", *TINY]
    main([*reg, "--out", str(tmp_path / "reg")])
    main([*reg, "--out", str(tmp_path / "reg_ft"), "--init-from", str(tmp_path / "reg/ckpt.pt")])
    assert torch.load(tmp_path / "reg_ft/ckpt.pt", weights_only=False)["model_kind"] == "regressor"
    with pytest.raises(SystemExit, match="not a refiner checkpoint"):
        main([*_args(files, tmp_path / "x", 2), "--init-from", str(tmp_path / "reg/ckpt.pt")])
    with pytest.raises(SystemExit, match="not a regressor checkpoint"):
        main([*reg, "--out", str(tmp_path / "y"), "--init-from", str(tmp_path / "a/ckpt.pt")])
    with pytest.raises(SystemExit, match="exclude each other"):
        main([*_args(files, tmp_path / "z", 2), "--init-from", str(tmp_path / "a/ckpt.pt"),
              "--init-from-regressor", str(tmp_path / "reg/ckpt.pt")])  # fmt: skip
