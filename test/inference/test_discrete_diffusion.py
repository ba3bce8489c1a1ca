"""The mask-and-replace schedule and posterior (inference.discrete_diffusion) against brute-force
matrix products and Bayes' rule on a small codebook."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from dsposer_ros.inference.discrete_diffusion import (
    MaskReplaceSchedule,
    generate_codes,
    sample_categorical,
    step_sequence,
)

K, T = 6, 10


@pytest.fixture
def schedule() -> MaskReplaceSchedule:
    return MaskReplaceSchedule(T, K, gamma_end=0.8)


def test_transition_columns_are_distributions(schedule: MaskReplaceSchedule) -> None:
    for s, t in [(0, 1), (3, 4), (0, T), (2, 9), (T - 1, T)]:
        q = schedule.matrix(s, t)
        assert np.all(q >= -1e-12)
        assert np.allclose(q.sum(axis=0), 1.0)  # Q[z_t, z_s]: each column a distribution


def test_cumulative_equals_product_of_single_steps(schedule: MaskReplaceSchedule) -> None:
    prod = np.eye(K + 1)
    for t in range(1, T + 1):
        prod = schedule.matrix(t - 1, t) @ prod
        assert np.allclose(prod, schedule.matrix(0, t))
        for s in range(t):  # skipping steps: s -> t is the product of the steps between
            part = np.eye(K + 1)
            for u in range(s + 1, t + 1):
                part = schedule.matrix(u - 1, u) @ part
            assert np.allclose(part, schedule.matrix(s, t))
    alpha, gamma, beta = schedule.cumulative(T)
    assert alpha == pytest.approx(0.0) and gamma == pytest.approx(0.8)
    assert K * beta == pytest.approx(0.2)


def test_forward_probs_match_the_matrix(schedule: MaskReplaceSchedule) -> None:
    z0 = np.arange(K)
    for t in (1, 4, T):
        probs = schedule.forward_probs(z0, np.full(K, t))
        assert np.allclose(probs, schedule.matrix(0, t)[:, :K].T)
        assert np.allclose(probs.sum(-1), 1.0)


def test_forward_samples_follow_the_probabilities(schedule: MaskReplaceSchedule) -> None:
    rng = np.random.default_rng(0)
    z0 = np.full(200_000, 2)
    zt = schedule.sample_forward(z0, np.full(z0.shape, 5), rng)
    freq = np.bincount(zt, minlength=K + 1) / z0.size
    assert np.allclose(freq, schedule.forward_probs(np.array([2]), np.array([5]))[0], atol=4e-3)


def _bayes(schedule: MaskReplaceSchedule, p0: np.ndarray, zt: int, s: int, t: int) -> np.ndarray:
    """sum_z0 q(z_s | z_t, z0) p0(z0), each posterior from Bayes' rule on the matrices."""
    q_s0, q_ts, q_t0 = schedule.matrix(0, s), schedule.matrix(s, t), schedule.matrix(0, t)
    out = np.zeros(K + 1)
    for z0 in range(K):
        joint = q_ts[zt, :] * q_s0[:, z0]  # q(z_t | z_s) q(z_s | z0) over z_s
        out += p0[z0] * joint / q_t0[zt, z0]
    return out


@pytest.mark.parametrize(("s", "t"), [(0, 1), (4, 5), (2, 7), (0, T), (5, T)])
def test_posterior_matches_bayes(schedule: MaskReplaceSchedule, s: int, t: int) -> None:
    rng = np.random.default_rng(1)
    p0 = rng.dirichlet(np.ones(K), size=K + 1)
    zt = np.arange(K + 1)  # every code and [MASK]
    post = schedule.posterior(np.log(p0), zt, s, t)
    assert np.allclose(post.sum(-1), 1.0)
    for i in range(K + 1):
        assert np.allclose(post[i], _bayes(schedule, p0[i], int(zt[i]), s, t), atol=1e-9)


def test_posterior_of_a_known_z0_is_its_marginal_at_s(schedule: MaskReplaceSchedule) -> None:
    """Marginalising z_t: sum_zt q(z_s | z_t, z0) q(z_t | z0) = q(z_s | z0)."""
    z0, s, t = 3, 2, 7
    log_p0 = np.log(np.where(np.arange(K) == z0, 1.0, 1e-30))
    zt = np.arange(K + 1)
    post = schedule.posterior(np.tile(log_p0, (K + 1, 1)), zt, s, t)
    q_t0 = schedule.matrix(0, t)[:, z0]
    assert np.allclose(q_t0 @ post, schedule.matrix(0, s)[:, z0], atol=1e-9)


def test_step_sequences_descend_to_zero() -> None:
    assert step_sequence(100, 4) == [100, 75, 50, 25, 0]
    assert step_sequence(100, 1) == [100, 0]
    assert step_sequence(10, 50) == list(range(10, -1, -1))


def test_sample_categorical_frequencies() -> None:
    p = np.array([0.1, 0.0, 0.6, 0.3])
    draws = sample_categorical(np.tile(p, (100_000, 1)), np.random.default_rng(2))
    assert np.allclose(np.bincount(draws, minlength=4) / draws.size, p, atol=5e-3)


def test_sample_categorical_at_quantiles_agrees_where_distributions_do() -> None:
    p = np.array([0.1, 0.0, 0.6, 0.3])
    rows = np.tile(p, (3, 5, 1))  # 3 rows of 5 frames, one distribution
    draws = sample_categorical(rows, np.random.default_rng(0), np.array([0.05, 0.5, 0.95]))
    assert np.array_equal(draws, np.array([[0] * 5, [2] * 5, [3] * 5]))  # the quantiles' codes
    # a small change of the distribution keeps the code; fresh uniforms flicker
    q = np.array([0.12, 0.0, 0.58, 0.3])
    quarters = (np.arange(4) + 0.5) / 4
    coupled = [sample_categorical(np.tile(x, (4, 1)), np.random.default_rng(k), quarters)
               for k, x in enumerate((p, q))]  # fmt: skip
    assert np.array_equal(*coupled)
    fresh = [sample_categorical(np.tile(x, (4, 1)), np.random.default_rng(k)) for k, x in
             enumerate((p, q, p, q, p))]  # fmt: skip
    assert any(not np.array_equal(a, b) for a, b in itertools.pairwise(fresh))
    # drawn at uniform quantiles, the law is the distribution's
    u = np.random.default_rng(5).uniform(size=100_000)
    draws = sample_categorical(np.tile(p, (100_000, 1)), np.random.default_rng(0), u)
    assert np.allclose(np.bincount(draws, minlength=4) / draws.size, p, atol=5e-3)


def test_generate_codes_keeps_fixed_frames_and_follows_a_sure_denoiser(
    schedule: MaskReplaceSchedule,
) -> None:
    target = np.array([[0, 1, 2, 3, 4, 5, 0, 1]])
    calls = []

    def denoise(tokens: np.ndarray, step: np.ndarray) -> np.ndarray:
        calls.append(int(step[0]))
        logp = np.full((*tokens.shape, K), -1e9)
        np.put_along_axis(logp, target[..., None], 0.0, axis=-1)
        return logp

    rng = np.random.default_rng(3)
    out = generate_codes(denoise, schedule, target.shape, 3, rng)
    assert np.array_equal(out, target) and calls == step_sequence(T, 3)[:-1]
    fixed = np.array([[5, 5, 5, 0, 0, 0, 0, 0]])
    out = generate_codes(denoise, schedule, target.shape, 3, rng, fixed, 3)
    assert np.array_equal(out[:, :3], fixed[:, :3]) and np.array_equal(out[:, 3:], target[:, 3:])


@pytest.mark.parametrize("steps", [1, 3])
@pytest.mark.parametrize("coupled", [False, True])
def test_groups_of_equal_inputs_draw_as_the_tiled_rows_do(
    schedule: MaskReplaceSchedule, steps: int, coupled: bool
) -> None:
    # 3 samples of 2 windows whose denoiser inputs are equal: the first step runs on 2 rows and
    # the codes equal those of every row denoised (the same draws from the same generator)
    logits = np.random.default_rng(1).normal(size=(2, 8, K)) * 2

    def denoise(tokens: np.ndarray, step: np.ndarray) -> np.ndarray:
        rows.append(len(tokens))
        # depends on the tokens too, so later steps see the diverged draws
        base = np.tile(logits, (len(tokens) // 2, 1, 1))
        return base + 0.3 * (tokens[..., None] == np.arange(K))

    quantiles = (np.arange(6) // 2 + 0.5) / 3 if coupled else None
    rows: list[int] = []
    tiled = generate_codes(denoise, schedule, (6, 8), steps, np.random.default_rng(4),
                           quantiles=quantiles)  # fmt: skip
    assert rows == [6] * steps
    rows = []
    grouped = generate_codes(denoise, schedule, (6, 8), steps, np.random.default_rng(4),
                             quantiles=quantiles, groups=3)  # fmt: skip
    assert rows == [2] + [6] * (steps - 1)
    assert np.array_equal(grouped, tiled)
    with pytest.raises(ValueError):
        generate_codes(denoise, schedule, (6, 8), 1, np.random.default_rng(4),
                       fixed=np.zeros((6, 8), np.int64), fixed_count=2, groups=3)  # fmt: skip


def test_the_last_steps_distributions_are_returned_for_decoding(
    schedule: MaskReplaceSchedule,
) -> None:
    logits = np.random.default_rng(2).normal(size=(3, 8, K))

    def denoise(tokens: np.ndarray, step: np.ndarray) -> np.ndarray:
        return logits[: len(tokens)] - np.log(np.exp(logits[: len(tokens)]).sum(-1, keepdims=True))

    probs: list[np.ndarray] = []
    fixed = np.array([[4] * 8, [1] * 8, [0] * 8])
    codes = generate_codes(denoise, schedule, (3, 8), 2, np.random.default_rng(0), fixed, 3,
                           last_probs=probs)  # fmt: skip
    assert len(probs) == 1 and probs[0].shape == (3, 8, K)
    np.testing.assert_allclose(probs[0].sum(-1), 1.0)
    # the kept frames are sure of their codes; the new ones carry the network's distribution
    assert np.array_equal(probs[0][:, :3].argmax(-1), fixed[:, :3]) and probs[0][:, :3].max() == 1
    expected = np.exp(logits[:, 3:]) / np.exp(logits[:, 3:]).sum(-1, keepdims=True)
    np.testing.assert_allclose(probs[0][:, 3:], expected, rtol=1e-6)
    assert np.array_equal(codes[:, :3], fixed[:, :3])
