"""``deepflight replay``: a flight video (or one still) from a flight's logs."""
import argparse
import math
import os
import sys


def _positive(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return v


def configure(parser):
    parser.add_argument("logs", nargs="+", metavar="LOG",
                        help="the vehicle's run log (sitl --log) and, for the policy's frames and decisions, the "
                             "runner's log (fly --log, flown with --record-frames DIR), in any order")
    parser.add_argument("-o", "--out", default="flight.mp4", metavar="OUT",
                        help="the video (.mp4, default flight.mp4), or with .png/.jpg one still (see --at)")
    parser.add_argument("--at", type=float, default=None, metavar="SECONDS",
                        help="for a still: the frame this many seconds after the log's first state (default: the last)")
    parser.add_argument("--obstacles", metavar="FILE.json",
                        help="the scene file sitl flew (sitl --obstacles), for a log whose scene record does not "
                             "list its cylinders")
    parser.add_argument("--frames", metavar="DIR", help="the recorded policy frames (fly --record-frames DIR), when "
                        "they moved since the flight (default: the folder the runner's log names)")
    parser.add_argument("--fps", type=_positive, default=10.0,
                        help="playback frames per second; each frame is 0.1 s of vehicle time (default 10: real time)")
    parser.add_argument("--map-span", type=_positive, default=30.0, metavar="M",
                        help="width of the map around the vehicle, metres (default 30)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args):
    def error(text):
        print(f"deepflight replay: error: {text}", file=sys.stderr)
        return 2

    from deepflight.ground.flightlog import LogError, load_flight
    from deepflight.ground.replay import FlightRenderer, VideoError, write_still, write_video

    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".mp4", ".png", ".jpg", ".jpeg"):
        return error(f"-o {args.out}: the video is .mp4, a still .png or .jpg")
    if args.at is not None and ext == ".mp4":
        return error("--at picks a still: give -o OUT.png")
    folder = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(folder):
        return error(f"-o {args.out}: no folder {folder}")
    try:
        flight = load_flight(args.logs, args.obstacles, args.frames)
        renderer = FlightRenderer(flight, args.map_span)
    except (LogError, ValueError) as e:
        return error(str(e))
    try:
        if ext == ".mp4":
            n = write_video(renderer, args.out, args.fps, progress=not args.no_progress)
            what = f"{n} frames, {renderer.t1 - renderer.t0:.1f} s of vehicle time"
        else:
            what = f"the frame at {write_still(renderer, args.out, args.at):.1f} s"
    except VideoError as e:
        return error(str(e))
    frames = "policy frames" if flight.frames is not None else flight.frames_note
    print(f"deepflight replay: wrote {args.out} ({what}; {frames})")
    return 0
