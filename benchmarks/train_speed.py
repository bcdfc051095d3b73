"""Training throughput: environment steps/s and gradient steps/s, on the CPU and on a GPU
when one is present (issues 4 and 31), with the environments in the trainer's process and in
1 and 2 worker processes (``deepflight train --env-workers``).

For each device and env-worker count it trains the preset (default ``fast``: two lanes) for a
short while after a random replay warm-up and prints the rates of the warm-up (the
environments alone) and of the learning phase (environments, the acting network and a
gradient step every ``train_freq`` env steps), plus the bare batch-32 gradient step time.
``--threads`` sets torch's intra-op threads (default 1, see ``deepflight train``); a worker
process steps its environments on one thread of its own.

    python benchmarks/train_speed.py [--steps 2000] [--env-workers 0 1 2] [--threads 1] [--preset fast]
                                     [--sensor rgb] [--set KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time

import torch

from deepflight.cli.options import add_forest_option
from deepflight.policy.train import Trainer, parse_overrides, preset

START = 50  # env steps flown before the warm-up's clock starts


def bare_gradient_ms(device: str, n: int = 20) -> float:
    from deepflight.policy.network import QNetwork

    net = QNetwork().to(device)
    opt = torch.optim.Adam(net.parameters(), 1e-4)
    x = torch.randint(0, 255, (32, 4, 84, 84), dtype=torch.uint8, device=device)
    a = torch.randint(0, 9, (32,), device=device)
    y = torch.randn(32, device=device)
    def step():
        loss = torch.nn.functional.smooth_l1_loss(net(x).gather(1, a[:, None]).squeeze(1), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    for _ in range(3):
        step()
    if device == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    if device == "cuda":
        torch.cuda.synchronize()
    return (time.perf_counter() - t0) / n * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=2000, help="learning-phase environment steps per row")
    ap.add_argument("--warm-up", type=int, default=1000, help="random environment steps before learning")
    ap.add_argument("--env-workers", type=int, nargs="+", default=[0, 1, 2],
                    help="env worker processes, one row each (0: the trainer's process, the default of "
                         "deepflight train; at most the preset's envs)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--preset", default="fast", help="fast (default) or finetune (with demonstrations)")
    ap.add_argument("--device", nargs="+", default=None, help="default: cpu, and cuda when present")
    ap.add_argument("--sensor", default="rgb", help="rgb (default), depth or laser: the lanes' sensor and its network")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a TrainConfig field, as deepflight train --set (repeatable)")
    add_forest_option(ap, several=True)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    devices = args.device or (["cpu"] + (["cuda"] if torch.cuda.is_available() else []))
    gpu = f", {torch.cuda.get_device_name()}" if "cuda" in devices else ""
    print(f"torch {torch.__version__}, {args.threads} intra-op thread(s), preset {args.preset}, "
          f"forest {','.join(args.forest or ['paper'])}, sensor {args.sensor}{''.join(' ' + o for o in args.set)}, "
          f"{os.cpu_count()} CPUs{gpu}")
    print(f"{'device':<7}{'env workers':>12}{'warm-up env steps/s':>21}{'env steps/s':>13}{'gradient steps/s':>18}")
    warm = args.warm_up
    for dev in devices:
        for workers in args.env_workers:
            timed = dict(total_steps=warm + args.steps, learning_starts=warm, buffer_size=20_000, eval_episodes=0,
                         checkpoint_every=10 ** 9, log_every=10 ** 9, device=dev, sensor=args.sensor,
                         forests=",".join(args.forest) if args.forest else None)
            cfg = preset(args.preset, **{**parse_overrides(args.set), **timed})
            with tempfile.TemporaryDirectory() as d:
                t = Trainer(cfg, d, progress=False, env_workers=workers)
                t.save = lambda path=None: None  # each train() call ends by writing its replay: not what is timed
                try:
                    t.train(until=START)  # not timed: the worker processes start up behind the first resets
                    t0 = time.perf_counter()
                    t.train(until=warm)
                    t1 = time.perf_counter()
                    u0 = t.updates
                    t.train(until=warm + args.steps)
                    t2 = time.perf_counter()
                finally:
                    t.close()
            learn = t2 - t1
            print(f"{dev:<7}{workers:>12}{(warm - START) / (t1 - t0):>21.0f}{args.steps / learn:>13.1f}"
                  f"{(t.updates - u0) / learn:>18.1f}", flush=True)
        print(f"[{dev}] learning: train_freq {cfg.train_freq}, batch {cfg.batch_size}, {cfg.envs} envs; "
              f"bare batch-32 gradient step of the camera's QNetwork {bare_gradient_ms(dev):.1f} ms")


if __name__ == "__main__":
    main()
