"""``deepflight train``: train the DQN with a preset, resumable, with live progress."""
from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys

from deepflight.cli.options import add_forest_option, add_looks_option, add_ray_option, add_sensor_option


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="fast", help="paper (SPEC §2 as written), fast (default) or finetune "
                   "(after fast, with --init-from: demonstrations and a progress bonus)")
    add_forest_option(p, several=True)  # --forest paper dense with --envs 2: one lane each; validation in each
    add_looks_option(p, training=True)
    add_sensor_option(p)
    p.add_argument("--steps", type=int, default=None, help="environment steps in all (default: the preset's)")
    p.add_argument("--out", required=True, metavar="runs/NAME", help="run directory: checkpoints, metrics, TensorBoard")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly where it stopped")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument("--envs", type=int, default=None, help="environments flown side by side (default: the preset's)")
    p.add_argument("--seed", type=int, default=None, help="training seed (default 0); forests stay below 1 000 000")
    p.add_argument("--buffer", type=int, default=None, help="replay capacity in transitions (default: the preset's; "
                   "7.07 kB each)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch intra-op threads (default 1: on a shared 2-core machine more threads oversubscribe "
                        "the cores and a gradient step gets ten times slower)")
    p.add_argument("--env-workers", type=int, default=None,
                   help="worker processes stepping the environments (default 0: in this process); on a "
                        "many-core machine set it to --envs. Results are the same either way. With --ray: "
                        "Ray actors (default: one per lane)")
    add_ray_option(p, "the environment lanes in Ray actors (the same results as --env-workers)")
    p.add_argument("--init-from", metavar="CHECKPOINT", default=None,
                   help="start from this checkpoint's network (fine-tuning); the warm-up flies it ε-greedily")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one TrainConfig field of the preset, e.g. --set eps_start=0.1 (repeatable)")
    p.add_argument("--no-progress", action="store_true")


def _stop_handler(trainer):
    """The handler of SIGINT and SIGTERM during a run: the first asks the trainer to stop at the
    end of the round in flight (after a validation that is under way), so the saved run resumes
    exactly; a second stops now, as Ctrl-C always did.

    The first signal raises nothing on purpose: a KeyboardInterrupt raised at an arbitrary
    bytecode can land inside a string ``exec`` (a dataclass made by a module that training
    imports lazily), and CPython then ends ``python -m`` by SIGINT even after the exception was
    caught and the run saved (seen as exit status -2 instead of 130 under load)."""
    def handler(signum, frame):
        if trainer.stop_requested:
            raise KeyboardInterrupt
        trainer.request_stop()
        # os.write, not print: a print here could re-enter the progress bar's write to stderr
        os.write(2, f"\n{signal.Signals(signum).name}: stopping at the end of this round and saving "
                    "(again to stop now)\n".encode())
    return handler


def main(args) -> int:
    from deepflight.policy.checkpoint import ModelFileError
    from deepflight.policy.train import Trainer, parse_overrides, preset

    import torch

    ray_up = contextlib.ExitStack()  # Ray, when --ray started it: shut down when the run ends
    try:
        if args.threads < 1:
            raise ValueError(f"--threads {args.threads}: must be >= 1")
        torch.set_num_threads(args.threads)
        overrides = parse_overrides(args.set)
        if args.forest is not None:
            overrides["forests"] = ",".join(args.forest)
        if args.looks is not None:
            overrides["looks"] = args.looks
        if args.sensor is not None:
            overrides["sensor"] = args.sensor
        if args.init_from is not None:
            if not os.path.isfile(args.init_from):
                raise ValueError(f"--init-from {args.init_from}: no such file")
            overrides["init_from"] = os.path.abspath(args.init_from)
        options = dict(total_steps=args.steps, device=args.device, envs=args.envs, seed=args.seed,
                       buffer_size=args.buffer)
        cfg = preset(args.preset, **{**options, **overrides})  # --set wins over an option left at None
        ckpt = os.path.join(args.out, "checkpoint.pt")
        if args.resume and not os.path.exists(ckpt):
            raise ValueError(f"--resume: no checkpoint in {args.out}")
        if not args.resume and os.path.exists(ckpt):
            raise ValueError(f"{args.out} already holds a run: pass --resume to continue it, or choose another --out")
        low = 1 if args.ray else 0
        if args.env_workers is not None and not low <= args.env_workers <= cfg.envs:
            raise ValueError(f"--env-workers {args.env_workers}: must be in {low}..{cfg.envs} (--envs)")
        env_pool = None
        if args.ray is not None:
            from deepflight.scale.cluster import ray_session

            ray_up.enter_context(ray_session(args.ray, command="deepflight train"))
            from deepflight.scale.envpool import RayPool

            def env_pool(configs):
                return RayPool(configs, args.env_workers)
        trainer = Trainer(cfg, args.out, progress=not args.no_progress, env_workers=args.env_workers or 0,
                          env_pool=env_pool)
        if args.resume:
            trainer.load()
    except (ValueError, ModelFileError) as e:  # a RayError (a bad --ray address) is a ValueError
        print(f"deepflight train: error: {e}", file=sys.stderr)
        ray_up.close()
        return 2
    # SIGTERM (systemctl stop, kill, a batch scheduler's end of time) saves like Ctrl-C does; a
    # run started in the background with & never sees Ctrl-C's SIGINT at all.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _stop_handler(trainer))
    with ray_up:
        try:
            trainer.train()
        except KeyboardInterrupt:  # the second signal: mid-round, saved as it stands
            trainer.save()
            trainer.stop_requested = True
        finally:
            trainer.close()
        if trainer.stop_requested and trainer.step < trainer.cfg.total_steps:
            print(f"interrupted at step {trainer.step}; saved. Continue with --resume.", file=sys.stderr)
            return 130
    print(f"done: {trainer.step} steps, {trainer.updates} gradient steps, {trainer.episodes} episodes -> {args.out}")
    return 0
