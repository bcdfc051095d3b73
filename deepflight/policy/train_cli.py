"""``deepflight train``: train the DQN with a preset, resumable, with live progress."""
from __future__ import annotations

import argparse
import os
import sys


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="fast", help="paper (SPEC §2 as written) or fast (default)")
    p.add_argument("--steps", type=int, default=None, help="environment steps in all (default: the preset's)")
    p.add_argument("--out", required=True, metavar="runs/NAME", help="run directory: checkpoints, metrics, TensorBoard")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly where it stopped")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument("--envs", type=int, default=None, help="environments flown side by side (default: the preset's)")
    p.add_argument("--seed", type=int, default=None, help="training seed (default 0); forests stay below 1 000 000")
    p.add_argument("--buffer", type=int, default=None, help="replay capacity in transitions (default: the preset's; "
                   "7.06 kB each)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch intra-op threads (default 1: on a shared 2-core machine more threads oversubscribe "
                        "the cores and a gradient step gets ten times slower)")
    p.add_argument("--env-workers", type=int, default=0,
                   help="worker processes stepping the environments (default 0: in this process); on a "
                        "many-core machine set it to --envs. Results are the same either way")
    p.add_argument("--no-progress", action="store_true")


def main(args) -> int:
    from deepflight.policy.checkpoint import ModelFileError
    from deepflight.policy.train import Trainer, preset

    import torch

    try:
        if args.threads < 1:
            raise ValueError(f"--threads {args.threads}: must be >= 1")
        torch.set_num_threads(args.threads)
        cfg = preset(args.preset, total_steps=args.steps, device=args.device, envs=args.envs, seed=args.seed,
                     buffer_size=args.buffer)
        ckpt = os.path.join(args.out, "checkpoint.pt")
        if args.resume and not os.path.exists(ckpt):
            raise ValueError(f"--resume: no checkpoint in {args.out}")
        if not args.resume and os.path.exists(ckpt):
            raise ValueError(f"{args.out} already holds a run: pass --resume to continue it, or choose another --out")
        if not 0 <= args.env_workers <= cfg.envs:
            raise ValueError(f"--env-workers {args.env_workers}: must be in 0..{cfg.envs} (--envs)")
        trainer = Trainer(cfg, args.out, progress=not args.no_progress, env_workers=args.env_workers)
        if args.resume:
            trainer.load()
    except (ValueError, ModelFileError) as e:
        print(f"deepflight train: error: {e}", file=sys.stderr)
        return 2
    try:
        trainer.train()
    except KeyboardInterrupt:
        trainer.save()
        print(f"\ninterrupted at step {trainer.step}; saved. Continue with --resume.", file=sys.stderr)
        return 130
    finally:
        trainer.close()
    print(f"done: {trainer.step} steps, {trainer.updates} gradient steps, {trainer.episodes} episodes -> {args.out}")
    return 0
