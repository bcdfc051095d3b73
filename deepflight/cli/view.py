"""``deepflight view``: a live page of a flight in the browser, listening as a ground station."""
import sys

from deepflight.cli.options import add_forest_option
from deepflight.common.ports import GROUND_STATION_PORT, VIEW_CAMERA_PORT

DEFAULT_MAVLINK = "udpin:127.0.0.1:%d" % GROUND_STATION_PORT  # where the vehicle sends ground stations their telemetry (SPEC §4)
DEFAULT_CAMERA = "udp:%d" % VIEW_CAMERA_PORT  # beside the runner's 5600: a second stream (sitl --camera-target twice)
DEFAULT_PORT = 8080


def _port(text):
    """The page's port from ``--port`` (checked in main, so a bad one is one line, exit 2)."""
    if not text.isdigit() or not 0 <= int(text) <= 65535:
        raise ValueError(f"--port {text}: expected a port number in 0..65535 (0: any free port)")
    return int(text)


def configure(parser):
    parser.add_argument("--mavlink", default=DEFAULT_MAVLINK, metavar="URL",
                        help=f"where to hear the vehicle's telemetry: udpin:HOST:PORT where it sends (sitl --target; "
                             f"default {DEFAULT_MAVLINK}, a ground station's port), tcp:HOST:PORT or "
                             "serial:DEVICE:BAUD; nothing is ever sent")
    parser.add_argument("--camera", default=DEFAULT_CAMERA, metavar="SOURCE",
                        help=f"the frame stream, udp:[HOST:]PORT (default {DEFAULT_CAMERA}: not the runner's 5600; "
                             "have sitl send to both with --camera-target twice), anything OpenCV opens, or off")
    parser.add_argument("--camera-size", default="84x84", metavar="WxH",
                        help="the frame size a udp: stream carries (default 84x84)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="the page's address (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", default=str(DEFAULT_PORT), help=f"the page's port (default {DEFAULT_PORT}; 0: any free one)")
    g = parser.add_argument_group("the cylinders on the map (default: none; the view hears no scene)")
    g.add_argument("--obstacles", metavar="FILE.json", help="the scene file sitl flies (sitl --obstacles)")
    g.add_argument("--seed", type=int, help="the forest sitl --seed S builds (with --forest)")
    add_forest_option(g)
    parser.add_argument("--mission", metavar="FILE.plan",
                        help="draw this mission's waypoints and legs (a QGroundControl plan file, as `deepflight "
                             "demo --mission` keeps beside its logs): the view sends nothing, so it cannot download "
                             "the mission; it places the waypoints with the vehicle's HOME_POSITION and fills the "
                             "item its MISSION_CURRENT names")
    parser.add_argument("--map-span", type=float, default=30.0, metavar="M",
                        help="width of the map around the vehicle, metres (default 30)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: Ctrl-C)")


def _check_mavlink(url):
    scheme = url.split(":", 1)[0]
    if scheme == "udpout":
        raise ValueError(f"--mavlink {url}: udpout needs this end to speak first, and the view sends nothing: "
                         "listen with udpin:HOST:PORT where the vehicle sends (sitl --target HOST:PORT)")
    if scheme not in ("udpin", "udp", "tcp", "serial"):
        raise ValueError(f"--mavlink {url}: expected udpin:HOST:PORT, tcp:HOST:PORT or serial:DEVICE:BAUD")


def _forest(args):
    from deepflight.ground.flightlog import forest_of_file, forest_of_scene

    if args.obstacles and args.seed is not None:
        raise ValueError("--obstacles and --seed: give one (a scene file, or a forest and its seed)")
    if args.obstacles:
        return forest_of_file(args.obstacles)  # LogError, a ValueError: one line
    if args.seed is not None:
        if args.seed < 0:
            raise ValueError(f"--seed {args.seed}: must be >= 0")
        return forest_of_scene({"forest": args.forest, "seed": args.seed})
    if args.forest:
        raise ValueError("--forest needs --seed S (the forest sitl --seed S builds)")
    return None


def main(args):
    import signal
    import threading

    def error(text):
        print(f"deepflight view: error: {text}", file=sys.stderr)
        return 2

    from deepflight.link.camera_stream import parse_size
    from deepflight.link.client import VehicleClient
    from deepflight.common.clock import MonotonicClock
    from deepflight.ground.view import Listener, LiveState, LiveView, make_server
    from deepflight.onboard.camera import open_camera

    try:
        port = _port(args.port)
        _check_mavlink(args.mavlink)
        size = parse_size(args.camera_size)
        forest = _forest(args)
        plan = None
        if args.mission:
            from deepflight.ground.planfile import read_plan

            plan = read_plan(args.mission)  # ValueError, one line naming the file
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration {args.duration:g}: must be a positive number of seconds")
    except ValueError as e:
        return error(str(e))
    clock = MonotonicClock()
    state = LiveState()
    try:
        view = LiveView(state, forest, args.map_span, {"mavlink": args.mavlink, "camera": args.camera}, plan)
        server = make_server(view, args.host, port)
    except ValueError as e:  # the map span
        return error(f"--map-span: {e}")
    except OSError as e:
        return error(f"cannot serve the page on {args.host}:{port} ({e.strerror or e})")
    camera = None
    try:
        if args.camera != "off":
            camera = open_camera(args.camera, clock, size)
    except OSError as e:
        server.server_close()
        if args.camera.startswith("udp:") and "in use" in str(e.strerror or e):
            return error(f"--camera {args.camera}: the port is taken (by the runner?). A UDP port has one reader: "
                         "have sitl send a second stream (sitl --camera-target 127.0.0.1:5600 --camera-target "
                         "127.0.0.1:5601) and give the view --camera udp:5601")
        return error(f"--camera {args.camera}: {e.strerror or e}")
    except ValueError as e:
        server.server_close()
        return error(str(e))
    try:
        client = VehicleClient(args.mavlink, clock, source_system=255, listen_only=True)
    except (OSError, ValueError) as e:
        server.server_close()
        if camera is not None:
            camera.close()
        return error(f"--mavlink {args.mavlink}: cannot listen there ({getattr(e, 'strerror', None) or e}); "
                     "a ground station holds it? have sitl send to another port too (--target 127.0.0.1:14551) "
                     "and listen there")
    listener = Listener(client, camera, state, clock)
    listener.start()
    host, port = server.server_address[:2]
    print(f"deepflight view: http://{host}:{port}/ (telemetry {args.mavlink}, camera {args.camera}; "
          "sends nothing to the vehicle)", flush=True)
    done = threading.Event()

    def _stop(signum, frame):
        done.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    serving = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2}, daemon=True)
    serving.start()
    try:
        done.wait(args.duration)
    finally:
        server.shutdown()
        server.server_close()
        listener.stop()
        client.close()
        if camera is not None:
            camera.close()
    return 0
