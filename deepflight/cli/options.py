"""Options several commands share (pip's ``cmdoptions``): the forest and the looks of SPEC §1."""
import argparse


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


def add_sensor_option(parser) -> None:
    """``--sensor NAME``: one of SPEC §1's sensors; absent: None (``rgb``, or the model's own)."""
    from deepflight.common.sensors import SENSORS

    parser.add_argument("--sensor", default=None, choices=SENSORS,
                        help="what the policy reads (SPEC §1): rgb (default: the camera, grayscale), depth "
                             "(metric depth with a stereo camera's errors) or laser (the 2D scan with a "
                             "scanner's noise and dropouts)")


def add_ray_option(parser, what: str) -> None:
    """``--ray [ADDRESS]``: ``what`` says what runs on Ray (for the help text). Imports no Ray:
    the command imports :mod:`deepflight.scale` only when the option is given."""
    from deepflight.scale.cluster import LOCAL

    parser.add_argument("--ray", nargs="?", const=LOCAL, default=None, metavar="ADDRESS",
                        help=f"run {what} on Ray: alone, a local Ray on this machine; with HOST:PORT (or "
                             "ray://HOST:PORT, or auto), the running cluster whose head `ray start --head "
                             "--port PORT` started (needs the ray extra: pip install -e '.[ray]')")
