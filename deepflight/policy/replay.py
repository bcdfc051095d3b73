"""Replay memory that stores each camera frame once and rebuilds 4-frame stacks at sample time.

Storing observations as stacks would hold every frame four times (plus once more as the
next observation). Instead, like Dopamine's replay memory, each *lane* (one per
environment, so that consecutive slots are consecutive steps of one episode) is a ring
of single frames. Slot ``j`` holds the newest frame of one observation plus, when a step
followed it, that step's action, reward and crash flag; ``age[j]`` is the frame's index
within its episode (0 for the first frame).

* The stack of slot ``j`` is frames ``j - min(3 - k, age[j])`` for ``k = 0..3``: indices are
  clamped to the episode's first frame, so no stack ever mixes two episodes, and the first
  observation of an episode repeats its first frame, exactly as the environment does.
* The slot written last in an episode (its final observation) has no step after it
  (``has_next`` False): it is a valid *next* observation, never a sampled one.
* A slot is sampleable when it has a step after it and the older frames of its stack have
  not been overwritten by the ring (the ``min(3, age)`` slots before it are still there).
* n-step returns walk forward through ``has_next`` until n steps, a crash, or the end of
  the episode; a crash ends bootstrapping, a time-limit end does not.

Memory: one 84x84 frame plus 10 bytes of bookkeeping per transition, 1.0014x the raw frames
(1e6 transitions: 7.07 GB).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from deepflight.common.observation import FRAME_SIZE, STACK


class ReplayBatch(NamedTuple):
    """One sampled batch, a numpy array per field, ``batch`` rows each (Dopamine's
    ``ReplayElement``: what a sample holds has names, not positions)."""

    obs: np.ndarray  # uint8 (B, stack, H, W): the sampled observations
    action: np.ndarray  # int64 (B,): the action taken there
    ret: np.ndarray  # float32 (B,): the n-step discounted return after it
    next_obs: np.ndarray  # uint8 (B, stack, H, W): where the n steps led (bootstrap state)
    done: np.ndarray  # bool (B,): a crash within the n steps (no bootstrap)
    discount: np.ndarray  # float32 (B,): gamma ** steps taken, 0 after a crash
    demo: np.ndarray  # bool (B,): the step was the planner's demonstration
    label: np.ndarray  # int64 (B,): the planner's action at that state, -1 where none


class ReplayMemory:
    def __init__(self, capacity: int, lanes: int = 1, frame_shape=(FRAME_SIZE, FRAME_SIZE), stack: int = STACK,
                 n_step: int = 1, gamma: float = 0.99):
        if capacity < lanes * (stack + n_step + 1):
            raise ValueError(f"capacity={capacity} is too small for {lanes} lane(s)")
        if not 1 <= n_step <= 100:
            raise ValueError(f"n_step={n_step} must be in 1..100")
        self.lanes, self.stack, self.n_step, self.gamma = lanes, stack, n_step, gamma
        self.lane_capacity = capacity // lanes
        shape = (lanes, self.lane_capacity)
        self.frames = np.zeros(shape + tuple(frame_shape), np.uint8)
        self.action = np.zeros(shape, np.uint8)
        self.reward = np.zeros(shape, np.float32)
        self.terminal = np.zeros(shape, bool)
        self.has_next = np.zeros(shape, bool)
        self.demo = np.zeros(shape, bool)  # the action was a demonstrator's (train.py, expert_fraction)
        self.label = np.full(shape, -1, np.int8)  # the planner's action at this state, -1: none (expert_label_weight)
        self.age = np.zeros(shape, np.uint16)
        self.head = np.zeros(lanes, np.int64)  # next slot to write
        self.size = np.zeros(lanes, np.int64)  # slots holding data

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.frames, self.action, self.reward, self.terminal, self.has_next,
                                      self.demo, self.label, self.age))

    def __len__(self) -> int:
        return int(self.size.sum())

    # -- writing ------------------------------------------------------------------------
    def _write_frame(self, lane: int, frame: np.ndarray, age: int) -> None:
        h = self.head[lane]
        self.frames[lane, h] = frame
        self.age[lane, h] = min(age, np.iinfo(np.uint16).max)
        self.has_next[lane, h] = False
        self.terminal[lane, h] = False
        self.demo[lane, h] = False
        self.label[lane, h] = -1
        self.head[lane] = (h + 1) % self.lane_capacity
        self.size[lane] = min(self.size[lane] + 1, self.lane_capacity)

    def start_episode(self, lane: int, first_frame: np.ndarray) -> None:
        """Store an episode's first frame (the newest frame of its first observation)."""
        self._write_frame(lane, first_frame, 0)

    def add(self, lane: int, action: int, reward: float, terminal: bool, next_frame: np.ndarray,
            demo: bool = False, label: int = -1) -> None:
        """Store one step from the lane's newest frame: its action, reward, crash flag and the frame
        after; ``demo`` marks an action a demonstrator chose, ``label`` is the action a planner
        would have chosen there (-1: none)."""
        if self.size[lane] == 0:
            raise RuntimeError("start_episode() must come before add()")
        last = (self.head[lane] - 1) % self.lane_capacity
        self.action[lane, last] = action
        self.reward[lane, last] = reward
        self.terminal[lane, last] = terminal
        self.demo[lane, last] = demo
        self.label[lane, last] = label
        age = int(self.age[lane, last]) + 1
        self._write_frame(lane, next_frame, age)
        self.has_next[lane, last] = True

    # -- sampling -----------------------------------------------------------------------
    def valid(self, lane: np.ndarray, slot: np.ndarray) -> np.ndarray:
        """Whether (lane, slot) pairs can be sampled as transitions."""
        cap = self.lane_capacity
        ok = self.has_next[lane, slot] & (slot < self.size[lane])
        back = np.minimum(self.age[lane, slot].astype(np.int64), self.stack - 1)
        full = self.size[lane] == cap
        # In a full ring the oldest slot is head; the stack's older frames must not precede it.
        dist_from_oldest = (slot - self.head[lane]) % cap
        return ok & (~full | (dist_from_oldest >= back))

    def _stacks(self, lane: np.ndarray, slot: np.ndarray) -> np.ndarray:
        cap = self.lane_capacity
        age = self.age[lane, slot].astype(np.int64)
        back = np.minimum(self.stack - 1 - np.arange(self.stack)[None, :], age[:, None])
        idx = (slot[:, None] - back) % cap
        return self.frames[lane[:, None], idx]

    def sample(self, batch: int, rng: np.random.Generator):
        """A :class:`ReplayBatch` of ``batch`` valid transitions, lanes weighted by their size."""
        if len(self) == 0:
            raise RuntimeError("replay memory is empty")
        lanes, slots = [], []
        weights = self.size / self.size.sum()
        need = batch
        for _ in range(100):
            lane = rng.choice(self.lanes, size=2 * need, p=weights)
            slot = (rng.random(2 * need) * self.size[lane]).astype(np.int64)
            ok = self.valid(lane, slot)
            lanes.append(lane[ok][:need])
            slots.append(slot[ok][:need])
            need -= int(min(ok.sum(), need))
            if need == 0:
                break
        else:
            raise RuntimeError("replay memory holds too few valid transitions to sample from")
        lane, slot = np.concatenate(lanes), np.concatenate(slots)
        return self._gather(lane, slot)

    def _gather(self, lane: np.ndarray, slot: np.ndarray):
        cap = self.lane_capacity
        ret = np.zeros(len(slot), np.float32)
        done = np.zeros(len(slot), bool)
        steps = np.zeros(len(slot), np.int64)
        k = slot.copy()
        active = np.ones(len(slot), bool)
        for i in range(self.n_step):
            ret += np.where(active, (self.gamma ** i) * self.reward[lane, k], 0.0).astype(np.float32)
            done |= active & self.terminal[lane, k]
            steps += active
            nxt = (k + 1) % cap
            active = active & ~self.terminal[lane, k] & self.has_next[lane, nxt] & (i + 1 < self.n_step)
            k = np.where(active, nxt, k)
        boot = (slot + steps) % cap
        discount = np.where(done, 0.0, self.gamma ** steps).astype(np.float32)
        return ReplayBatch(obs=self._stacks(lane, slot), action=self.action[lane, slot].astype(np.int64), ret=ret,
                           next_obs=self._stacks(lane, boot), done=done, discount=discount,
                           demo=self.demo[lane, slot], label=self.label[lane, slot].astype(np.int64))

    # -- persistence --------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("frames", "action", "reward", "terminal", "has_next", "demo",
                                             "label", "age", "head", "size")}

    def load_state_dict(self, state: dict) -> None:
        if "demo" not in state:  # saved before demonstrations existed: none are
            self.demo[...] = False
        if "label" not in state:  # saved before planner labels existed: none has one
            self.label[...] = -1
        for k, v in state.items():
            cur = getattr(self, k)
            if cur.shape != v.shape or cur.dtype != v.dtype:
                raise ValueError(f"replay state {k!r} has shape {v.shape} {v.dtype}, expected {cur.shape} {cur.dtype}")
            cur[...] = v
