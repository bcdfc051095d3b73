"""The ``deepflight`` command line: one entry point, one module per command (pip's shape).

The commands sit on top of the layers and no layer imports them. Each command module defines
``configure(parser)`` (adds its arguments) and ``main(args) -> int`` (runs it, returns the
exit code); the options several commands share live in :mod:`.options`. The commands that
fly on the aircraft (``fly``, ``onboard-check``) are the package :mod:`.onboard`, which ships
to the Jetson with this module (``deployment/jetson/deploy.sh``); the others import the
simulator or the trainer and do not ship.

This module imports nothing of the layers: ``deepflight --help`` lists the commands from the
table below without importing any of them, and ``deepflight COMMAND`` imports that
command's module alone. On an install that lacks a command's layer (the Jetson's) the
command says so and exits 2. Python 3.6 compatible.
"""
import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS = {
    "eval": ("deepflight.cli.eval", "evaluate a policy in the forest (paper Table I, Fig. 8)"),
    "train": ("deepflight.cli.train", "train the DQN (presets paper and fast), resumable"),
    "sweep": ("deepflight.cli.sweep", "a training sweep on Ray Tune: grid or random search over a preset's "
              "settings and seeds, early stopping, ranked trials, resumable"),
    "crashes": ("deepflight.cli.crashes", "take a policy's crashes apart: where the cylinder lay, when the "
                "camera last showed it, from how long before the planner still avoids it; how it moves the "
                "yaw-rate command"),
    "average": ("deepflight.cli.average", "average the weights of several snapshots of a training run"),
    "export": ("deepflight.cli.export", "export a checkpoint to TorchScript, int8 TorchScript and ONNX"),
    "sitl": ("deepflight.cli.sitl", "the simulated MAVLink vehicle (PX4 SITL-like) in the forest"),
    "fly": ("deepflight.cli.onboard.fly", "the onboard runner: camera in, yaw-rate setpoints out over MAVLink"),
    "sitl-eval": ("deepflight.cli.sitl_eval", "evaluate a model end to end: vehicle and runner processes"),
    "onboard-check": ("deepflight.cli.onboard.check", "on the companion computer: torch, CUDA, model backends, "
                      "camera, autopilot link; non-zero on any failure"),
    "demo": ("deepflight.cli.demo", "fly one forest with the shipped model: vehicle, runner, summary, plot"),
    "replay": ("deepflight.cli.replay", "a flight video from its logs: the policy's frames and choices, "
               "the top-down map"),
    "view": ("deepflight.cli.view", "a live page of a flight in the browser, listening as a ground station"),
}


class CommandMissing(ImportError):
    """A command whose layer this install does not have (``deepflight train`` on the Jetson)."""


def _command_module(name):
    module = COMMANDS[name][0]
    try:
        return importlib.import_module(module)
    except ImportError as e:
        missing = getattr(e, "name", None) or ""
        if missing.startswith("deepflight"):  # the command or its layer is not installed here
            raise CommandMissing("deepflight %s: not installed here (%s is missing; the onboard install has "
                                 "the commands fly and onboard-check only)" % (name, missing)) from None
        raise


def build_parser(only=None) -> argparse.ArgumentParser:
    """The parser; with ``only``, that command's module alone is imported to configure it (the
    others are listed with their help line, unconfigured)."""
    from deepflight import __version__

    parser = argparse.ArgumentParser(prog="deepflight", description="Learned reactive obstacle avoidance "
                                     "for quadrotors: simulate, evaluate, fly.")
    parser.add_argument("--version", action="version", version="deepflight %s" % __version__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_command=name)
        if name == only:
            _command_module(name).configure(p)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    try:
        parser = build_parser(first if first in COMMANDS else None)
    except CommandMissing as e:
        print(e, file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    if not getattr(args, "_command", None):
        parser.print_help()
        return 2
    try:
        return int(_command_module(args._command).main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
