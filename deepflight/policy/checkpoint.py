"""Training checkpoints: one file holding everything ``--resume`` needs.

A checkpoint is a ``torch.save`` dict with ``format == CHECKPOINT_FORMAT`` and at least
``model`` (the online network's state dict), ``n_actions`` and ``in_channels``; the trainer
adds the model record (``record``: the action table and observation it trained for,
:func:`deepflight.common.modelfile.model_record`, which export copies into every file it
writes), the target network, optimiser, schedule position, counters and RNG states. Writes are
atomic (temporary file, then rename), so a crash mid-save never leaves a broken checkpoint.
"""
from __future__ import annotations

import os

import torch

from deepflight.common.modelfile import CHECKPOINT_RECORD_KEY, ModelFileError, checkpoint_record
from deepflight.policy.network import QNetwork, make_qnetwork

__all__ = ["ModelFileError", "average_checkpoints", "load_checkpoint", "load_qnetwork", "save_checkpoint",
           "weights_only"]

CHECKPOINT_FORMAT = "deepflight-dqn-checkpoint"
CHECKPOINT_VERSION = 1


def save_checkpoint(path: str, state: dict) -> None:
    state = dict(state, format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        torch.save(state, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def load_checkpoint(path: str, map_location="cpu") -> dict:
    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: no such checkpoint file")
    try:
        state = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as e:  # truncated zip, not a torch file, ...
        raise ModelFileError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ModelFileError(f"{path}: not a deepflight DQN checkpoint")
    if state.get("version", 0) > CHECKPOINT_VERSION:
        raise ModelFileError(f"{path}: checkpoint version {state.get('version')} is newer than this "
                             f"deepflight reads ({CHECKPOINT_VERSION})")
    return state


def load_qnetwork(path: str) -> QNetwork:
    """The online network of a checkpoint, in eval mode on the CPU."""
    state = load_checkpoint(path)
    net = make_qnetwork(str(state.get("sensor", "rgb")), int(state.get("n_actions", 9)), int(state.get("in_channels", 4)))
    try:
        net.load_state_dict(state["model"])
    except (KeyError, RuntimeError) as e:
        raise ModelFileError(f"{path}: checkpoint does not fit the DQN architecture ({e})") from None
    return net.eval()


def weights_only(state: dict) -> dict:
    """What re-export and fine-tuning need of a training checkpoint: the online network, its
    shape, and where it came from (settings, step, counters); no optimiser, target or RNG."""
    return {k: state[k] for k in ("model", "n_actions", "in_channels", "sensor", CHECKPOINT_RECORD_KEY, "config", "step",
                                   "updates", "episodes", "averaged_from") if k in state}


def average_checkpoints(paths: list) -> dict:
    """One weights-only checkpoint whose network is the mean of the networks of ``paths``
    (snapshots of one training run: averaging the weights along a run's late trajectory, as
    stochastic weight averaging does, smooths the step-to-step swings of DQN's greedy policy).
    Raises ModelFileError if a file is not a checkpoint or the networks differ in shape or record."""
    if not paths:
        raise ModelFileError("no checkpoints to average")
    states = [load_checkpoint(p) for p in paths]
    first = states[0]["model"]
    for p, st in zip(paths, states):
        if set(st["model"]) != set(first) or any(st["model"][k].shape != first[k].shape for k in first):
            raise ModelFileError(f"{p}: its network differs in shape from {paths[0]}'s; only snapshots of one "
                                 "network can be averaged")
        if checkpoint_record(st) != checkpoint_record(states[0]):
            raise ModelFileError(f"{p}: its record (action table and observation) differs from {paths[0]}'s; only "
                                 "snapshots of one training run can be averaged")
    model = {k: sum(st["model"][k].double() for st in states).div(len(states)).to(first[k].dtype) for k in first}
    out = weights_only(states[-1])
    out.update(model=model, averaged_from=[{"path": os.path.abspath(p), "step": st.get("step")}
                                           for p, st in zip(paths, states)])
    return out
