"""The UDP ports of SPEC §4, as PX4 SITL numbers them: one home for the vehicle, the runner, the
view and the camera stream. Python 3.6 (the runner imports it on the Jetson)."""

OFFBOARD_API_PORT = 14540  # where the vehicle sends telemetry for the offboard API (MAVSDK, the runner)
GROUND_STATION_PORT = 14550  # where it sends ground stations theirs (QGroundControl, `deepflight view`)
VEHICLE_PORT = 14580  # the port PX4 SITL's offboard link binds on the vehicle's side
CAMERA_PORT = 5600  # the simulator's frame stream to the runner
VIEW_CAMERA_PORT = 5601  # a second copy of the stream for `deepflight view` (one reader per UDP port)
SCAN_PORT = 5602  # the laser's scan stream (`sitl --sensor laser`), the camera stream's format on a port of its own
