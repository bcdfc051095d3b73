import numpy as np
import pytest

from deepflight.onboard.safety import FLY, HAND_BACK, HOVER, PAUSE, Limits, SafetyMonitor
from deepflight.onboard.stacker import FrameStacker


def f(v):
    return np.full((84, 84), v, np.uint8)


@pytest.mark.parametrize("camera_hz", [15, 30, 60])
def test_stack_is_four_frames_0_1_s_apart_whatever_the_camera_rate(camera_hz):
    st = FrameStacker()
    for i in range(camera_hz):  # one second of frames, value = capture time in centiseconds
        t = i / camera_hz
        st.push(t, f(int(round(t * 100))))
    obs = st.stack_now()
    t_new = (camera_hz - 1) / camera_hz
    want = [t_new - 0.3, t_new - 0.2, t_new - 0.1, t_new]
    got = [obs[k][0, 0] / 100 for k in range(4)]
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    assert np.allclose(got, want, atol=0.5 / camera_hz + 0.006)
    assert obs[3][0, 0] == int(round(t_new * 100))  # the newest frame drives the decision


def test_first_stack_repeats_the_first_frame_like_the_env():
    st = FrameStacker()
    st.push(5.0, f(7))
    assert [int(x[0, 0]) for x in st.stack_now()] == [7, 7, 7, 7]
    st.push(5.1, f(8))
    assert [int(x[0, 0]) for x in st.stack_now()] == [7, 7, 7, 8]


def test_frames_must_move_forward_in_time():
    st = FrameStacker()
    st.push(1.0, f(1))
    with pytest.raises(ValueError, match="increase"):
        st.push(1.0, f(2))


def monitor(**kw):
    m = SafetyMonitor(Limits(**kw))
    m.heartbeat(0.0)
    m.frame(0.0)
    m.took_control(0.0, 0.0, 0.0)
    return m


def test_stale_frames_hover_until_fresh_frames_return():
    m = monitor()
    assert m.check(0.2, 0, 0).action == FLY
    v = m.check(0.35, 0, 0)
    assert v.action == HOVER and "hover" in v.reason
    m.frame(0.36)
    assert m.check(0.4, 0, 0).action == FLY


def test_link_loss_pauses_and_recovers():
    m = monitor()
    m.frame(3.5)
    assert m.check(3.5, 0, 0).action == PAUSE
    m.heartbeat(3.6)
    assert m.check(3.6, 0, 0).action == FLY


def test_takeover_is_final():
    m = monitor()
    m.mode_left("POSCTL")
    m.heartbeat(1.0)
    m.frame(1.0)
    v = m.check(1.0, 0, 0)
    assert v.action == HAND_BACK and "took over" in v.reason
    assert m.check(2.0, 0, 0).action == HAND_BACK  # never retakes control on its own


def test_flight_time_and_geofence_hand_back():
    m = monitor(max_flight_s=10.0)
    m.heartbeat(10.0), m.frame(10.0)
    assert m.check(10.0, 0, 0).action == HAND_BACK
    g = monitor(geofence_m=20.0)
    assert g.check(0.1, 19.0, 0.0).action == FLY
    v = g.check(0.2, 12.0, 16.0)
    assert v.action == HAND_BACK and "geofence" in v.reason


def test_setpoints_are_clamped_and_limits_validated():
    m = monitor(max_yaw_rate_rad_s=0.5, max_forward_m_s=1.0)
    assert m.clamp(3.0, -2.0) == (1.0, -0.5)
    with pytest.raises(ValueError, match="geofence_m"):
        SafetyMonitor(Limits(geofence_m=-1.0))


def test_vehicle_beyond_its_speed_or_yaw_rate_limit_for_half_a_second_is_handed_back():
    m = monitor(max_forward_m_s=1.0, max_yaw_rate_rad_s=0.8)

    def at(t, speed, rate):
        m.heartbeat(t)
        m.frame(t)
        m.motion(t, speed, rate)
        return m.check(t).action

    assert [at(t, 1.2, 0.0) for t in (0.0, 0.3, 0.6)] == [FLY] * 3  # within the 25 % overshoot allowed
    assert [at(t, 1.0, -1.1) for t in (0.7, 1.0)] == [FLY] * 2  # beyond, any sign, but for 0.3 s only
    assert at(1.1, 1.0, 0.0) == FLY  # back within: the clock restarts
    assert [at(t, 1.4, 0.0) for t in (1.2, 1.5)] == [FLY] * 2
    assert at(1.7, 1.4, 0.0) == HAND_BACK
    v = m.check(1.7)
    assert "beyond its limits" in v.reason and not m.pilot_took_over
    assert m.check(5.0) == v  # final


def test_any_message_from_the_autopilot_keeps_the_link_alive():
    m = monitor()
    for t in np.arange(0.1, 5.0, 0.1):  # telemetry, no heartbeat: a lossy radio that carries most of it
        m.heard(t)
        m.frame(t)
        assert m.check(t, 0, 0).action == FLY
    m.frame(8.2)
    v = m.check(8.2, 0, 0)
    assert v.action == PAUSE and "nothing from the autopilot" in v.reason and "link lost" in v.reason


def test_a_frozen_image_while_moving_hovers_until_an_image_differs():
    m = monitor()
    t = 0.0
    for i in range(20):  # real frames, moving
        t = 0.1 + i / 30
        m.heard(t), m.motion(t, 1.0, 0.0), m.frame(t, t, same_image=False)
    assert m.check(t, 0, 0).action == FLY
    verdicts = []
    for i in range(30):  # one picture under new capture times, for 1 s
        t += 1 / 30
        m.heard(t), m.motion(t, 1.0, 0.0), m.frame(t, t, same_image=True)
        verdicts.append(m.check(t, 0, 0))
    first = next(i for i, v in enumerate(verdicts) if v.action == HOVER)
    assert 14 <= first <= 16 and "camera frozen" in verdicts[first].reason  # 0.5 s of capture time
    for i in range(10):  # hovering: stopped, and still the same picture: still frozen
        t += 1 / 30
        m.heard(t), m.motion(t, 0.0, 0.0), m.frame(t, t, same_image=True)
        assert m.check(t, 0, 0).action == HOVER
    m.frame(t, t + 1 / 30, same_image=False)
    assert m.check(t, 0, 0).action == FLY


def test_a_still_picture_of_a_still_vehicle_is_not_a_frozen_camera():
    m = monitor()
    for i in range(60):
        t = 0.1 + i / 30
        m.heard(t), m.motion(t, 0.1, 0.02), m.frame(t, t, same_image=True)  # hovering
        assert m.check(t, 0, 0).action == FLY
    for i in range(60):  # fast, but the telemetry saying so is old: no evidence it moves
        t = 2.1 + i / 30
        m.heard(t), m.motion(t, 1.0, 0.0, fresh=False), m.frame(t, t, same_image=True)
        assert m.check(t, 0, 0).action == FLY
