"""Training curves from a run directory (paper Fig. 5–7): reward and episode length
against environment steps, training episodes beside held-out validation episodes. Several
run directories are stages of one model (``finetune`` after ``fast``): each is drawn after
the one before, its steps counted on from where that one ended. A run that validated in
several forests gets one test line per forest."""
from __future__ import annotations

import os

from deepflight.policy.train import read_metrics


def chained_metrics(run_dirs: list) -> tuple:
    """(rows with steps counted across stages, [(first step, run name)] of each stage)."""
    rows, stages, offset = [], [], 0
    for run_dir in run_dirs:
        own = read_metrics(run_dir)
        if not any(r["kind"] == "validation" or "return" in r for r in own):
            raise ValueError(f"{run_dir}/metrics.jsonl holds no episodes yet")
        stages.append((offset, os.path.basename(os.path.normpath(run_dir))))
        rows += [{**r, "step": r["step"] + offset} for r in own]
        offset += max(r["step"] for r in own)
    return rows, stages


def validation_by_forest(rows: list) -> dict:
    """``{forest: validation rows}`` in order of appearance; rows from runs before the named
    forests carry no ``forest`` and were flown in the uniform one, ``dense``."""
    out = {}
    for r in rows:
        if r["kind"] == "validation":
            out.setdefault(r.get("forest", "dense"), []).append(r)
    return out


def plot_curves(run_dirs, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dirs = [run_dirs] if isinstance(run_dirs, str) else list(run_dirs)
    rows, stages = chained_metrics(run_dirs)
    train = [r for r in rows if r["kind"] == "train" and "return" in r]
    val = [r for r in rows if r["kind"] == "validation"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, key, label in zip(axes, ("return", "length", "avoidance"),
                              ("episode return", "episode length (steps)", "obstacle avoidance rate")):
        if train:
            ax.plot([r["step"] for r in train], [r[key] for r in train], lw=1, label="train (last 20 episodes)")
        for forest, mine in validation_by_forest(val).items():
            ax.plot([r["step"] for r in mine], [r[key] for r in mine], "o-", ms=3,
                    label=f"test, {forest} forest (held out)")
        for k, (start, name) in enumerate(stages[1:]):
            ax.axvline(start, color="grey", ls="--", lw=0.8)
            # one line lower per stage, so the names of stages that start close together do not overlap
            ax.annotate(name, (start, 1), xycoords=("data", "axes fraction"), xytext=(3, -12 - 9 * k),
                        textcoords="offset points", fontsize=7, color="grey")
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"training curves: {' then '.join(name for _, name in stages)} (paper Fig. 5-7)")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
