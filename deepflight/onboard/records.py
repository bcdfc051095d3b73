"""What the runner streams and what it writes to its flight log, as small frozen types.

:class:`Command` is the setpoint being streamed between decisions. Each log line of a kind
the ground tools read is a record type with named fields: ``record.as_json()`` gives its
JSON-lines form (``type`` first, then the runner clock's ``t_s``), ``Type.from_json(line)``
reads it back and names the fields a line of another version lacks. ``ground/flightlog.py``
reads decisions through :class:`DecisionRecord`, so the writer and the reader cannot drift
apart. Python 3.6 compatible.
"""
import math
from typing import NamedTuple, Optional


class Command(NamedTuple):
    """The setpoint the runner streams until the next decision."""

    forward_m_s: float
    yaw_rate_rad_s: float  # FLU: > 0 counter-clockwise seen from above
    frame_t_s: Optional[float]  # capture time of the frame it was chosen on (None: not chosen on a frame)


def _as_json(kind, record, drop_none=()):
    out = {"type": kind}
    out.update((k, v) for k, v in record._asdict().items() if not (v is None and k in drop_none))
    return out


def _from_json(cls, kind, line):
    if line.get("type") != kind:
        raise ValueError("not a %s record: %r" % (kind, line.get("type")))
    missing = [f for f in cls._fields if f not in line and f not in cls._field_defaults]
    if missing:
        raise ValueError("a %s record lacks %s" % (kind, ", ".join(missing)))
    return cls(**{f: line[f] for f in cls._fields if f in line})


class DecisionRecord(NamedTuple):
    """One decision: the frame it was taken on (capture time, sequence number), the action and the
    setpoint sent, the latency from the frame's arrival to the setpoint, the inference time, and
    where ``--record-frames`` kept the policy frame (None: not kept, and not written), and on a
mission the item flown toward and its distance (None: no mission, not written). The runner
    writes every field; a reader needs the first four (older logs may lack the others)."""

    t_s: float
    frame_t_s: float
    action: int
    yaw_rate_rad_s: float
    seq: Optional[int] = None
    forward_m_s: float = math.nan
    latency_ms: float = math.nan
    infer_ms: float = math.nan
    frame_index: Optional[int] = None
    mission_seq: Optional[int] = None  # flying a mission: the item flown toward (None: no mission, not written)
    target_m: Optional[float] = None  # and its distance, m

    def as_json(self):
        return _as_json("decision", self, drop_none=("frame_index", "mission_seq", "target_m"))

    @classmethod
    def from_json(cls, line):
        return _from_json(cls, "decision", line)


class SafetyRecord(NamedTuple):
    """A change of the safety monitor's verdict (``onboard/safety.py``): its action and why."""

    t_s: float
    action: str
    reason: str

    def as_json(self):
        return _as_json("safety", self)

    @classmethod
    def from_json(cls, line):
        return _from_json(cls, "safety", line)
