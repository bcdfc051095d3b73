"""A policy that flies a trained Q-network from a file: checkpoint, TorchScript or ONNX.

The format is read from the content, not the name (:mod:`deepflight.common.modelfile`, which
the onboard runner shares). Every model is checked once on load as the runner checks it
(:func:`~deepflight.common.modelfile.check_model`): its record must hold this build's action
table and observation, and dummy ``uint8 (1, 4, 84, 84)`` forward passes must give finite
``float32 (1, 9)``; any failure is a ``ModelFileError`` naming the file. Inference runs on
one CPU thread, as onboard.

Batches. ``act_batch`` decides for several episodes flown side by side with one forward pass
(:func:`deepflight.policy.evaluate.run_episodes`) and returns exactly the actions ``act`` would,
one observation at a time. A batched pass does not give batch-1's Q-values to the bit
(oneDNN blocks the third convolution and the hidden layer by batch size), so an action is
taken from the batch only when its best score leads the next by more than
:data:`BATCH_MARGIN`; otherwise that observation is decided again alone, as ``act`` does.
"""
from __future__ import annotations

import os

import numpy as np

from deepflight.common import modelfile
from deepflight.common.goal import check_weight, goal_action, goal_scores
from deepflight.common.modelfile import INT8, ONNX, TORCHSCRIPT, TS, ModelFileError, record_sensor
from deepflight.common.sensors import DEFAULT_SENSOR, observation_shape
from deepflight.policy.baselines import goal_bearing

BY = "this evaluator"  # who flies, in the record check's messages
# How far a batched pass may move a Q-value, relative to the largest: models/dqn.ts's batched
# Q-values (batches of 2 to 16, 1600 observations of its own flights, torch 2.13 on x86) differ
# from batch-1's by at most 3.8e-5 at Q values of 51 to 97 (4e-7 of the largest: about 5
# float32 steps); dqn_int8.ts by 2.3e-5; ONNX Runtime's not at all. A lead under this many
# times the largest |score| is decided again at batch 1 (none of those 1600 had one).
BATCH_MARGIN = 2e-5


def detect_format(path: str) -> str:
    """One of ``modelfile.EVAL_FORMATS``, from the file's content (float32 and int8 TorchScript alike)."""
    kind = modelfile.file_format(path)
    return TORCHSCRIPT if kind in (TS, INT8) else kind


def model_sensor(record) -> str:
    """The sensor a record names (rgb: none, or a record written before sensors)."""
    return record_sensor(record) if isinstance(record, dict) else DEFAULT_SENSOR


def load_model(path: str, engine: str | None = None, sensor: str | None = None):
    """A function ``uint8 (N, 4, 84, 84) -> float32 (N, 9)`` (numpy; a laser's ``(N, 4, 1081)``)
    for the model in ``path``.

    ``engine`` is the quantized engine a TorchScript int8 model is loaded for (default: see
    :func:`deepflight.common.modelfile.quantized_engine`); float models ignore it. ``sensor``:
    the sensor the caller feeds it (a model of another is refused); None: the model's own.
    """
    kind = detect_format(path)
    record = modelfile.read_record(path, kind)
    sensor = model_sensor(record) if sensor is None else sensor
    try:
        if kind == ONNX:
            run = modelfile.load_onnx(path)
        elif kind == TORCHSCRIPT:
            run = modelfile.load_torchscript(path, engine)
        else:
            import torch

            from deepflight.policy.checkpoint import load_qnetwork

            torch.set_num_threads(1)
            run = modelfile.torch_runner(load_qnetwork(path))
    except ModelFileError:
        raise
    except Exception as e:
        raise ModelFileError(f"{path}: cannot load as {kind} ({modelfile.first_line(e)})") from None
    modelfile.check_model(path, run, record, BY, sensor)
    return run


class QPolicy:
    """Greedy policy over the Q-values of a model file: ``act(obs)`` is the argmax."""

    def __init__(self, path: str, engine: str | None = None):
        self.path = path
        self.name = os.path.basename(path)
        self.format = detect_format(path)
        self.sensor = model_sensor(modelfile.read_record(path))
        self._run = load_model(path, engine, self.sensor)

    def reset(self, seed: int | None = None) -> None:
        pass  # greedy and stateless: the env supplies the frame stack

    def act(self, obs: np.ndarray) -> int:
        return int(np.argmax(self.q_values(obs)))

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """The network's nine Q-values for one observation."""
        return self._run(self._checked(obs)[None])[0]

    def act_batch(self, observations: list, infos: list) -> list:
        """``act`` of each observation (infos: their env's, unused here), one forward pass for all."""
        return self._decide(self._batch_q(observations), lambda i: self.act(observations[i]))

    def _checked(self, obs) -> np.ndarray:
        obs = np.asarray(obs)
        shape = observation_shape(self.sensor)
        if obs.shape != shape or obs.dtype != np.uint8:
            raise ValueError(f"observation must be uint8 {shape} ({self.sensor}), got {obs.dtype} {obs.shape}")
        return obs

    def _batch_q(self, observations: list) -> np.ndarray:
        return self._run(np.stack([self._checked(o) for o in observations]))

    @staticmethod
    def _decide(scores: np.ndarray, alone) -> list:
        """The argmax of each row of ``scores``, or ``alone(i)`` where row i's lead is within BATCH_MARGIN."""
        if len(scores) == 1:
            return [alone(0)]  # a batch of one is batch 1: no margin needed
        top2 = np.sort(scores, axis=1)[:, -2:]
        sure = top2[:, 1] - top2[:, 0] > BATCH_MARGIN * np.abs(top2).max(axis=1)
        return [int(a) if ok else alone(i) for i, (a, ok) in enumerate(zip(scores.argmax(axis=1), sure))]


class GoalQPolicy(QPolicy):
    """The model flown to a goal (SPEC §1 goal task) by a fixed rule over its Q-values:
    ``argmax Q(a) + weight · |bearing| · (a turns toward the goal)``
    (:func:`deepflight.common.goal.goal_action`); ``weight`` in Q units per radian."""

    reads_goal = True

    def __init__(self, path: str, weight: float, engine: str | None = None):
        self.weight = check_weight(weight)
        super().__init__(path, engine)

    def act(self, obs: np.ndarray, info: dict) -> int:
        return goal_action(self.q_values(obs), goal_bearing(info, self.name), self.weight)

    def act_batch(self, observations: list, infos: list) -> list:
        scores = np.stack([goal_scores(q, goal_bearing(info, self.name), self.weight)
                           for q, info in zip(self._batch_q(observations), infos)])
        return self._decide(scores, lambda i: self.act(observations[i], infos[i]))
