"""The action set (SPEC §1, paper): nine yaw rates, ``i -> 0.2 * (i - 4)`` rad/s, REP-103 (> 0
turns counter-clockwise seen from above), each flown at 1 m/s forward. One home: the env, the network's output width,
the model-file check and the onboard runner all import it. Python 3.6 (the runner uses it).

The rate is the value a MAVLink float (IEEE single) carries: ``0.2`` is not a float32, so
the env commands what an autopilot receives from the runner (``0.20000000298...`` rad/s),
and a lockstep full-stack flight (``deepflight sitl --lockstep``) is the env's to the bit."""
import struct

_FLOAT32 = struct.Struct("<f")

N_ACTIONS = 9  # (paper) Discrete(9); the middle action flies straight
YAW_RATE_STEP_RAD_S = 0.2  # (paper) between neighbouring actions
FORWARD_SPEED_M_S = 1.0  # (paper) every action flies forward at this speed


def yaw_rate_of(action, step_rad_s=YAW_RATE_STEP_RAD_S, n_actions=N_ACTIONS):
    """Yaw rate (rad/s, FLU) of ``action``; ±0.8 rad/s at the ends, 0 in the middle, rounded
    to the nearest float32 (what SET_POSITION_TARGET_LOCAL_NED's ``yaw_rate`` holds)."""
    return _FLOAT32.unpack(_FLOAT32.pack(step_rad_s * (action - n_actions // 2)))[0]
