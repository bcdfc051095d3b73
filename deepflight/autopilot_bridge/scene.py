"""Scene files (``deepflight sitl --obstacles FILE``): scripted cylinders and a start pose.

A scene is JSON: a list of ``[x, y, radius]`` (ENU metres), or ``{"obstacles": [...],
"start": [x, y, heading_deg]}``. The vehicle flies it, and ``deepflight replay`` and ``view``
redraw the same files with :func:`load_scene`.
"""
from __future__ import annotations

import math


def load_scene(path: str):
    """(obstacles, start heading-degrees pose or None) from a scene file; ValueError, one line,
    naming the file, when it cannot be read or is not a scene."""
    import json

    try:
        with open(path) as f:
            scene = json.load(f)
    except OSError as e:
        raise ValueError(f"--obstacles {path}: cannot read it ({e.strerror or e})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"--obstacles {path}: not valid JSON ({e})") from None
    start = None
    if isinstance(scene, dict):
        unknown = set(scene) - {"obstacles", "start"}
        if unknown:
            raise ValueError(f"--obstacles {path}: unknown key(s) {', '.join(sorted(map(repr, unknown)))} "
                             '(a scene is {"obstacles": [...], "start": [x, y, heading_deg]})')
        obstacles = scene.get("obstacles", [])
        start = scene.get("start")
    else:
        obstacles = scene
    if not isinstance(obstacles, list) or not all(isinstance(o, list) for o in obstacles):
        raise ValueError(f"--obstacles {path}: obstacles must be a list of [x, y, radius]")
    if start is not None:
        ok = isinstance(start, list) and len(start) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in start)
        if not ok:
            raise ValueError(f"--obstacles {path}: start must be [x, y, heading_deg] of finite numbers, got {start!r}")
    return tuple(tuple(o) for o in obstacles), start
