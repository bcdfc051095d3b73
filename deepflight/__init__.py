"""deepflight: learned reactive obstacle avoidance for quadrotors, from simulator to aircraft.

Layers (data flows downwards only): ``sim`` (world, sensors, Gymnasium env) ->
``autopilot_bridge`` (MAVLink) -> ``policy`` (DQN, baselines, evaluation) -> ``onboard``
(the runner). ``common`` holds what every layer shares and must stay importable on
Python 3.6 with numpy and OpenCV only, because the onboard runner runs on a Jetson TX2.
"""

__version__ = "0.1.0"
