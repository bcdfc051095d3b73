"""The runner sees what the environment sees: preprocessing parity, camera sources, backends."""
import subprocess
import sys

import cv2
import numpy as np
import pytest

from deepflight.link.camera_stream import CameraStreamWriter
from deepflight.common.clock import SimClock
from deepflight.onboard.camera import SimStreamCamera, VideoCaptureCamera, open_camera
from deepflight.onboard.inference import ModelRefused, Policy, resolve
from deepflight.onboard.runner import Runner, RunnerConfig, yaw_rate_of
from runner_helpers import ROOT


class _NoLink:
    url = "none"

    def fileno(self):
        return None


def _runner_for(camera):
    return Runner(policy=None, camera=camera, link=_NoLink(), clock=SimClock(), config=RunnerConfig())


def _recv(runner, timeout_s=2.0):
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        f = runner._take_frame()
        if f is not None:
            return f
        time.sleep(0.001)
    raise AssertionError("no frame arrived")


@pytest.mark.parametrize("camera_hz", [10, 30])
def test_env_and_runner_build_byte_identical_stacks(camera_hz):
    """The env's renders, sent over the sim stream (with extra frames between them at 30 Hz),
    preprocessed and stacked by the runner, equal the env's observations byte for byte."""
    from deepflight.sim.env import ForestEnv

    env = ForestEnv()
    obs, _ = env.reset(seed=3)
    renders, observations = [env._last_rgb.copy()], [obs]
    for a in [4, 8, 8, 0, 2, 6, 4, 4, 1]:
        obs, *_ = env.step(a)
        renders.append(env._last_rgb.copy())
        observations.append(obs)
    env.close()
    cam = SimStreamCamera(SimClock(), port=0, host="127.0.0.1")
    writer = CameraStreamWriter((("127.0.0.1", cam.reader.port),))
    runner = _runner_for(cam)
    rng = np.random.default_rng(0)
    try:
        for k, rgb in enumerate(renders):
            t_us = 1_000_000 + k * 100_000
            writer.send(t_us, t_us, rgb)
            _recv(runner)
            assert runner._decision_due(t_us * 1e-6)
            got = runner.stacker.stack_now()
            assert got.dtype == np.uint8 and got.tobytes() == observations[k].tobytes(), "step %d" % k
            for j in range(1, camera_hz // 10):  # frames between decisions: not decision times
                t_mid = t_us + j * 100_000 * 10 // camera_hz
                writer.send(t_mid, t_mid, rng.integers(0, 256, rgb.shape, dtype=np.uint8))
                f = _recv(runner)
                assert not runner._decision_due(f.t_s)
    finally:
        writer.close()
        cam.close()


def test_video_file_camera_source(tmp_path):
    path = str(tmp_path / "clip.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (160, 120))
    assert w.isOpened()
    for i in range(12):
        bgr = np.zeros((120, 160, 3), np.uint8)
        bgr[:, :, 2] = 20 * i  # red ramps up frame by frame
        w.write(bgr)
    w.release()
    clock = SimClock()
    cam = open_camera(path, clock)
    assert isinstance(cam, VideoCaptureCamera) and cam.is_file and cam.fps == pytest.approx(15.0)
    frames = []
    while not cam.ended:
        f = cam.read_latest()
        if f is None:
            if cam.ended:
                break
            assert clock.now_s() < cam.next_due_s()  # paced at the file's frame rate
            clock.advance(cam.next_due_s() - clock.now_s())
            continue
        frames.append(f)
    cam.close()
    assert len(frames) == 12
    assert [f.t_s for f in frames] == pytest.approx([i / 15.0 for i in range(12)])
    assert frames[0].image.shape == (120, 160, 3)
    reds = [int(f.image[..., 0].mean()) for f in frames]  # RGB order: red is channel 0
    assert all(abs(r - 20 * i) <= 4 for i, r in enumerate(reds)), reds
    assert int(frames[-1].image[..., 2].mean()) <= 4
    # Through the runner: preprocessed and stacked at the policy rate.
    cam = VideoCaptureCamera(SimClock(), path, realtime=False)
    runner = _runner_for(cam)
    while not cam.ended:
        runner._take_frame()
    assert runner.frames == 12 and runner.stacker.stack_now().shape == (4, 84, 84)


def test_live_source_grabber_keeps_only_the_newest_frame(tmp_path):
    """A live source (here the same kind of file, read as if it were a device) is read by a
    thread: the loop gets the newest frame, with the grab time as capture time, never a backlog."""
    import time

    path = str(tmp_path / "live.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for i in range(30):
        w.write(np.full((48, 64, 3), 8 * i, np.uint8))
    w.release()
    from deepflight.common.clock import MonotonicClock

    cam = VideoCaptureCamera(MonotonicClock(), path, live=True)
    deadline = time.monotonic() + 5
    while not cam.ended and time.monotonic() < deadline:
        time.sleep(0.01)
    f = cam.read_latest()
    assert cam.ended and f is not None and f.seq == 29  # the newest of the 30, the rest dropped
    assert abs(int(f.image.mean()) - 8 * 29) <= 4
    assert cam.read_latest() is None  # nothing new since
    cam.close()


def test_camera_sources_that_cannot_open_are_errors(tmp_path):
    with pytest.raises(IOError, match="cannot open"):
        open_camera(str(tmp_path / "nothing.mp4"), SimClock())
    with pytest.raises(ValueError, match="udp:PORT"):
        open_camera("udp:abc", SimClock())


def test_backends_agree_and_siblings_resolve(models):
    frames = np.random.default_rng(1).integers(0, 256, (8, 4, 84, 84), dtype=np.uint8)
    ts = Policy(str(models / "dqn.ts"), "ts")
    onnx = Policy(str(models / "dqn.ts"), "onnx")
    int8 = Policy(str(models / "dqn.ts"), "int8")
    assert onnx.path.endswith("dqn.onnx") and int8.path.endswith("dqn_int8.ts") and ts.format == "ts"
    assert int8.engine == ("qnnpack" if "qnnpack" in __import__("torch").backends.quantized.supported_engines
                           else int8.engine)
    for obs in frames:
        np.testing.assert_allclose(ts.q_values(obs), onnx.q_values(obs), rtol=1e-4, atol=1e-4)
        assert int8.q_values(obs).shape == (9,)
    assert resolve(str(models / "dqn_int8.ts"), "auto") == (str(models / "dqn_int8.ts"), "int8")
    assert resolve(str(models / "dqn.onnx"), "auto")[1] == "onnx"
    with pytest.raises(ModelRefused, match="unknown backend"):
        resolve(str(models / "dqn.ts"), "tensorrt")


def test_actions_map_to_the_papers_yaw_rates_in_the_runner_as_in_the_env():
    from deepflight.sim.config import EnvConfig

    env = EnvConfig()
    assert env.n_actions == 9
    assert [round(yaw_rate_of(a), 6) for a in range(9)] == [-0.8, -0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6, 0.8]
    assert [yaw_rate_of(a) for a in range(env.n_actions)] == [env.yaw_rate_of(a) for a in range(env.n_actions)]


def test_runner_import_chain_has_no_simulator_trainer_or_mavsdk():
    code = ("import sys; import deepflight.cli, deepflight.cli.onboard.fly, deepflight.onboard.runner, "
            "deepflight.onboard.inference, deepflight.onboard.camera, deepflight.link.client, "
            "deepflight.common.clock; "
            "bad = [m for m in ('pybullet', 'gymnasium', 'mavsdk', 'deepflight.policy', 'deepflight.policy.train', "
            "'deepflight.sim', 'matplotlib') if m in sys.modules]; "
            "print('\\n'.join(sorted(m for m in sys.modules if m.startswith('deepflight')))); "
            "sys.exit('imported: %s' % bad if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(ROOT))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "deepflight.link.client" in res.stdout.split()


def test_a_video_rendered_in_unseen_looks_reaches_the_policy_as_the_envs_frames(tmp_path, shipped_model):
    """The real-video path (issue 26): a 640x480 clip of an env episode in `unseen` looks,
    written with OpenCV (MJPG, as a USB camera delivers it), read by the runner's VideoCapture
    source and preprocessed as a real camera's frames are (BGR -> RGB, 640x480 -> 84x84 gray,
    INTER_AREA). The stacks the runner builds are the env's observations but for the codec's
    error, and the shipped network decides the same on them."""
    from dataclasses import replace

    from deepflight.policy.baselines import make_policy
    from deepflight.sim.config import CameraConfig, EnvConfig
    from deepflight.sim.env import ForestEnv

    config = EnvConfig(looks="unseen", camera=replace(CameraConfig(), width_px=640, height_px=480))
    env = ForestEnv(config)
    policy = make_policy(str(shipped_model))
    obs, _ = env.reset(seed=1000007)
    policy.reset(1000007)
    renders, observations = [env._last_rgb.copy()], [obs]
    for _ in range(40):
        obs, _, term, trunc, _ = env.step(policy.act(obs))
        renders.append(env._last_rgb.copy())
        observations.append(obs)
        if term or trunc:
            break
    env.close()
    assert renders[0].shape == (480, 640, 3)
    path = str(tmp_path / "unseen.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    assert w.isOpened()
    for rgb in renders:
        w.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    w.release()
    cam = VideoCaptureCamera(SimClock(), path, realtime=False)
    runner = _runner_for(cam)
    stacks = []
    while True:
        f = runner._take_frame()
        if f is None:
            break
        assert runner._decision_due(f.t_s)  # 10 fps: every frame is a decision's
        stacks.append(runner.stacker.stack_now())
    cam.close()
    assert len(stacks) == len(observations)
    errors = [np.abs(s.astype(int) - o.astype(int)) for s, o in zip(stacks, observations)]
    assert max(e.mean() for e in errors) < 1.5 and max(np.percentile(e, 99) for e in errors) <= 8
    agree = np.mean([policy.act(s) == policy.act(o) for s, o in zip(stacks, observations)])
    assert agree >= 0.9, agree
