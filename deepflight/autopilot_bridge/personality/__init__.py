"""The autopilot personalities: one type per autopilot the simulated vehicle passes for."""
from deepflight.autopilot_bridge.personality.arducopter import ArduCopter
from deepflight.autopilot_bridge.personality.base import Limits, Personality, Transition
from deepflight.autopilot_bridge.personality.px4 import PX4

PERSONALITIES = {cls.NAME: cls for cls in (PX4, ArduCopter)}


def personality_for(name: str) -> Personality:
    """The personality that the --autopilot word ``name`` ("px4" or "ardupilot") names."""
    try:
        return PERSONALITIES[name]()
    except KeyError:
        raise ValueError(f"autopilot={name!r}: use one of {', '.join(repr(n) for n in PERSONALITIES)}") from None


__all__ = ["ArduCopter", "Limits", "PERSONALITIES", "PX4", "Personality", "Transition", "personality_for"]
