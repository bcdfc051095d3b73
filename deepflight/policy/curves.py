"""Training curves from a run directory (paper Fig. 5–7): reward and episode length
against environment steps, training episodes beside held-out validation episodes."""
from __future__ import annotations

import os

from deepflight.policy.train import read_metrics


def plot_curves(run_dir: str, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_metrics(run_dir)
    train = [r for r in rows if r["kind"] == "train" and "return" in r]
    val = [r for r in rows if r["kind"] == "validation"]
    if not train and not val:
        raise ValueError(f"{run_dir}/metrics.jsonl holds no episodes yet")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, key, label in zip(axes, ("return", "length", "avoidance"),
                              ("episode return", "episode length (steps)", "obstacle avoidance rate")):
        if train:
            ax.plot([r["step"] for r in train], [r[key] for r in train], lw=1, label="train (last 20 episodes)")
        if val:
            ax.plot([r["step"] for r in val], [r[key] for r in val], "o-", ms=3, label="test (held-out forests)")
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"training curves: {os.path.basename(os.path.normpath(run_dir))} (paper Fig. 5-7)")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
