"""Training throughput: environment steps/s and gradient steps/s, on the CPU and on a GPU
when one is present (issue 4).

For each device it trains the ``fast`` preset for a short while after the replay warm-up
and prints the rates measured over the learning phase, plus the bare batch-32 gradient
step time. ``--threads`` sets torch's intra-op threads (default 1, see ``deepflight train``).

    python benchmarks/train_speed.py [--steps 2000] [--threads 1]
"""
from __future__ import annotations

import argparse
import tempfile
import time

import torch

from deepflight.cli.options import add_forest_option
from deepflight.policy.train import Trainer, preset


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
    ap.add_argument("--steps", type=int, default=2000, help="learning-phase environment steps per device")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--preset", default="fast", help="fast (default) or finetune (with demonstrations)")
    add_forest_option(ap, several=True)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(f"torch {torch.__version__}, {args.threads} intra-op thread(s), preset {args.preset}, "
          f"forest {','.join(args.forest or ['paper'])}")
    for dev in devices:
        warm = 1000
        cfg = preset(args.preset, total_steps=warm + args.steps, learning_starts=warm, buffer_size=20_000,
                     eval_episodes=0, checkpoint_every=10 ** 9, log_every=10 ** 9, device=dev,
                     forests=",".join(args.forest) if args.forest else None)
        with tempfile.TemporaryDirectory() as d:
            t = Trainer(cfg, d, progress=False)
            t0 = time.perf_counter()
            t.train(until=warm)
            t1 = time.perf_counter()
            u0 = t.updates
            t.train(until=warm + args.steps)
            t2 = time.perf_counter()
            t.close()
        learn = t2 - t1
        print(f"[{dev}] random warm-up: {warm / (t1 - t0):.0f} env steps/s; learning (train_freq "
              f"{cfg.train_freq}, batch {cfg.batch_size}, {cfg.envs} envs): {args.steps / learn:.0f} env steps/s, "
              f"{(t.updates - u0) / learn:.1f} gradient steps/s; bare batch-32 gradient step "
              f"{bare_gradient_ms(dev):.1f} ms")


if __name__ == "__main__":
    main()
