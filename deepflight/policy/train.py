"""DQN training (paper III-D, SPEC §2): readable top to bottom, CleanRL-style, but importable.

Every hyperparameter lives in :class:`TrainConfig`; three presets:

* ``paper`` — SPEC §2 as written: batch 32, target update every 10 000 steps, a gradient
  step every 4 environment steps, Huber loss, Adam 1e-4, replay 1e6, ε 1.0 → 0.1 over 1e6
  steps, 50 000 random steps first, 1.4 M steps.
* ``fast`` — our preset for few environment steps. Each choice and why:
  Double DQN (the online net picks the bootstrap action: removes the max-operator's
  over-estimation that makes early DQN values drift); 3-step returns (a crash's −10
  reaches the states three steps before it in one update, where the dangerous decision
  was made); ε 1.0 → 0.05 over 100 k steps (the task needs little exploration once the
  camera shows what is ahead); 10 000 random steps and a 200 k replay; target update every
  2 000 steps; Adam 2.5e-4; 500 k steps; held-out validation of 20 episodes every 25 k
  steps (5 episodes picked ``best.pt`` by noise). On one CPU core its avoidance rate
  levelled off near 80 % after about 70 k steps.
* ``finetune`` — the second stage, from a ``fast`` network (``init_from``: weights only;
  optimiser, replay and schedule start afresh, and the 5 000-step warm-up flies the loaded
  network ε-greedily; ε 0.1 → 0.02). Two additions, for learning only (logged returns,
  validation and evaluation keep the paper's reward):

  - *demonstrations*: half the episodes at first, falling to none at 150 k steps, are
    flown ε-greedily by the privileged planner (:mod:`deepflight.sim.expert`, 99 %
    avoidance), and DQfD's large-margin loss (margin 0.8, weight 1) makes the network
    rank the demonstrated action first — the TD loss alone learns from those transitions
    as slowly as from its own;
  - a *progress bonus* of +1 per 0.1 m gained away from the episode's start. In the
    calibrated forest 73 % of the area lies within 2 m of a cylinder, so under the paper's
    reward a flight averages about −0.6 per step and its discounted future (about −50) is
    worse than the −10 of crashing now; and a policy circling in the cleared start area
    never crashes at all. The bonus makes flying on through the forest worth more than
    either. (``alive_bonus``, a flat +1 per step, fixes the first and not the second; 50 k
    steps of it did not move the avoidance rate.)

  Off in every preset, each a :class:`TrainConfig` field with its one-line doc: planner
  labels (``expert_label_weight``), Polyak averaging (``ema_decay``), a turn-change penalty
  (``turn_change_penalty``), advantage learning (``advantage_learning``), truncated training
  episodes (``episode_steps``) and randomized looks (``looks``, ``plain_share``). What each
  bought in the shipped model's stages, with the measurements: ``docs/training_history.md``.

Environments: ``envs`` forests are flown side by side, one replay *lane* each (see
:mod:`deepflight.policy.replay`), in this process or in worker processes
(:mod:`deepflight.policy.envpool`, same results); their observations go through the
network as one batch. Episode ``m`` of lane ``l`` flies training forest ``seed + l + envs * m`` (all
below :data:`deepflight.common.seeds.EVAL_SEED_BASE`), so the run is reproducible and an
interrupted one resumes exactly: a checkpoint records each lane's episode seed and actions
so far, and ``--resume`` re-flies them (the simulator is deterministic) before going on.
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np
import torch
import torch.nn.functional as F

from deepflight.common.looks import TRAINING_LOOKS
from deepflight.common.modelfile import CHECKPOINT_RECORD_KEY, model_record
from deepflight.common.seeds import TRAIN_SEED_LIMIT, VALIDATION_SEED_BASE
from deepflight.policy.checkpoint import load_checkpoint, save_checkpoint
from deepflight.common.sensors import SENSORS, frame_shape
from deepflight.policy.network import QNetwork, make_qnetwork
from deepflight.policy.replay import ReplayMemory
from deepflight.sim.config import EnvConfig, forest_config
from deepflight.sim.metrics import avoidance_rate



@dataclass(frozen=True)
class TrainConfig:
    preset: str = "paper"
    total_steps: int = 1_400_000  # environment steps, all lanes together
    batch_size: int = 32
    learning_rate: float = 1e-4  # Adam
    gamma: float = 0.99
    buffer_size: int = 1_000_000  # transitions
    learning_starts: int = 50_000  # uniform-random steps before learning
    train_freq: int = 4  # environment steps per gradient step
    target_update: int = 10_000  # environment steps between target-network copies
    eps_start: float = 1.0
    eps_end: float = 0.1
    eps_decay_steps: int = 1_000_000
    double_dqn: bool = False
    n_step: int = 1
    envs: int = 1
    seed: int = 0
    max_grad_norm: float = 10.0
    checkpoint_every: int = 25_000  # environment steps
    eval_every: int = 25_000
    eval_episodes: int = 10
    log_every: int = 1_000
    device: str = "cpu"
    # The named forests (SPEC §1) the lanes fly, comma-separated: lane l flies the
    # (l mod k)-th. Validation flies each of them and scores their mean.
    forests: str = "paper"
    # How the lanes' worlds look (SPEC §1, deepflight.sim.looks): plain or randomized (drawn per
    # episode from its seed); unseen is held out for evaluation. Validation flies the same looks.
    looks: str = "plain"
    plain_share: float = 0.0  # randomized looks: this share of episodes flies plain (drawn per seed)
    # What the lanes' policy reads (SPEC §1 "sensor"): rgb, depth or laser; the network is the
    # sensor's (deepflight.policy.network.make_qnetwork).
    sensor: str = "rgb"
    # Added to the reward of every transition that is not a crash, for learning only (the
    # logged returns and the evaluation stay the paper's reward). See the module docstring.
    alive_bonus: float = 0.0
    progress_bonus: float = 0.0  # per step, times the metres gained away from the start / step length
    # Subtracted from every transition that is not a crash, times the change of the yaw-rate
    # command from the step before over its whole range (0.8 to -0.8 rad/s: the full penalty;
    # an episode's first command is compared with straight flight). See the module docstring.
    turn_change_penalty: float = 0.0
    # Advantage learning (0: off; Bellemare et al. 2016): every TD target is lowered by this
    # times the target network's gap between the best action and the one taken, which leaves
    # the greedy action's value alone and widens each gap to the others by up to 1 / (1 - a).
    advantage_learning: float = 0.0
    # Demonstrations: this share of episodes (falling linearly to 0 at expert_until; 0 there:
    # never falls) is flown by the privileged planner, ε-greedily; its actions get DQfD's
    # large-margin loss, weighted expert_weight, on top of the TD loss.
    expert_fraction: float = 0.0
    expert_until: int = 0
    expert_margin: float = 0.8
    expert_weight: float = 1.0
    expert_seen_frames: int = 0  # 0: the planner reads the whole map; k: only what the camera saw in k frames
    # Planner labels (DAgger's relabelling, in DQfD's loss): every state the lanes fly, whoever
    # chose the action, is stored with the planner's action there, and the large-margin loss
    # with this weight makes the network rank that action first, on top of the TD loss.
    expert_label_weight: float = 0.0
    # Polyak averaging of the weights (0: off): after every gradient step the averaged network
    # moves this close to where it was, ema <- d * ema + (1 - d) * online, so it averages the
    # last ~1 / (1 - d) updates. Validation, snapshots and the run's network (a checkpoint's
    # "model") are then the averaged one; the online network still acts and learns.
    ema_decay: float = 0.0
    # Training episodes end after this many steps (truncated, not a crash: their last step still
    # bootstraps; 0: the env's 1000). Flights begin where crashes cluster: the first obstacle
    # of an episode, met with a cylinder 3-4 m ahead and no history in the frame stack, is hit
    # more often than the later ones (6-16 % against 3-7 % for the stage-3 networks), and
    # shorter episodes begin more often.
    # Validation always flies whole episodes.
    episode_steps: int = 0
    # Start from this checkpoint's network instead of random weights; the warm-up then flies
    # the ε-greedy policy instead of uniform random actions.
    init_from: str = ""

    def __post_init__(self):
        checks = {
            "total_steps": self.total_steps >= 1, "batch_size": self.batch_size >= 1,
            "learning_rate": 0 < self.learning_rate < 1, "gamma": 0 < self.gamma <= 1,
            "buffer_size": self.buffer_size >= 100, "learning_starts": self.learning_starts >= 0,
            "train_freq": self.train_freq >= 1, "target_update": self.target_update >= 1,
            "eps_end": 0 <= self.eps_end <= self.eps_start <= 1, "eps_decay_steps": self.eps_decay_steps >= 1,
            "n_step": 1 <= self.n_step <= 20, "envs": 1 <= self.envs <= 64,
            "seed": 0 <= self.seed < TRAIN_SEED_LIMIT, "checkpoint_every": self.checkpoint_every >= 1,
            "eval_every": self.eval_every >= 1, "eval_episodes": self.eval_episodes >= 0,
            "device": self.device in ("cpu", "cuda") or self.device.startswith("cuda:"),
            "alive_bonus": 0 <= self.alive_bonus <= 10, "progress_bonus": 0 <= self.progress_bonus <= 10,
            "turn_change_penalty": 0 <= self.turn_change_penalty <= 10,
            "advantage_learning": 0 <= self.advantage_learning < 1,
            "expert_fraction": 0 <= self.expert_fraction <= 1, "expert_until": self.expert_until >= 0,
            "expert_margin": self.expert_margin >= 0, "expert_weight": self.expert_weight >= 0,
            "expert_seen_frames": 0 <= self.expert_seen_frames <= 100,
            "expert_label_weight": 0 <= self.expert_label_weight <= 100,
            "ema_decay": 0 <= self.ema_decay < 1, "episode_steps": self.episode_steps >= 0,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"TrainConfig: {bad[0]}={getattr(self, bad[0])!r} is out of range")
        for name in self.forest_names:
            forest_config(name)  # ValueError naming the choices
        if self.looks not in TRAINING_LOOKS:
            raise ValueError(f"TrainConfig: looks={self.looks!r}: training flies {' or '.join(TRAINING_LOOKS)}"
                             " (unseen looks are held out for evaluation)")
        if not 0 <= self.plain_share <= 1 or (self.plain_share and self.looks != "randomized"):
            raise ValueError(f"TrainConfig: plain_share={self.plain_share!r} is out of range: in [0, 1], "
                             "with randomized looks only")
        if self.sensor not in SENSORS:
            raise ValueError(f"TrainConfig: sensor={self.sensor!r}: one of {', '.join(SENSORS)}")

    @property
    def forest_names(self) -> list:
        return [n.strip() for n in self.forests.split(",")]


PRESETS = {
    "paper": TrainConfig(),
    "fast": TrainConfig(preset="fast", total_steps=500_000, learning_rate=2.5e-4, buffer_size=200_000,
                        learning_starts=10_000, target_update=2_000, eps_end=0.05, eps_decay_steps=100_000,
                        double_dqn=True, n_step=3, envs=2, eval_every=25_000, eval_episodes=20),
}
PRESETS["finetune"] = replace(
    PRESETS["fast"], preset="finetune", total_steps=250_000, learning_starts=5_000, eps_start=0.1, eps_end=0.02,
    progress_bonus=1.0, expert_fraction=0.5, expert_until=150_000)


def preset(name: str, **overrides) -> TrainConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}: known presets are {', '.join(PRESETS)}")
    return replace(PRESETS[name], **{k: v for k, v in overrides.items() if v is not None})


def parse_overrides(items: list) -> dict:
    """``["eps_start=0.1", "double_dqn=false"]`` -> typed TrainConfig overrides (ValueError if bad)."""
    types = {f.name: type(f.default) for f in fields(TrainConfig)}
    fixed = {"preset": "--preset", "device": "--device", "init_from": "--init-from", "forests": "--forest",
             "looks": "--looks", "sensor": "--sensor"}
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not text.strip():
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        if key in fixed:
            raise ValueError(f"--set {key}: use {fixed[key]}")
        if key not in types:
            raise ValueError(f"--set {key}: not a training setting; known: {', '.join(k for k in types if k not in fixed)}")
        kind = types[key]
        try:
            if kind is bool:
                low = text.strip().lower()
                if low not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(text)
                out[key] = low in ("true", "1", "yes")
            elif kind is int:  # also 1e5 or 500_000
                value = float(text)
                if not value.is_integer():
                    raise ValueError(text)
                out[key] = int(value)
            else:
                out[key] = kind(text)
        except ValueError:
            raise ValueError(f"--set {key}={text}: not a valid {kind.__name__}") from None
    return out


def epsilon(cfg: TrainConfig, step: int) -> float:
    frac = min(1.0, step / cfg.eps_decay_steps)
    return cfg.eps_start + frac * (cfg.eps_end - cfg.eps_start)


def expert_share(cfg: TrainConfig, step: int) -> float:
    """The chance that an episode starting at ``step`` is a demonstration."""
    if cfg.expert_until == 0:
        return cfg.expert_fraction
    return cfg.expert_fraction * max(0.0, 1.0 - step / cfg.expert_until)


@dataclass
class Lane:
    """One environment: the forest it flies and the actions so far (enough to re-fly it)."""

    episode: int = 0
    seed: int = 0
    actions: list = field(default_factory=list)
    ret: float = 0.0
    expert: bool = False  # this episode is a demonstration
    displacement_m: float = 0.0  # from the episode's start, after the last step


class Trainer:
    def __init__(self, cfg: TrainConfig, out_dir: str, env_config: EnvConfig | None = None, progress: bool = True,
                 env_workers: int = 0, env_pool=None):
        """``env_pool``: a function of the lanes' EnvConfigs that returns their pool (``train --ray``:
        :class:`deepflight.scale.envpool.RayPool`); None: :func:`~deepflight.policy.envpool.make_pool`
        with ``env_workers``."""
        from deepflight.policy.envpool import make_pool

        if cfg.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"--device {cfg.device}: CUDA is not available on this machine")
        self.cfg, self.out_dir, self.progress = cfg, out_dir, progress
        self.env_config = replace(env_config or EnvConfig(), sensor=cfg.sensor)
        self.device = torch.device(cfg.device)
        torch.manual_seed(cfg.seed)
        self.q = self._new_network().to(self.device)
        self.target = self._new_network().to(self.device)
        if cfg.init_from:
            from deepflight.policy.checkpoint import load_qnetwork

            self.q.load_state_dict(load_qnetwork(cfg.init_from).state_dict())
        self.target.load_state_dict(self.q.state_dict())
        self.ema = None  # the Polyak-averaged network, with ema_decay
        if cfg.ema_decay:
            self.ema = self._new_network().to(self.device)
            self.ema.load_state_dict(self.q.state_dict())
        # channels-last convolutions: a batch-32 Double-DQN update takes 38 ms instead of 50 ms
        # on one CPU thread (measured on the 2-core machine).
        self._fmt = torch.channels_last if cfg.sensor != "laser" else torch.contiguous_format  # 1-D: no such layout
        self.q = self.q.to(memory_format=self._fmt)
        self.target = self.target.to(memory_format=self._fmt)
        self.opt = torch.optim.Adam(self.q.parameters(), lr=cfg.learning_rate)
        self.memory = ReplayMemory(cfg.buffer_size, cfg.envs, frame_shape=frame_shape(cfg.sensor), n_step=cfg.n_step,
                                   gamma=cfg.gamma)
        self.rng = np.random.default_rng(cfg.seed)
        # One EnvConfig per training forest; lane l flies forest l mod k.
        self.forest_configs = [replace(self.env_config, forest=forest_config(n), looks=cfg.looks,
                                       plain_share=cfg.plain_share) for n in cfg.forest_names]
        lane_configs = [self.forest_configs[i % len(self.forest_configs)] for i in range(cfg.envs)]
        if cfg.episode_steps:
            lane_configs = [replace(c, max_steps=cfg.episode_steps) for c in lane_configs]
        self.pool = env_pool(lane_configs) if env_pool is not None else make_pool(lane_configs, env_workers)
        self.stop_requested = False  # set by request_stop(); train() then ends at a round's end
        self.lanes = [Lane() for _ in range(cfg.envs)]
        self.obs = [None] * cfg.envs
        self.step = 0  # environment steps, all lanes
        self.updates = 0
        self.episodes = 0
        self.demonstrations = 0  # episodes the planner flew (not in ``recent``)
        self._step_m = self.env_config.forward_speed_m_s / self.env_config.policy_hz
        self.recent: list = []  # (return, length, crashed, encountered) of recent episodes
        self.last_loss = float("nan")
        self.best_validation = -math.inf
        os.makedirs(out_dir, exist_ok=True)
        self._writer = None

    # -- environment lanes ----------------------------------------------------------------
    def _lane_seed(self, lane: int, episode: int) -> int:
        return (self.cfg.seed + lane + self.cfg.envs * episode) % TRAIN_SEED_LIMIT

    def _begin_episode(self, i: int) -> None:
        lane = self.lanes[i]
        lane.seed = self._lane_seed(i, lane.episode)
        lane.actions, lane.ret, lane.displacement_m = [], 0.0, 0.0
        lane.expert = bool(self.cfg.expert_fraction) and self.rng.random() < expert_share(self.cfg, self.step)
        obs = self.pool.reset(i, lane.seed)
        self.obs[i] = obs
        self.memory.start_episode(i, obs[-1])

    def _refly(self, i: int) -> None:
        """Bring lane i's env back to where the checkpoint left it, by re-flying its actions."""
        lane = self.lanes[i]
        self.obs[i] = self.pool.refly(i, lane.seed, lane.actions)

    def _act(self) -> tuple:
        """(action per lane, whether each is a demonstration, the planner's label per lane or -1)
        for this round."""
        warm_up = self.step < self.cfg.learning_starts and not self.cfg.init_from
        eps = 1.0 if warm_up else epsilon(self.cfg, self.step)
        explore = self.rng.random(self.cfg.envs) < eps
        actions = self.rng.integers(self.env_config.n_actions, size=self.cfg.envs)
        demo = np.array([lane.expert for lane in self.lanes]) & ~explore
        learner = ~explore & ~demo
        if learner.any():
            with torch.no_grad():
                x = self._frames(np.stack(self.obs))
                actions = np.where(learner, self.q(x).argmax(1).cpu().numpy(), actions)
        labels = np.full(self.cfg.envs, -1, np.int64)
        if self.cfg.expert_label_weight:
            labels[:] = self.pool.expert_actions(list(range(self.cfg.envs)), self.cfg.expert_seen_frames)
            actions[demo] = labels[demo]
        elif demo.any():
            actions[demo] = self.pool.expert_actions(np.flatnonzero(demo).tolist(), self.cfg.expert_seen_frames)
        return actions.tolist(), demo.tolist(), labels.tolist()

    # -- learning -------------------------------------------------------------------------
    def _frames(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device).contiguous(memory_format=self._fmt)

    def _update(self) -> float:
        b = self.memory.sample(self.cfg.batch_size, self.rng)
        demo, label = b.demo, b.label
        dev = self.device
        obs, nxt = self._frames(b.obs), self._frames(b.next_obs)
        act = torch.as_tensor(b.action, device=dev)
        ret, disc = torch.as_tensor(b.ret, device=dev), torch.as_tensor(b.discount, device=dev)
        y = self._td_targets(obs, act, ret, nxt, disc)
        q_all = self.q(obs)
        q = q_all.gather(1, act[:, None]).squeeze(1)
        loss = F.smooth_l1_loss(q, y)  # Huber
        if self.cfg.expert_weight and demo.any():
            loss = loss + self.cfg.expert_weight * (self._shortfall(q_all, act) * torch.as_tensor(demo, device=dev)).mean()
        labelled = label >= 0
        if self.cfg.expert_label_weight and labelled.any():
            target = torch.as_tensor(np.where(labelled, label, 0), device=dev)
            loss = loss + self.cfg.expert_label_weight * (
                self._shortfall(q_all, target) * torch.as_tensor(labelled, device=dev)).mean()
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.q.parameters(), self.cfg.max_grad_norm)
        self.opt.step()
        if self.ema is not None:
            with torch.no_grad():
                for avg, new in zip(self.ema.parameters(), self.q.parameters()):
                    avg.lerp_(new, 1.0 - self.cfg.ema_decay)
        self.updates += 1
        return loss.item()

    @torch.no_grad()
    def _td_targets(self, obs, act, ret, nxt, disc) -> torch.Tensor:
        """The TD targets of a sampled batch: the n-step return plus the discounted bootstrap,
        less ``advantage_learning`` times the target network's gap between the best action at
        the first state and the one taken (zero for the greedy action)."""
        if self.cfg.double_dqn:
            best = self.q(nxt).argmax(1, keepdim=True)
            boot = self.target(nxt).gather(1, best).squeeze(1)
        else:
            boot = self.target(nxt).max(1).values
        y = ret + disc * boot
        if self.cfg.advantage_learning:
            q_here = self.target(obs)
            y = y - self.cfg.advantage_learning * (q_here.max(1).values - q_here.gather(1, act[:, None]).squeeze(1))
        return y

    def _new_network(self):
        return make_qnetwork(self.env_config.sensor, self.env_config.n_actions, self.env_config.stack)

    @property
    def network(self) -> QNetwork:
        """The run's network: the averaged one with ``ema_decay``, else the online one."""
        return self.q if self.ema is None else self.ema

    def _shortfall(self, q_all: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """DQfD's large-margin loss per sample: how far ``action`` falls short of beating every
        other action by the margin."""
        margin = torch.full_like(q_all, self.cfg.expert_margin).scatter_(1, action[:, None], 0.0)
        return (q_all + margin).max(1).values - q_all.gather(1, action[:, None]).squeeze(1)

    def _bonus(self, lane: Lane, info: dict) -> float:
        """The learning-only reward added to a step that did not crash."""
        gained = (info["displacement_m"] - lane.displacement_m) / self._step_m
        n = self.env_config.n_actions
        before = lane.actions[-2] if len(lane.actions) > 1 else n // 2  # episodes start flying straight
        change = abs(lane.actions[-1] - before) / (n - 1)  # yaw rates are linear in the action index
        return self.cfg.alive_bonus + self.cfg.progress_bonus * gained - self.cfg.turn_change_penalty * change

    # -- the loop -------------------------------------------------------------------------
    def request_stop(self) -> None:
        """Ask a running :meth:`train` to stop and save at the end of the round in flight (safe
        from a signal handler): the run resumes exactly as if it had never stopped."""
        self.stop_requested = True

    def train(self, until: int | None = None) -> None:
        """Run until ``until`` (default: ``total_steps``) environment steps, or until
        :meth:`request_stop`; either way the run is saved."""
        cfg = self.cfg
        until = cfg.total_steps if until is None else min(until, cfg.total_steps)
        for i in range(cfg.envs):
            if self.obs[i] is None:
                if self.lanes[i].actions:
                    self._refly(i)
                else:
                    self._begin_episode(i)
        bar = self._bar(until)
        t0, s0 = time.time(), self.step
        try:
            while self.step < until:
                before = self.step
                actions, demo, labels = self._act()
                for i, (a, (obs, r, term, trunc, info)) in enumerate(zip(actions, self.pool.step(actions))):
                    lane = self.lanes[i]
                    lane.actions.append(a)
                    lane.ret += r
                    self.memory.add(i, a, r if term else r + self._bonus(lane, info), term, obs[-1], demo[i],
                                    labels[i])
                    lane.displacement_m = info["displacement_m"]
                    self.obs[i] = obs
                    self.step += 1
                    if term or trunc:
                        if lane.expert:
                            self.demonstrations += 1
                        else:
                            self.recent = (self.recent + [(lane.ret, len(lane.actions), bool(info["crashed"]),
                                                           int(info["obstacles_encountered"]))])[-100:]
                        self.episodes += 1
                        lane.episode += 1
                        self._begin_episode(i)
                    if self.step >= cfg.learning_starts and self.step % cfg.train_freq == 0:
                        self.last_loss = self._update()
                    if self.step % cfg.target_update == 0:
                        self.target.load_state_dict(self.q.state_dict())
                # Logging, validation and checkpoints happen between rounds, never between
                # two lanes of one round, so a resumed run picks up at a round boundary.
                def crossed(every: int) -> bool:
                    return self.step // every > before // every
                if crossed(cfg.log_every):
                    self._log(time.time() - t0, self.step - s0)
                if cfg.eval_episodes and crossed(cfg.eval_every):
                    self.validate()
                if crossed(cfg.checkpoint_every):
                    self.save()
                if bar is not None:
                    bar.set_postfix(self._postfix(), refresh=False)
                    bar.update(self.step - before)
                if self.stop_requested:
                    break
        finally:
            if bar is not None:
                bar.close()
        self._log(time.time() - t0, self.step - s0)
        self.save()

    # -- evaluation, logging, checkpoints ---------------------------------------------------
    def validate(self) -> dict:
        """Greedy episodes on held-out forests (seeds from VALIDATION_SEED_BASE), in each
        training forest; the network is also kept as ``snapshots/step_N.pt``."""
        from deepflight.policy.evaluate import evaluate, summarize

        rows = []
        for env_config in self.forest_configs:
            res = evaluate(_GreedyFactory(self.network.state_dict(), env_config), self.cfg.eval_episodes,
                           VALIDATION_SEED_BASE, env_config, progress=False)
            s = summarize("dqn", res, VALIDATION_SEED_BASE, env_config)
            rows.append({"step": self.step, "kind": "validation", "forest": env_config.forest.name,
                         "return": s["mean_return"], "length": float(np.mean([r.steps for r in res])),
                         "avoidance": s["avoidance_rate"], "collision_free_50m": s["collision_free"]["50"],
                         "distance_m": s["mean_distance_m"]})
        w = self._tb()
        for row in rows:
            self._append_metrics(row)
            if w is not None:
                tag = "validation" if len(rows) == 1 else f"validation_{row['forest']}"
                for k in ("return", "length", "avoidance", "collision_free_50m", "distance_m"):
                    w.add_scalar(f"{tag}/{k}", row[k], self.step)
        snapshots = os.path.join(self.out_dir, "snapshots")
        os.makedirs(snapshots, exist_ok=True)
        self.save(os.path.join(snapshots, f"step_{self.step}.pt"))
        # Best by the paper's metrics, not by return: in a dense forest a longer flight
        # collects more near-obstacle penalties, so return falls as the policy improves.
        score = float(np.mean([r["avoidance"] + 1e-3 * r["distance_m"] for r in rows]))
        if score > self.best_validation:
            self.best_validation = score
            self.save(os.path.join(self.out_dir, "best.pt"))
        return rows[0] if len(rows) == 1 else {"step": self.step, "kind": "validation", "forests": rows}

    def _postfix(self) -> dict:
        if not self.recent:
            return {"eps": f"{epsilon(self.cfg, self.step):.2f}"}
        rets, lens, crashes, enc = zip(*self.recent)
        return {"ret": f"{np.mean(rets):.1f}", "len": f"{np.mean(lens):.0f}",
                "avoid": f"{100 * avoidance_rate(sum(crashes), sum(enc)):.0f}%",
                "eps": f"{epsilon(self.cfg, self.step):.2f}", "loss": f"{self.last_loss:.3f}"}

    def _log(self, elapsed: float, steps: int) -> None:
        row = {"step": self.step, "kind": "train", "epsilon": epsilon(self.cfg, self.step), "loss": self.last_loss,
               "updates": self.updates, "episodes": self.episodes, "demonstrations": self.demonstrations,
               "env_steps_per_s": steps / max(elapsed, 1e-9)}
        if self.recent:
            rets, lens, crashes, enc = zip(*self.recent[-20:])
            row.update({"return": float(np.mean(rets)), "length": float(np.mean(lens)),
                        "avoidance": avoidance_rate(sum(crashes), sum(enc))})
        self._append_metrics(row)
        w = self._tb()
        if w is not None:
            for k, v in row.items():
                if k not in ("step", "kind") and isinstance(v, (int, float)) and math.isfinite(v):
                    w.add_scalar(f"train/{k}", v, self.step)

    def _append_metrics(self, row: dict) -> None:
        path = os.path.join(self.out_dir, "metrics.jsonl")
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")

    def _tb(self):
        if self._writer is None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard not installed: metrics.jsonl still has everything
                self._writer = False
                return None
            self._writer = SummaryWriter(os.path.join(self.out_dir, "tb"), purge_step=self.step)
        return self._writer or None

    def _bar(self, until: int):
        if not self.progress:
            return None
        from deepflight.common.progress import progress

        return progress(until, f"train[{self.cfg.preset}]", "step", initial=self.step, smoothing=0.05)

    def state(self) -> dict:
        online = {} if self.ema is None else {"online": self.q.state_dict()}
        return {
            "model": self.network.state_dict(), **online, "target": self.target.state_dict(), "optimizer": self.opt.state_dict(),
            "n_actions": self.env_config.n_actions, "in_channels": self.env_config.stack,
            "sensor": self.env_config.sensor,
            CHECKPOINT_RECORD_KEY: self.model_record(),
            "config": asdict(self.cfg), "step": self.step, "updates": self.updates, "episodes": self.episodes,
            "demonstrations": self.demonstrations,
            "lanes": [asdict(lane) for lane in self.lanes], "recent": self.recent, "last_loss": self.last_loss,
            "best_validation": self.best_validation, "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
        }

    def model_record(self) -> dict:
        """What the network is trained for (the env's action table and observation), for export."""
        env = self.env_config
        return model_record([env.yaw_rate_of(a) for a in range(env.n_actions)], env.forward_speed_m_s, env.stack,
                            sensor=env.sensor)

    def save(self, path: str | None = None) -> None:
        path = path or os.path.join(self.out_dir, "checkpoint.pt")
        save_checkpoint(path, self.state())
        if path.endswith("checkpoint.pt"):
            tmp = os.path.join(self.out_dir, f"replay.tmp{os.getpid()}.npz")
            np.savez(tmp, **self.memory.state_dict())
            os.replace(tmp, os.path.join(self.out_dir, "replay.npz"))

    def load(self) -> None:
        path = os.path.join(self.out_dir, "checkpoint.pt")
        st = load_checkpoint(path, map_location=self.device)
        saved = TrainConfig(**st["config"])
        if replace(saved, total_steps=self.cfg.total_steps, device=self.cfg.device) != self.cfg:
            diff = [k for k in asdict(saved) if k not in ("total_steps", "device")
                    and getattr(saved, k) != getattr(self.cfg, k)]
            raise ValueError(f"--resume: the run in {self.out_dir} was started with other settings ({', '.join(diff)})")
        self.q.load_state_dict(st.get("online", st["model"]))
        if self.ema is not None:
            self.ema.load_state_dict(st["model"])
        self.target.load_state_dict(st["target"])
        self.opt.load_state_dict(st["optimizer"])
        self.step, self.updates, self.episodes = st["step"], st["updates"], st["episodes"]
        self.demonstrations = st.get("demonstrations", 0)
        self.lanes = [Lane(**d) for d in st["lanes"]]
        self.recent, self.last_loss = [tuple(r) for r in st["recent"]], st["last_loss"]
        self.best_validation = st["best_validation"]
        self.rng.bit_generator.state = st["rng"]
        torch.set_rng_state(st["torch_rng"])
        with np.load(os.path.join(self.out_dir, "replay.npz")) as z:
            self.memory.load_state_dict({k: z[k] for k in z.files})
        self.obs = [None] * self.cfg.envs

    def close(self) -> None:
        self.pool.close()
        if self._writer:
            self._writer.close()


class _GreedyFactory:
    """Picklable factory of greedy policies from a state dict (for evaluation workers)."""

    def __init__(self, state_dict, env_config: EnvConfig):
        self.state_dict = {k: v.detach().cpu().clone() for k, v in state_dict.items()}
        self.env_config = env_config

    def __call__(self):
        net = make_qnetwork(self.env_config.sensor, self.env_config.n_actions, self.env_config.stack)
        net.load_state_dict(self.state_dict)
        return GreedyPolicy(net.eval())


class GreedyPolicy:
    name = "dqn"

    def __init__(self, net: QNetwork):
        self.net = net

    def reset(self, seed=None) -> None:
        pass

    def act(self, obs: np.ndarray) -> int:
        with torch.no_grad():
            return int(self.net(torch.as_tensor(obs[None])).argmax(1).item())


def read_metrics(run_dir: str) -> list:
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f if line.strip()]
