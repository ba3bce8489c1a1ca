"""Does the body generator's denoiser follow the codes kept from the previous window?

A one-off diagnostic behind the choice of `chain_context` (live, stride 1): the chained stream
runs on a bundled bag, every fifth denoiser call is repeated with the kept codes masked, and the
newest frame's code distribution is compared (KL, argmax agreement), plus how often its argmax is
the previous frame's kept code. Usage: python scripts/probe_context_codes.py [BAG ...]
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from dsposer_ros.evaluation.bench_body_stream import run_stream, stream_inputs
from dsposer_ros.inference.body_generator import default_offsets, load_body_generator
from dsposer_ros.inference.body_stream import BodyStream
from dsposer_ros.resources import find_resource


class RecordingSession:
    def __init__(self, session: Any) -> None:
        self.session, self.feeds = session, []

    def run(self, out: Any, feed: dict) -> Any:
        self.feeds.append({k: v.copy() for k, v in feed.items()})
        return self.session.run(out, feed)


def softmax(logp: np.ndarray) -> np.ndarray:
    p = np.exp(logp - logp.max(-1, keepdims=True))
    return p / p.sum(-1, keepdims=True)


def main(bags: list[str]) -> None:
    gen = load_body_generator(find_resource("models/body_generator"), threads=1)
    real = gen.denoiser
    for bag in bags:
        gen.denoiser = rec = RecordingSession(real)
        stream = BodyStream(gen, default_offsets(gen.meta), blend_frames=5,
                            rng=np.random.default_rng(0), carry_ahead=0.75)  # fmt: skip
        run_stream(stream, stream_inputs(find_resource(f"bags/{bag}"), stride=1))
        mask = gen.schedule.mask_token
        kl, agree, follows = [], [], []
        for feed in rec.feeds[1::5]:
            tokens = feed["tokens"]
            if not (tokens[:, :-1] != mask).all():  # not a chained call
                continue
            p = softmax(real.run(None, feed)[0][:, -1])
            q = softmax(real.run(None, {**feed, "tokens": np.full_like(tokens, mask)})[0][:, -1])
            kl.append(float((p * (np.log(p + 1e-12) - np.log(q + 1e-12))).sum(-1).mean()))
            agree.append(float((p.argmax(-1) == q.argmax(-1)).mean()))
            follows.append(float((p.argmax(-1) == tokens[:, -2]).mean()))
        print(f"{bag}: {len(kl)} chained calls, newest frame KL(kept || masked) "
              f"{np.mean(kl):.2f} nats, same argmax {np.mean(agree):.0%}, argmax = previous "
              f"frame's kept code {np.mean(follows):.0%}")
    gen.denoiser = real


if __name__ == "__main__":
    main(sys.argv[1:] or ["bandai_test_walk", "bandai_test_wave", "bandai_demo_hands"])
