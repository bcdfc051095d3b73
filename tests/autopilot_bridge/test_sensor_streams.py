"""What the vehicle streams of each sensor (issue 29, part 4): depth images (DEPTH16, mm) on
the camera stream and scans (SCAN16, mm per beam) on their own, each decoding to exactly the
env's observation of the same seed and pose; and OBSTACLE_DISTANCE's 72 sectors of the scan."""
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from deepflight.autopilot_bridge.protocol.obstacles import SECTORS, UNKNOWN, sector_distances_cm, sector_of_beams
from deepflight.autopilot_bridge.sitl import Sitl, SitlConfig
from deepflight.common.sensors import LASER_BEAMS, depth_frame_from_mm, scan_from_mm
from deepflight.link.camera_stream import DEPTH16, SCAN16, CameraStreamReader
from deepflight.sim.config import EnvConfig, LaserConfig
from deepflight.sim.env import ForestEnv
from deepflight.sim.laser import beam_angles

SEED = 1000031


@pytest.mark.parametrize("sensor,looks", [("depth", "plain"), ("laser", "randomized")])
def test_the_vehicles_sensor_stream_decodes_to_the_envs_observation(sensor, looks):
    fmt, size = (DEPTH16, (84, 84)) if sensor == "depth" else (SCAN16, (LASER_BEAMS, 1))
    reader = CameraStreamReader(0, size=size, formats=(fmt,))
    mav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav.bind(("127.0.0.1", 0))
    mav.settimeout(2.0)
    env_cfg = EnvConfig(sensor=sensor, looks=looks)
    target = (("127.0.0.1", reader.port),)
    sitl = Sitl(SitlConfig(env=env_cfg, seed=SEED, lockstep=True, in_flight=True, camera_rate_hz=10.0,
                           listen_host="127.0.0.1", listen_port=0, targets=(("127.0.0.1", mav.getsockname()[1]),),
                           camera_targets=target, scan_targets=target))
    env = ForestEnv(env_cfg)
    try:
        frame = reader.read(2.0)
        obs, _ = env.reset(seed=SEED)
        assert frame is not None and frame.image.dtype == np.uint16 and frame.sim_time_us == 0
        decoded = depth_frame_from_mm(frame.image) if sensor == "depth" else scan_from_mm(frame.image)
        assert np.array_equal(decoded, obs[-1])  # the same render, error model and noise draw
        if sensor == "depth":
            assert (frame.image == 0).any() and frame.image.max() <= 12000  # holes and the sky; mm (noise at 10 m)
            return
        parser = mavlink.MAVLink(None)
        found = None
        while found is None:  # the telemetry's first burst, then the scan's OBSTACLE_DISTANCE
            for msg in parser.parse_buffer(mav.recv(65536)) or []:
                if msg.get_type() == "OBSTACLE_DISTANCE":
                    found = msg
        assert found.frame == mavlink.MAV_FRAME_BODY_FRD and found.increment_f == 5.0 and found.time_usec == 0
        assert list(found.distances) == sector_distances_cm(frame.image[0], sector_of_beams(
            beam_angles(env_cfg.laser)), 30.0)
    finally:
        sitl.close()
        env.close()
        reader.close()
        mav.close()


def test_obstacle_distance_keeps_the_nearest_range_of_each_sector():
    sectors = sector_of_beams(beam_angles(LaserConfig()))
    assert sectors[LASER_BEAMS // 2] == 0  # the middle beam looks ahead: sector 0
    assert sectors[0] == 27 and sectors[-1] == 45  # the first beam -135 deg (right): FRD +135; the last FRD 225
    scan = np.full(LASER_BEAMS, 30000, np.uint16)  # nothing within the range
    scan[LASER_BEAMS // 2 + 4] = 1234  # a tree 1 deg left of ahead
    cm = sector_distances_cm(scan, sectors, 30.0)
    assert len(cm) == SECTORS and cm[0] == 123
    assert cm[1] == 3001 and cm[71] == 3001  # seen and free: max_distance + 1
    assert cm[36] == UNKNOWN  # behind: the 270 deg scan does not cover it
