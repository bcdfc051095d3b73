"""Episodes flown side by side with one batched forward pass per step
(``evaluate(..., envs_per_worker=K)``, ``deepflight eval --envs-per-worker``): the same
EpisodeResults as one episode at a time, and the same actions as batch 1."""
import functools
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from deepflight.policy.baselines import make_policy
from deepflight.policy.evaluate import evaluate
from deepflight.policy.model_policy import BATCH_MARGIN, QPolicy
from deepflight.sim.config import EnvConfig, GoalConfig
from deepflight.sim.env import ForestEnv

MODEL = str(Path(__file__).resolve().parents[2] / "models" / "dqn.ts")
SEED = 1_000_000


@pytest.fixture(scope="module")
def flown_observations():
    """Observations of the shipped model's own flights: 300 steps of two forests."""
    env, policy = ForestEnv(), QPolicy(MODEL)
    obs = []
    try:
        for seed in (SEED, SEED + 1):
            o, _ = env.reset(seed=seed)
            for _ in range(150):
                obs.append(o)
                o, _, terminated, truncated, _ = env.step(policy.act(o))
                if terminated or truncated:
                    break
    finally:
        env.close()
    return obs


def test_a_batched_pass_moves_q_values_far_less_than_the_margin_and_picks_batch_ones_actions(flown_observations):
    policy = QPolicy(MODEL)
    single = np.stack([policy.q_values(o) for o in flown_observations])
    for n in (2, 5, 8):
        batched = np.concatenate([policy._batch_q(flown_observations[i:i + n])
                                  for i in range(0, len(flown_observations), n)])
        # the margin's premise: what batching moves is a small part of it (measured: about 0.02)
        assert np.abs(batched - single).max() < 0.1 * BATCH_MARGIN * np.abs(single).max()
        actions = sum((policy.act_batch(flown_observations[i:i + n], [{}] * n)
                       for i in range(0, len(flown_observations), n)), [])
        assert actions == [int(np.argmax(q)) for q in single]


def test_a_near_tie_is_decided_again_alone():
    calls = []

    def alone(i):
        calls.append(i)
        return 7

    scores = np.array([[1.0, 3.0, 2.0], [5.0, 5.0 * (1 + BATCH_MARGIN / 2), 0.0], [2.0, 1.0, 0.0]])
    assert QPolicy._decide(scores, alone) == [1, 7, 0]
    assert calls == [1]
    assert QPolicy._decide(scores[:1], alone) == [7]  # a batch of one is batch 1


def _results(config, k, workers=1, policy=MODEL, weight=None, episodes=4):
    return [asdict(r) for r in evaluate(functools.partial(make_policy, policy, weight), episodes, SEED, config,
                                        workers=workers, progress=False, keep_paths=2, envs_per_worker=k)]


@pytest.mark.slow
def test_side_by_side_episodes_end_as_one_at_a_time_to_the_bit():
    config = EnvConfig()
    one = _results(config, 1)
    assert len({r["seed"] for r in one}) == 4 and one[0]["path"]
    assert _results(config, 3) == one  # three envs for four forests: one starts when another ends
    assert _results(config, 2, workers=2) == one


def test_side_by_side_missions_and_a_policy_that_does_not_batch():
    config = EnvConfig(goal=GoalConfig(distance_m=15.0))
    assert _results(config, 3, weight=2.0) == _results(config, 1, weight=2.0)
    assert _results(config, 3, policy="straight-to-goal") == _results(config, 1, policy="straight-to-goal")

