"""The onboard configuration file (``/etc/deepflight/onboard.conf`` on the aircraft) and its checks.

An INI file (configparser, no interpolation: GStreamer pipelines hold ``%`` and ``!``) with
five sections, every key optional (a missing key takes the ``deepflight fly`` default) and
every unknown section or key an error, so a typo never silently flies the default::

    [vehicle]  mavlink = serial:/dev/ttyTHS2:921600    on_link_loss = wait | exit
               signing_key = /etc/deepflight/signing.key (MAVLink 2 signing, SPEC §5; empty: none)
    [camera]   source = <udp:PORT | device index | /dev/videoN | file | URL | GStreamer pipeline>
               size = WIDTHxHEIGHT (the only frame size a udp: stream may carry; default 84x84)
               sensor = rgb | depth | laser (what the model reads, SPEC §1; default rgb; laser's
               default source is the scan stream, udp:5602)
    [model]    path = /opt/deepflight/models/dqn_int8.ts    backend = auto | ts | int8 | onnx | trt
    [flight]   arm, takeoff (yes/no), altitude_m, duration_s (empty: no limit), log (empty: none),
               mission (yes/no: fly the vehicle's mission), mission_weight (the goal rule's weight, [0, 20])
    [limits]   max_yaw_rate_rad_s, max_forward_m_s, max_flight_s, geofence_m, stale_frame_s,
               link_timeout_s

Limits have a range each (below): a value outside it is refused, because a geofence of
10 km or a stale-frame allowance of a minute is a mistake, not a setting. A relative model
path is taken from the configuration file's folder. :func:`load` raises
:class:`ConfigError` whose text is one line naming the file, the key and what is wrong;
the runner prints it and exits 2 before opening anything (the systemd unit does not restart
on exit 2). Python 3.6 compatible.
"""
import configparser
import math
import os
from typing import NamedTuple, Optional

from deepflight.link.camera_stream import parse_size
from deepflight.common.goal import DEFAULT_WEIGHT
from deepflight.common.modelfile import FILE_NAMES, TS
from deepflight.common.observation import FRAME_SIZE
from deepflight.common.ports import CAMERA_PORT, OFFBOARD_API_PORT, SCAN_PORT
from deepflight.common.sensors import DEFAULT_SENSOR, SENSORS
from deepflight.onboard.inference import AUTO, BACKENDS
from deepflight.onboard.safety import Limits

DEFAULT_PATH = "/etc/deepflight/onboard.conf"
# The defaults of `deepflight fly` and of every key left out of the file.
DEFAULT_MODEL = "models/" + FILE_NAMES[TS]
# Where `deepflight sitl` (and PX4 SITL) send the offboard link and the camera frames. Both
# listen on loopback only unless an address is given: a runner's ports are open to whoever
# can reach them, so another machine (a hardware-in-the-loop simulator) must be named, e.g.
# --mavlink udpin:0.0.0.0:14540 --camera udp:0.0.0.0:5600.
DEFAULT_MAVLINK = "udpin:127.0.0.1:%d" % OFFBOARD_API_PORT
DEFAULT_CAMERA = "udp:%d" % CAMERA_PORT
DEFAULT_SCAN_CAMERA = "udp:%d" % SCAN_PORT  # the laser's source: `deepflight sitl --sensor laser`'s scan stream
DEFAULT_CAMERA_SIZE = "%dx%d" % (FRAME_SIZE, FRAME_SIZE)  # the policy's render size (SPEC §1): what `deepflight sitl` sends

# key -> (Limits field, lowest allowed (exclusive), highest allowed (inclusive), unit)
LIMIT_KEYS = {
    "max_yaw_rate_rad_s": ("max_yaw_rate_rad_s", 0.0, 3.0, "rad/s"),  # the policy asks at most 0.8
    "max_forward_m_s": ("max_forward_m_s", 0.0, 5.0, "m/s"),  # the policy flies at 1.0
    "max_flight_s": ("max_flight_s", 0.0, 3600.0, "s"),
    "geofence_m": ("geofence_m", 0.0, 1000.0, "m"),
    "stale_frame_s": ("stale_frame_s", 0.0, 2.0, "s"),  # blind for longer is not "stale", it is lost
    "link_timeout_s": ("link_timeout_s", 0.0, 10.0, "s"),
}
KEYS = {
    "vehicle": ("mavlink", "on_link_loss", "signing_key"),
    "camera": ("source", "size", "sensor"),
    "model": ("path", "backend"),
    "flight": ("arm", "takeoff", "altitude_m", "duration_s", "log", "mission", "mission_weight"),
    "limits": tuple(LIMIT_KEYS),
}
ALTITUDE_RANGE_M = (0.5, 20.0)
MAX_FILE_BYTES = 1 << 20  # the shipped file is 5 kB; anything near this is not a configuration
URL_SCHEMES = ("udpin", "udpout", "udp", "tcp", "tcpin")
MAX_DURATION_S = 3600.0
# The goal rule's weight (common/goal.py, Q units per radian): 0 is the network alone; the shipped
# model's Q-values differ by at most a few units, so far above 20 every network is ignored.
MISSION_WEIGHT_RANGE = (0.0, 20.0)


class ConfigError(ValueError):
    """The configuration cannot fly; the text is one line, naming the file and the key."""


class OnboardConfig(NamedTuple):
    """Everything ``deepflight fly`` takes, from the file (defaults: the fly command's)."""

    mavlink: str
    camera: str
    camera_size: tuple  # (width, height) px a udp: camera stream must carry
    model: str
    backend: str
    on_link_loss: str
    arm: bool
    takeoff: bool
    altitude_m: float
    duration_s: Optional[float]  # None: no limit but the flight-time limit
    log: Optional[str]
    limits: Limits
    path: str  # the file it came from
    signing_key: Optional[str] = None  # the key file's path (its content is read by fly, never here)
    mission: bool = False  # fly the vehicle's mission (fly --mission)
    mission_weight: float = DEFAULT_WEIGHT  # fly --mission-weight
    sensor: str = DEFAULT_SENSOR  # fly --sensor


def _host_port(rest, lowest_port, host_optional=False):
    """Whether ``rest`` (a one-item list, the text after the scheme) is HOST:PORT with
    lowest_port <= PORT <= 65535 (or just PORT when ``host_optional``)."""
    if not rest:
        return False
    host, sep, port = rest[0].rpartition(":")
    if not port or any(c not in "0123456789" for c in port) or not lowest_port <= int(port) <= 65535:
        return False
    return bool(host) or (host_optional and not sep)


def _defaults():
    return {"mavlink": DEFAULT_MAVLINK, "camera": DEFAULT_CAMERA, "model": DEFAULT_MODEL,
            "camera_size": DEFAULT_CAMERA_SIZE}


def load(path, check_model=True):
    """The :class:`OnboardConfig` in ``path``; :class:`ConfigError` (one line) if it cannot fly."""
    parser = configparser.ConfigParser(interpolation=None, inline_comment_prefixes=None)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except (IOError, OSError) as e:
        raise ConfigError("%s: cannot read the configuration file (%s)" % (path, e.strerror or e))
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError("%s: larger than %d bytes: not an onboard.conf" % (path, MAX_FILE_BYTES))
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError("%s: not a UTF-8 text file (byte %d)" % (path, e.start))
    try:
        parser.read_string(text, source=path)
    except configparser.Error as e:
        raise ConfigError("%s: not a valid INI file (%s)" % (path, " ".join(str(e).split())))
    return from_parser(parser, path, check_model)


def from_parser(parser, path, check_model=True):
    # first: configparser copies [DEFAULT]'s keys into every section, where they would read as
    # unknown keys of that section
    if parser.defaults():
        raise ConfigError("%s: keys outside a section (%s)" % (path, ", ".join(parser.defaults())))
    for section in parser.sections():
        if section not in KEYS:
            raise ConfigError("%s: unknown section [%s] (known: %s)" % (path, section, ", ".join(KEYS)))
        for key in parser[section]:
            if key not in KEYS[section]:
                raise ConfigError("%s: [%s] unknown key %r (known: %s)"
                                  % (path, section, key, ", ".join(KEYS[section])))
    for section in parser.sections():
        for key, value in parser.items(section):
            if any(ord(c) < 32 or ord(c) == 127 for c in value):
                raise ConfigError("%s: [%s] %s: the value holds a line break or a control character (an indented "
                                  "line continues the value above it)" % (path, section, key))

    def get(section, key):
        if parser.has_section(section) and parser.has_option(section, key):
            return parser.get(section, key).strip()
        return None

    def where(section, key):
        return "%s: [%s] %s = %s" % (path, section, key, get(section, key))

    def number(section, key, low, high, unit, default, low_inclusive=False):
        text = get(section, key)
        if text is None or text == "":
            return default
        try:
            if any(ord(c) > 127 for c in text):  # float() takes "１" (fullwidth): a typo, not a setting
                raise ValueError(text)
            v = float(text)
        except ValueError:
            raise ConfigError("%s: not a number" % where(section, key))
        ok = math.isfinite(v) and (v >= low if low_inclusive else v > low) and v <= high
        if not ok:
            raise ConfigError("%s: out of range %s%g, %g] %s" % (where(section, key), "[" if low_inclusive else "(",
                                                                  low, high, unit))
        return v

    def boolean(section, key):
        text = get(section, key)
        if text is None or text == "":
            return False
        low = text.lower()
        if low in ("yes", "true", "on", "1"):
            return True
        if low in ("no", "false", "off", "0"):
            return False
        raise ConfigError("%s: expected yes or no" % where(section, key))

    def choice(section, key, choices, default):
        text = get(section, key)
        if text is None or text == "":
            return default
        if text not in choices:
            raise ConfigError("%s: expected one of %s" % (where(section, key), ", ".join(choices)))
        return text

    d = _defaults()
    mavlink = get("vehicle", "mavlink") or d["mavlink"]
    if mavlink.split(":", 1)[0] not in ("serial",) + URL_SCHEMES or (
            mavlink.split(":", 1)[0] in URL_SCHEMES and not _host_port(mavlink.split(":", 1)[1:], 1)):
        raise ConfigError("%s: expected serial:DEVICE:BAUD, udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT"
                          % where("vehicle", "mavlink"))
    if mavlink.startswith("serial:"):
        device, _, baud = mavlink[len("serial:"):].rpartition(":")
        if not device or not baud.isdigit():
            raise ConfigError("%s: expected serial:DEVICE:BAUD" % where("vehicle", "mavlink"))
    on_link_loss = choice("vehicle", "on_link_loss", ("wait", "exit"), "wait")
    signing_key = get("vehicle", "signing_key") or None
    if signing_key is not None and not os.path.isabs(signing_key):
        signing_key = os.path.join(os.path.dirname(os.path.abspath(path)), signing_key)
    sensor = choice("camera", "sensor", SENSORS, DEFAULT_SENSOR)
    camera = get("camera", "source") or (DEFAULT_SCAN_CAMERA if sensor == "laser" else d["camera"])
    if camera.startswith("udp:") and not _host_port([camera[len("udp:"):]], 0, host_optional=True):
        raise ConfigError("%s: expected udp:PORT or udp:HOST:PORT (port 0..65535)" % where("camera", "source"))
    try:
        camera_size = parse_size(get("camera", "size") or d["camera_size"])
    except ValueError as e:
        raise ConfigError("%s: %s" % (where("camera", "size"), e))
    model = get("model", "path") or d["model"]
    if not os.path.isabs(model):
        model = os.path.join(os.path.dirname(os.path.abspath(path)), model)
    if check_model and not os.path.isfile(model):
        raise ConfigError("%s: no such model file" % where("model", "path"))
    backend = choice("model", "backend", BACKENDS, AUTO)
    lim = Limits()
    values = {}
    for key, (field, low, high, unit) in LIMIT_KEYS.items():
        values[field] = number("limits", key, low, high, unit, getattr(lim, field))
    duration = number("flight", "duration_s", 0.0, MAX_DURATION_S, "s", None)
    log = get("flight", "log") or None
    if log is not None and check_model:  # like the model: a file of this machine
        folder = os.path.dirname(os.path.abspath(log))
        if not os.path.isdir(folder):
            raise ConfigError("%s: no folder %s for the log" % (where("flight", "log"), folder))
    if boolean("flight", "takeoff") and not boolean("flight", "arm"):
        raise ConfigError("%s: needs arm = yes (with arm = no the pilot arms and takes off)"
                          % where("flight", "takeoff"))
    return OnboardConfig(
        mavlink=mavlink, camera=camera, camera_size=camera_size, model=model, backend=backend, on_link_loss=on_link_loss,
        arm=boolean("flight", "arm"), takeoff=boolean("flight", "takeoff"),
        altitude_m=number("flight", "altitude_m", ALTITUDE_RANGE_M[0], ALTITUDE_RANGE_M[1], "m", 2.0,
                          low_inclusive=True),
        duration_s=duration, log=log, limits=Limits(**values), path=path, signing_key=signing_key,
        mission=boolean("flight", "mission"), sensor=sensor,
        mission_weight=number("flight", "mission_weight", MISSION_WEIGHT_RANGE[0], MISSION_WEIGHT_RANGE[1],
                              "Q units per radian", DEFAULT_WEIGHT, low_inclusive=True))


# fly's argparse destinations, and how each reads from an OnboardConfig
FLY_ARGS = {
    "model": lambda c: c.model, "backend": lambda c: c.backend, "mavlink": lambda c: c.mavlink,
    "camera": lambda c: c.camera, "camera_size": lambda c: c.camera_size, "duration": lambda c: c.duration_s, "arm": lambda c: c.arm,
    "takeoff": lambda c: c.takeoff, "altitude": lambda c: c.altitude_m, "log": lambda c: c.log,
    "on_link_loss": lambda c: c.on_link_loss, "signing_key": lambda c: c.signing_key,
    "max_yaw_rate": lambda c: c.limits.max_yaw_rate_rad_s, "max_speed": lambda c: c.limits.max_forward_m_s,
    "max_flight_time": lambda c: c.limits.max_flight_s, "geofence": lambda c: c.limits.geofence_m,
    "stale_frame": lambda c: c.limits.stale_frame_s, "link_timeout": lambda c: c.limits.link_timeout_s,
    "mission": lambda c: c.mission, "mission_weight": lambda c: c.mission_weight, "sensor": lambda c: c.sensor,
}


def merge_into(args, cfg, defaults):
    """``args`` with the file's values, except where the command line gave a non-default value.

    ``defaults``: the parser's value for each destination when no option is given.
    """
    for dest, read in FLY_ARGS.items():
        if not hasattr(args, dest):
            continue
        if getattr(args, dest) == defaults.get(dest):
            setattr(args, dest, read(cfg))
    return args
