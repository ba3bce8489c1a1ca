"""The committed diffusion body generator through the run-time interface: shapes, finite values,
seeded determinism, and continuity (the frames a window shares with the previous one keep their
codes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsposer_ros import skeleton
from dsposer_ros.errors import ModelError
from dsposer_ros.inference.body_generator import load_body_generator
from dsposer_ros.inference.diffusion_generator import DiffusionBodyGenerator, DiffusionContext
from dsposer_ros.inference.discrete_diffusion import generate_codes
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.training.synthetic import make_windows

MODEL = Path(__file__).resolve().parents[2] / "models" / "body_generator"
B, T = 2, 40


def _inputs(seed: int = 0, hand_dim: int = 9) -> tuple[np.ndarray, ImputedHands]:
    w = make_windows(B, T, hand_dim, seed=seed)
    var = np.full(w.hands.shape, 1e-3)
    return w.head, ImputedHands(w.hands, var, 0.5 * var, w.visible)


@pytest.fixture(scope="module")
def gen() -> DiffusionBodyGenerator:
    g = load_body_generator(MODEL, threads=1, steps=2, samples=3)
    assert isinstance(g, DiffusionBodyGenerator)
    return g


def test_generates_world_bodies_for_every_frame(gen: DiffusionBodyGenerator) -> None:
    head, imputed = _inputs()
    out = gen.generate(head, imputed, None, np.random.default_rng(0))
    assert out.joints_m.shape == (B, T, 22, 3) and out.rotations.shape == (B, T, 22, 3, 3)
    assert out.body.shape == (B, T, 132) and out.num_samples == 3
    assert out.position_std_m.shape == (B, T, 22) and np.all(out.position_std_m >= 0)
    assert np.isfinite(out.joints_m).all() and np.isfinite(out.rotations).all()
    # the head joint sits on the headset (body_repr places the body so)
    assert np.allclose(out.joints_m[..., skeleton.HEAD, :], head[..., 12:15], atol=1e-4)
    assert isinstance(out.context, DiffusionContext) and out.context.codes.shape == (3, B, T)


def test_seeded_runs_repeat(gen: DiffusionBodyGenerator) -> None:
    head, imputed = _inputs()
    a = gen.generate(head, imputed, None, np.random.default_rng(7))
    b = gen.generate(head, imputed, None, np.random.default_rng(7))
    assert np.array_equal(a.context.codes, b.context.codes)
    assert np.array_equal(a.joints_m, b.joints_m)


def test_context_keeps_the_codes_of_shared_frames(gen: DiffusionBodyGenerator) -> None:
    head, imputed = _inputs()
    first = gen.generate(head, imputed, None, np.random.default_rng(1))
    head2, imputed2 = _inputs(seed=3)
    shift = 5
    nxt = gen.generate(head2, imputed2, None, np.random.default_rng(2), first.context, shift)
    prev, new = first.context.codes, nxt.context.codes
    assert np.array_equal(new[..., : T - shift], prev[..., shift:])
    # a context of another batch size is ignored, not an error
    other = gen.generate(head2[:1], ImputedHands(*(x[:1] for x in (
        imputed2.mean, imputed2.aleatoric, imputed2.epistemic, imputed2.observed))),
        None, np.random.default_rng(2), first.context, shift)  # fmt: skip
    assert other.context.codes.shape == (3, 1, T)


def test_revised_frames_get_new_codes_and_the_older_shared_ones_stay() -> None:
    g = load_body_generator(MODEL, threads=1, steps=2, samples=3, revise_frames=8)
    head, imputed = _inputs()
    first = g.generate(head, imputed, None, np.random.default_rng(1))
    head2, imputed2 = _inputs(seed=3)
    shift = 5
    nxt = g.generate(head2, imputed2, None, np.random.default_rng(2), first.context, shift)
    prev, new = first.context.codes, nxt.context.codes
    keep = T - shift - 8
    assert np.array_equal(new[..., :keep], prev[..., shift : shift + keep])
    assert not np.array_equal(new[..., keep : T - shift], prev[..., shift + keep :])
    # revising every shared frame: no context at all
    g.revise_frames = T
    assert g._fixed(first.context, shift, 3 * B) == (None, 0)
    with pytest.raises(ModelError):
        load_body_generator(MODEL, revise_frames=-1)


def test_coupled_sampling_repeats_a_window_whatever_the_rng() -> None:
    # live windows generated afresh: with mean guidance and coupled sampling the same inputs give
    # the same body from any generator state (no flicker); independent draws differ
    head, imputed = _inputs()
    coupled = load_body_generator(MODEL, threads=1, samples=4, guidance="mean",
                                  coupled_sampling=True)  # fmt: skip
    a, b = (coupled.generate(head, imputed, None, np.random.default_rng(k)) for k in (1, 2))
    assert np.array_equal(a.context.codes, b.context.codes)
    assert np.array_equal(a.joints_m, b.joints_m)
    assert not np.array_equal(a.context.codes[0], a.context.codes[-1])  # samples still differ
    fresh = load_body_generator(MODEL, threads=1, samples=4, guidance="mean")
    c, d = (fresh.generate(head, imputed, None, np.random.default_rng(k)) for k in (1, 2))
    assert not np.array_equal(c.context.codes, d.context.codes)


@pytest.mark.parametrize("guidance", ["mean", "sample", "dropout", "embedding", "head_only"])
def test_every_guidance_mode_and_position_only_hands(guidance: str) -> None:
    g = load_body_generator(MODEL, threads=1, steps=1, samples=1, guidance=guidance,
                            uncertainty="total")  # fmt: skip
    head, imputed = _inputs(hand_dim=3)
    out = g.generate(head, imputed, g.offsets_m, np.random.default_rng(0))
    assert np.isfinite(out.joints_m).all() and out.num_samples == 1


def test_bad_settings_are_model_errors() -> None:
    with pytest.raises(ModelError):
        load_body_generator(MODEL, guidance="loud")
    with pytest.raises(ModelError):
        load_body_generator(MODEL, steps=0)


def test_head_only_ignores_the_hands_and_repeats(gen: DiffusionBodyGenerator) -> None:
    head, imputed = _inputs()
    a = gen.generate_head_only(head)
    b = gen.generate_head_only(head)  # seeded by default: the evaluation row is reproducible
    assert np.array_equal(a.joints_m, b.joints_m) and a.joints_m.shape == (B, T, 22, 3)
    far = ImputedHands(imputed.mean + 5.0, imputed.aleatoric, imputed.epistemic, imputed.observed)
    c = gen.generate(head, far, None, np.random.default_rng(0), guidance="head_only")
    assert np.array_equal(c.joints_m, a.joints_m)  # no hand reaches the model
    assert gen.guidance != "head_only"  # the configured mode is unchanged


class _CountingSession:
    """Wraps an onnxruntime session and records the batch of every run."""

    def __init__(self, session) -> None:
        self.session, self.batches = session, []

    def get_inputs(self):
        return self.session.get_inputs()

    def run(self, names, feed):
        self.batches.append(next(iter(feed.values())).shape)
        return self.session.run(names, feed)


def test_samples_with_equal_inputs_share_one_denoiser_run() -> None:
    head, imputed = _inputs()
    g = load_body_generator(MODEL, threads=1, samples=4, guidance="mean", coupled_sampling=True)
    raw, g.denoiser = g.denoiser, _CountingSession(g.denoiser)
    shared = g.generate(head, imputed, None, np.random.default_rng(0))
    assert [s[0] for s in g.denoiser.batches] == [B]  # one window's worth, not 4 x B
    # the same codes as a denoiser run for every sample
    cond = g.conditions(head, imputed, np.random.default_rng(0))
    every = generate_codes(
        lambda tokens, step: raw.run(None, {"tokens": tokens, "step": step, "cond": cond})[0],
        g.schedule, (4 * B, T), 1, np.random.default_rng(0),
        quantiles=(np.arange(4 * B) // B + 0.5) / 4,
    )  # fmt: skip
    assert np.array_equal(shared.context.codes.reshape(4 * B, T), every)
    # conditions drawn per sample ("sample" guidance) or codes kept per sample: a run for all
    g.guidance, g.denoiser.batches = "sample", []
    g.generate(head, imputed, None, np.random.default_rng(0))
    g.guidance = "mean"
    g.generate(head, imputed, None, np.random.default_rng(0), shared.context, shift=1)
    assert [s[0] for s in g.denoiser.batches] == [4 * B, 4 * B]


def test_the_newest_frames_are_decoded_from_the_codes_they_depend_on() -> None:
    g = load_body_generator(MODEL, threads=1, samples=3, guidance="mean", coupled_sampling=True)
    assert g.decoder_reach == 13  # models/body_vqvae/body_vqvae.json
    head, imputed = _inputs()
    whole = g.generate(head, imputed, None, np.random.default_rng(0))
    g.decoder = _CountingSession(g.decoder)
    for n in (1, 2, 5):
        newest = g.generate(head, imputed, None, np.random.default_rng(0), newest=n)
        assert g.decoder.batches[-1] == (3 * B, n + 13)
        np.testing.assert_allclose(newest.joints_m, whole.joints_m[:, -n:], atol=1e-5)
        np.testing.assert_allclose(newest.position_std_m, whole.position_std_m[:, -n:], atol=1e-5)


def test_a_decoder_with_a_fixed_time_axis_decodes_whole_windows() -> None:
    from types import SimpleNamespace

    from dsposer_ros.inference.diffusion_generator import _decoder_reach

    fixed = SimpleNamespace(get_inputs=lambda: [SimpleNamespace(shape=["batch", 40])])
    assert _decoder_reach(MODEL.parent / "body_vqvae", fixed) is None  # as exported before
    g = load_body_generator(MODEL, threads=1, samples=2, guidance="mean", coupled_sampling=True)
    g.decoder_reach = None
    head, imputed = _inputs()
    g.decoder = _CountingSession(g.decoder)
    out = g.generate(head, imputed, None, np.random.default_rng(0), newest=2)
    assert g.decoder.batches == [(2 * B, T)] and out.joints_m.shape == (B, 2, 22, 3)


def test_the_expected_codes_give_one_body_whatever_the_draws() -> None:
    # decode_expected: the published body is the decoding of the expected code embedding, a
    # function of the conditions alone (mean guidance), decoded once per window; the draws give
    # only the spread
    g = load_body_generator(MODEL, threads=1, samples=3, guidance="mean", coupled_sampling=False,
                            decode_expected=True)  # fmt: skip
    head, imputed = _inputs()
    g.expected_decoder = _CountingSession(g.expected_decoder)
    a = g.generate(head, imputed, None, np.random.default_rng(0))
    b = g.generate(head, imputed, None, np.random.default_rng(1))
    assert g.expected_decoder.batches == [(B, T, 512)] * 2
    assert not np.array_equal(a.context.codes, b.context.codes)  # other draws
    np.testing.assert_allclose(a.joints_m, b.joints_m, atol=1e-6)  # one body
    assert not np.allclose(a.position_std_m, b.position_std_m)
    newest = g.generate(head, imputed, None, np.random.default_rng(2), newest=2)
    assert g.expected_decoder.batches[-1] == (B, 2 + 13, 512)
    np.testing.assert_allclose(newest.joints_m, a.joints_m[:, -2:], atol=1e-5)
    # not the mean of the draws' bodies, and no farther from the truth of a synthetic window
    # than a draw's mean is from it: the expectation sits among the samples
    g.decode_expected = False
    drawn = g.generate(head, imputed, None, np.random.default_rng(0))
    assert not np.allclose(drawn.joints_m, a.joints_m, atol=1e-4)
    spread = np.linalg.norm(drawn.joints_m - a.joints_m, axis=-1)
    assert spread.mean() < 3 * drawn.position_std_m.mean()


def test_decode_expected_needs_an_expected_decoder(tmp_path: Path) -> None:
    import json
    import shutil

    gen_dir, vq_dir = tmp_path / "body_generator", tmp_path / "body_vqvae"
    shutil.copytree(MODEL, gen_dir)
    shutil.copytree(MODEL.parent / "body_vqvae", vq_dir)
    meta = json.loads((gen_dir / "body_generator.json").read_text())
    del meta["vqvae"]["expected_decoder_file"]
    (gen_dir / "body_generator.json").write_text(json.dumps(meta))
    g = load_body_generator(gen_dir, threads=1)  # a generator without one still loads
    assert g.expected_decoder is None
    with pytest.raises(ModelError, match="expected-code decoder"):
        load_body_generator(gen_dir, threads=1, decode_expected=True)
    g.decode_expected = True
    head, imputed = _inputs()
    with pytest.raises(ModelError, match="expected-code decoder"):
        g.generate(head, imputed, None, np.random.default_rng(0))
    meta["vqvae"]["expected_decoder_file"] = "body_decoder_expected.onnx"
    meta["vqvae"]["expected_decoder_sha256"] = "0" * 64
    (gen_dir / "body_generator.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="sha256"):
        load_body_generator(gen_dir, threads=1)


def _bones(joints: np.ndarray) -> np.ndarray:
    parents = np.array(skeleton.PARENTS[1:])
    return np.linalg.norm(joints[..., 1:, :] - joints[..., parents, :], axis=-1)


def test_the_committed_refiner_corrects_the_body_live_and_offline() -> None:
    """refine: the body refiner's correction, the same on the newest frames as on the whole
    window (live decodes only those), bone lengths the wearer's, the spread nearly the draws'."""
    head, imputed = _inputs()
    for options in ({}, {"guidance": "mean", "coupled_sampling": True, "decode_expected": True}):
        plain = load_body_generator(MODEL, threads=1, **options)
        refined = load_body_generator(MODEL, threads=1, refine=True, **options)
        a = plain.generate(head, imputed, None, np.random.default_rng(0))
        b = refined.generate(head, imputed, None, np.random.default_rng(0))
        assert np.isfinite(b.joints_m).all()
        moved = np.linalg.norm(b.joints_m - a.joints_m, axis=-1)
        assert 1e-4 < moved.mean() < 0.1  # a correction, not another body
        newest = refined.generate(head, imputed, None, np.random.default_rng(0), newest=2)
        np.testing.assert_allclose(newest.joints_m, b.joints_m[:, -2:], atol=1e-6)
        np.testing.assert_allclose(_bones(b.joints_m), _bones(a.joints_m), atol=1e-6)
        # the draws move with the body: their spread about the same (FK is not linear)
        assert abs(b.position_std_m.mean() / a.position_std_m.mean() - 1) < 0.1


def test_the_draws_keep_their_rotations_about_the_refined_body() -> None:
    from dsposer_ros.geometry import matrix_to_rot6d, rot6d_to_matrix
    from dsposer_ros.inference.diffusion_generator import corrected_draws

    rng = np.random.default_rng(3)

    def rot(x: np.ndarray) -> np.ndarray:
        return rot6d_to_matrix(x.reshape(*x.shape[:-1], 22, 6))

    def rand(*shape: int) -> np.ndarray:  # proper 6D vectors
        return matrix_to_rot6d(rot6d_to_matrix(rng.normal(size=(*shape, 22, 6))))

    draws, body, refined = rand(4, 2, 5).reshape(4, 2, 5, 132), rand(2, 5), rand(2, 5)
    body, refined = body.reshape(2, 5, 132), refined.reshape(2, 5, 132)
    moved = corrected_draws(draws, body, refined)
    # each draw seen from the published body is what it was seen from the body before
    before = np.swapaxes(rot(body), -1, -2)[None] @ rot(draws)
    after = np.swapaxes(rot(refined), -1, -2)[None] @ rot(moved)
    np.testing.assert_allclose(after, before, atol=1e-6)
    np.testing.assert_allclose(rot(corrected_draws(draws, body, body)), rot(draws), atol=1e-6)


def test_position_only_hands_are_not_refined() -> None:
    """The refiner was trained on 9-D hands: position-only ones (video, Ego-Exo4D) get the
    generator's own body."""
    head, imputed = _inputs(hand_dim=3)
    plain = load_body_generator(MODEL, threads=1).generate(head, imputed, None,
                                                           np.random.default_rng(0))  # fmt: skip
    asked = load_body_generator(MODEL, threads=1, refine=True)
    assert asked.refiner_hand_dimensions == 9
    got = asked.generate(head, imputed, None, np.random.default_rng(0))
    np.testing.assert_array_equal(got.joints_m, plain.joints_m)
