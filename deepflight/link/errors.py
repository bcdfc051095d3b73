"""The link's errors: one for a link that cannot fly, one for a refused command."""
from deepflight.link.mav import M
RESULT_NAMES = {M.MAV_RESULT_ACCEPTED: "ACCEPTED", M.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
                M.MAV_RESULT_DENIED: "DENIED", M.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
                M.MAV_RESULT_FAILED: "FAILED", M.MAV_RESULT_IN_PROGRESS: "IN_PROGRESS"}


class LinkError(RuntimeError):
    """No autopilot on the link, a wait that timed out, or a command it refused."""


class CommandError(LinkError):
    """A command the autopilot did not accept, MAVSDK's way (``ActionError(result, "arm()")``):
    ``call`` names the call, ``result`` is the MAV_RESULT it answered (None: no answer at all).
    Every command of the link raises it; none returns a result to test."""

    def __init__(self, call, result):
        self.call, self.result = call, result
        said = "no answer" if result is None else "result %s (%s)" % (result, RESULT_NAMES.get(result, "MAV_RESULT"))
        LinkError.__init__(self, "%s: %s" % (call, said))


class SigningMismatch(LinkError):
    """The autopilot signs its messages (SPEC §5) and this end has no key: whatever it sent would
    be dropped, so it must not try to fly."""


class MissionError(LinkError):
    """A mission transfer the vehicle ended with a MISSION_ACK other than ACCEPTED: ``call``
    names the call, ``result`` is the MAV_MISSION_RESULT it answered."""

    def __init__(self, call, result):
        self.call, self.result = call, result
        entry = M.enums["MAV_MISSION_RESULT"].get(result)
        LinkError.__init__(self, "%s: the vehicle answered MISSION_ACK %s (%s)"
                           % (call, result, entry.name if entry is not None else "MAV_MISSION_RESULT"))
