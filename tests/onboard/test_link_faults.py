"""The runner and the vehicle over an impaired MAVLink link (issue 30): a seeded relay
(deepflight/harness/relay.py) between them drops, delays, duplicates and reorders datagrams,
each direction on its own, and blacks the link out.

The promise, and what these tests hold it to: while the link carries anything, the runner
keeps flying (liveness is any message from the autopilot, not its 1 Hz heartbeat: onboard/
safety.py); a stale setpoint (duplicated or overtaken) is dropped by the vehicle, never flown;
a blackout brings the aircraft to a hold by the vehicle's own offboard-loss failsafe (PX4:
Hold after COM_OF_LOSS_T; ArduCopter: GUIDED stops after GUID_TIMEOUT), and when the link
returns the flight goes on (ArduCopter, still GUIDED) or ends cleanly (PX4, in Hold: the
runner never retakes it). Real time promises rates and verdicts, not outcomes: nothing here
asserts where the aircraft went.
"""
import time

import pytest

from runner_helpers import states

pytestmark = pytest.mark.slow

# (what, wall seconds, impairment of both directions): the figures in docs/onboard.md "Faults"
PHASES = (
    ("loss 1 %", 1.5, dict(loss=0.01)),
    ("loss 5 %", 1.5, dict(loss=0.05)),
    ("loss 20 %, delay 40 +- 20 ms", 1.5, dict(loss=0.2, delay_s=0.04, jitter_s=0.02)),
    ("loss 50 %", 1.5, dict(loss=0.5)),
    ("delay 50 +- 20 ms", 1.0, dict(delay_s=0.05, jitter_s=0.02)),
    ("delay 150 +- 50 ms", 1.5, dict(delay_s=0.15, jitter_s=0.05)),
    ("duplication 20 %, reordering 20 %", 1.5, dict(duplicate=0.2, reorder=0.2)),
)
CLEAN = dict(loss=0.0, delay_s=0.0, jitter_s=0.0, duplicate=0.0, reorder=0.0)


def _stats_delta(a, b):
    return {d: {k: b[d][k] - a[d][k] for k in b[d]} for d in b}


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_runner_flies_on_through_loss_delay_duplication_and_reordering(flight, models, tmp_path, autopilot):
    total = sum(p[1] for p in PHASES)
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "%.1f" % (total + 1.0),
               autopilot=autopilot, relay=True, seed=30)
    f.wait_in_control()
    figures = []
    for what, seconds, imp in PHASES:
        f.relay.set_impairment(**dict(CLEAN, **imp))
        before = f.relay.stats
        time.sleep(seconds)
        d = _stats_delta(before, f.relay.stats)
        figures.append((what, d))
        print("%-36s down %4d/%4d up %4d/%4d dup %3d reord %3d" % (
            what, d["forward"]["delivered"], d["forward"]["received"], d["back"]["delivered"],
            d["back"]["received"], d["back"]["duplicated"], d["back"]["reordered"]))
    f.relay.set_impairment(**CLEAN)
    rc, err = f.wait_runner(30)
    assert rc == 0, err
    log = f.log()
    verdicts = [(r["action"], r["reason"]) for r in log if r["type"] == "safety"]
    assert [a for a, _ in verdicts] == ["fly"], verdicts  # never paused, hovered or handed back
    assert log[-1]["reason"].startswith("flight duration")
    assert log[-1]["decision_rate_camera_hz"] == pytest.approx(10.0, abs=0.5)
    vlog = f.vlog()
    stale = [r for r in vlog if r["type"] == "stale_setpoint"]
    assert stale, "duplicated and overtaken setpoints reached the vehicle and none was dropped"
    assert all(r["stamp_ms"] < r["newest_ms"] for r in stale)
    flown = [s for s in states(vlog) if s["armed"] and s["pose"]["z"] > 1.5]
    modes = [s["mode"] for s in flown]
    command_mode = "OFFBOARD" if autopilot == "px4" else "GUIDED"
    # in the command mode from taking control to the runner's own hold at the end: no failsafe
    i = modes.index(command_mode)
    last = len(modes) - 1 - modes[::-1].index(command_mode)
    assert set(modes[i:last + 1]) == {command_mode}, sorted(set(modes[i:last + 1]))
    assert not any(r["type"] == "statustext" and "Failsafe" in r.get("text", "") for r in vlog)
    print("stale setpoints dropped by the vehicle: %d" % len(stale))


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_3_s_blackout_holds_the_aircraft_then_the_flight_recovers_or_ends_cleanly(flight, models, tmp_path,
                                                                                    autopilot):
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "8", autopilot=autopilot,
               relay=True, seed=31)
    f.wait_in_control()
    time.sleep(1.0)
    f.relay.blackout(3.0)
    time.sleep(3.0)
    after = f.relay.stats
    rc, err = f.wait_runner(30)
    assert rc == 0, err
    back = _stats_delta(after, f.relay.stats)
    assert back["forward"]["delivered"] > 0 and back["back"]["delivered"] > 0  # the link came back
    log = f.log()
    vlog = f.vlog()
    vst = states(vlog)
    if autopilot == "px4":
        # the vehicle's failsafe held it, and the runner, seeing Hold, let go for good
        assert any(r["type"] == "statustext" and "Failsafe" in r["text"] for r in vlog)
        t_off = next(s["t_s"] for s in vst if s["mode"] == "OFFBOARD")
        t_hold = next(s["t_s"] for s in vst if s["mode"] == "AUTO.LOITER" and s["t_s"] > t_off)
        last_sp = max(s["setpoint"]["t_s"] for s in vst if s["mode"] == "OFFBOARD" and s["setpoint"]
                      and "yaw_rate_rad_s" in s["setpoint"])
        print("PX4: Hold %.2f s of vehicle time after the last setpoint taken" % (t_hold - last_sp))
        assert 0.9 <= t_hold - last_sp <= 1.5  # COM_OF_LOSS_T 1.0 s, on the state log's 0.1 s grid
        assert "AUTO.LOITER" in log[-1]["reason"]
        assert all(s["mode"] != "OFFBOARD" for s in vst if s["t_s"] > t_hold)  # never retaken
    else:
        # still GUIDED: the runner flies on once the link is back, to the end of its flight
        assert log[-1]["reason"].startswith("flight duration")
        guided = [s for s in vst if s["mode"] == "GUIDED" and s["setpoint"] and s["setpoint"].get("velocity")]
        assert guided and guided[-1]["setpoint"]["velocity"][0] == pytest.approx(1.0)  # the policy's 1 m/s
        assert "commanded hold (LOITER): accepted" in err
    print("\n%s: verdicts %s" % (autopilot, [(r["t_s"], r["action"], r["reason"]) for r in log if r["type"] == "safety"]))
