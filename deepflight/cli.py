"""The ``deepflight`` command line: one entry point, one module per subcommand.

Each subcommand module defines ``configure(parser)`` (adds its arguments) and
``main(args) -> int`` (runs it, returns the exit code). Subcommand modules import their
heavy dependencies inside ``main``, so ``deepflight --help`` stays fast and a subcommand
never pays for another's imports. Python 3.6 compatible: `deepflight fly` runs on the Jetson.
"""
import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS = {
    "eval": ("deepflight.policy.eval_cli", "evaluate a policy in the forest (paper Table I, Fig. 8)"),
    "train": ("deepflight.policy.train_cli", "train the DQN (presets paper and fast), resumable"),
    "sweep": ("deepflight.scale.sweep_cli", "a training sweep on Ray Tune: grid or random search over a preset's "
              "settings and seeds, early stopping, ranked trials, resumable"),
    "crashes": ("deepflight.policy.crashes_cli", "take a policy's crashes apart: where the cylinder lay, when the "
                "camera last showed it, from how long before the planner still avoids it; how it moves the "
                "yaw-rate command"),
    "average": ("deepflight.policy.average_cli", "average the weights of several snapshots of a training run"),
    "export": ("deepflight.policy.export_cli", "export a checkpoint to TorchScript, int8 TorchScript and ONNX"),
    "sitl": ("deepflight.autopilot_bridge.sitl_cli", "the simulated MAVLink vehicle (PX4 SITL-like) in the forest"),
    "fly": ("deepflight.onboard.fly_cli", "the onboard runner: camera in, yaw-rate setpoints out over MAVLink"),
    "sitl-eval": ("deepflight.harness.sitl_eval_cli", "evaluate a model end to end: vehicle and runner processes"),
    "onboard-check": ("deepflight.onboard.check_cli", "on the companion computer: torch, CUDA, model backends, "
                      "camera, autopilot link; non-zero on any failure"),
    "demo": ("deepflight.harness.demo_cli", "fly one forest with the shipped model: vehicle, runner, summary, plot"),
    "replay": ("deepflight.ground.replay_cli", "a flight video from its logs: the policy's frames and choices, "
               "the top-down map"),
    "view": ("deepflight.ground.view_cli", "a live page of a flight in the browser, listening as a ground station"),
}


def _forest_name(text: str) -> str:
    from deepflight.sim.config import forest_config  # imported only when --forest is given

    try:
        forest_config(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def add_forest_option(parser, several=False) -> None:
    """``--forest NAME``: one of SPEC §1's named forests (deepflight.sim.config.FORESTS); an
    unknown name is argparse's usage error (exit 2) listing the choices. Absent: None, which
    ``forest_config`` reads as the default forest."""
    parser.add_argument("--forest", default=None, metavar="NAME", nargs="+" if several else None, type=_forest_name,
                        help="the forest (SPEC §1): paper (default), the authors' jittered grid, 0.033/m²; "
                             "or dense, uniform random at 0.066/m²" + ("; several: the lanes take them in turn"
                                                                        if several else ""))


def add_looks_option(parser, training=False) -> None:
    """``--looks NAME``: one of SPEC §1's looks (deepflight.sim.looks.LOOKS); absent: None, which
    every command reads as ``plain``. ``training``: ``unseen`` is refused (held out)."""
    from deepflight.common.looks import LOOKS, TRAINING_LOOKS

    choices = TRAINING_LOOKS if training else LOOKS
    parser.add_argument("--looks", default=None, choices=choices,
                        help="how the world and camera look (SPEC §1): plain (default, the paper's grey world), "
                             "randomized (textures, colours, light, shadows and camera effects drawn per "
                             "episode from its seed)" + ("" if training else ", or unseen (held-out ranges and "
                                                         "texture families, for evaluation)"))


def build_parser(only=None) -> argparse.ArgumentParser:
    """The parser; with ``only``, that subcommand's module alone is imported to configure it
    (so ``deepflight fly`` on the Jetson's Python 3.6 never imports the simulator's modules)."""
    from deepflight import __version__

    parser = argparse.ArgumentParser(prog="deepflight", description="Learned reactive obstacle avoidance "
                                     "for quadrotors: simulate, evaluate, fly.")
    parser.add_argument("--version", action="version", version=f"deepflight {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if only is None or name == only:
            importlib.import_module(module).configure(p)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(first if first in COMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "_module", None):
        parser.print_help()
        return 2
    try:
        return int(importlib.import_module(args._module).main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
