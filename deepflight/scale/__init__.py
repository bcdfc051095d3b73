"""Scaling out on Ray (the optional ``ray`` extra): evaluation episodes as Ray tasks, full-stack
SITL episodes as Ray tasks that each run a vehicle and a runner process, training lanes in Ray
actors, and training sweeps on Ray Tune.

Nothing outside this package imports Ray, and the commands import this package only when they
are given ``--ray`` (or run ``deepflight sweep``), so without it nothing changes.

* :mod:`~deepflight.scale.cluster` — the ``--ray [ADDRESS]`` option, starting or joining Ray
  quietly, a bad address as one clear error, and files shipped to whichever node runs a task;
* :mod:`~deepflight.scale.eval` — ``deepflight eval --ray``;
* :mod:`~deepflight.scale.sitl` — ``deepflight sitl-eval --ray --parallel N``;
* :mod:`~deepflight.scale.envpool` — ``deepflight train --ray`` (the trainer's lanes in actors);
* :mod:`~deepflight.scale.sweep` and :mod:`~deepflight.cli.sweep` — ``deepflight sweep``.
"""
