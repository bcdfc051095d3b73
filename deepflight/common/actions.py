"""The action set (SPEC §1, paper): nine yaw rates, ``i -> 0.2 * (i - 4)`` rad/s, REP-103 (> 0
turns counter-clockwise seen from above). One home: the env, the network's output width,
the model-file check and the onboard runner all import it. Python 3.6 (the runner uses it)."""

N_ACTIONS = 9  # (paper) Discrete(9); the middle action flies straight
YAW_RATE_STEP_RAD_S = 0.2  # (paper) between neighbouring actions


def yaw_rate_of(action, step_rad_s=YAW_RATE_STEP_RAD_S, n_actions=N_ACTIONS):
    """Yaw rate (rad/s, FLU) of ``action``; ±0.8 rad/s at the ends, 0 in the middle."""
    return step_rad_s * (action - n_actions // 2)
