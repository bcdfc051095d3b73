"""MAVLink 2 message signing for both ends of the link (SPEC §5), on pymavlink's implementation.

The secret is 32 bytes, kept in a file as 64 hexadecimal characters and readable by its owner
only; :func:`load_key` refuses anything else with one line that names the file and never
shows its content. :class:`LinkSigning` is one end's signing: a single pymavlink signing
state (``MAVLink.signing``: secret key, link id, outgoing timestamp, the newest timestamp
accepted from each (link id, system, component) stream) shared by that end's encoder and every
parser it decodes with, so a message replayed from another address is still a replay. With
it every outgoing MAVLink 2 message is signed, and pymavlink's decoder rejects every incoming
one that is unsigned (MAVLink 1 included), signed with another key, or not newer than the
last accepted from its stream; this class only counts what was dropped and why.

Two guards around pymavlink's ``check_signature``: it records a stream's timestamp *before* it
checks the signature, so one forged message with a far-future timestamp would make every
genuine message of that stream look like a replay; the guard restores the stream's timestamp
when the check fails. And the outgoing timestamp (10 µs units since 2015-01-01 UTC) follows
the injected wall clock, not just +1 per message, so a restarted end is never behind its own
last run. Python 3.6 compatible (the onboard runner imports it).
"""
import os
import stat
import struct

KEY_BYTES = 32
EPOCH_2015_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z, MAVLink signing's epoch
TICKS_PER_S = 100000  # the signing timestamp counts 10 µs
NEW_STREAM_SLACK = 6000 * 1000  # pymavlink: a new stream may be at most a minute behind
DROP_REASONS = ("unsigned", "bad_signature", "replay")


class SigningKeyError(ValueError):
    """The key file cannot be used; the text is one line naming the file, never the key."""


def load_key(path):
    """The 32-byte secret in ``path`` (64 hex characters, surrounding whitespace allowed).

    Refused: a missing or unreadable file, one that is not a regular file, one that group or
    others may access (mode & 077), and any content that is not exactly 64 hex digits.
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError as e:
        raise SigningKeyError("signing key %s: cannot open it (%s)" % (path, e.strerror or e))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise SigningKeyError("signing key %s: not a regular file" % path)
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o077:
            raise SigningKeyError("signing key %s: mode %04o lets group or others read it; chmod 600 %s"
                                  % (path, mode, path))
        raw = os.read(fd, 4096)
    finally:
        os.close(fd)
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        text = None
    if text is None or len(text) != 2 * KEY_BYTES or any(c not in "0123456789abcdefABCDEF" for c in text):
        raise SigningKeyError("signing key %s: must hold the 32-byte secret as 64 hexadecimal characters "
                              "(e.g. from: openssl rand -hex 32)" % path)
    return bytes.fromhex(text)


def signing_timestamp(unix_s):
    """MAVLink signing time (10 µs units since 2015-01-01 UTC) for a Unix time in seconds."""
    return int(max(0.0, unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S)


class LinkSigning(object):
    """One end's MAVLink 2 signing; ``unix_clock()`` gives the wall time in Unix seconds."""

    def __init__(self, key, unix_clock, link_id=0):
        if not isinstance(key, bytes) or len(key) != KEY_BYTES:
            raise ValueError("a signing key is %d bytes" % KEY_BYTES)
        if not 0 <= link_id <= 255:
            raise ValueError("link_id must be in 0..255")
        self._key = key
        self._unix_clock = unix_clock
        self.link_id = link_id
        self.state = None  # the pymavlink signing state, shared once attached
        self.drops = dict((r, 0) for r in DROP_REASONS)
        self._verdict = None  # why the last signed message failed, until classified

    def __repr__(self):
        return "LinkSigning(link_id=%d, drops=%r)" % (self.link_id, self.drops)  # never the key

    def attach(self, mav):
        """Make pymavlink ``MAVLink`` object ``mav`` sign what it sends and check what it
        decodes, with this end's one shared state."""
        if self.state is None:
            state = mav.signing
            state.secret_key = self._key
            state.link_id = self.link_id
            state.sign_outgoing = True
            state.allow_unsigned_callback = None  # nothing unsigned is let through
            state.timestamp = signing_timestamp(self._unix_clock())
            self.state = state
        else:
            mav.signing = self.state
        mav.check_signature = self._guard(mav.check_signature)
        return mav

    def _guard(self, check):
        state = self.state

        def checked(msgbuf, src_system, src_component):
            stream = (msgbuf[-13], src_system, src_component)
            before = state.stream_timestamps.get(stream)
            low, high = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
            ts = low | (high << 32)
            ok = check(msgbuf, src_system, src_component)
            if not ok:
                if before is None:
                    state.stream_timestamps.pop(stream, None)
                else:
                    state.stream_timestamps[stream] = before
                old = ts <= before if before is not None else ts + NEW_STREAM_SLACK < state.timestamp
                self._verdict = "replay" if old else "bad_signature"
            return ok
        return checked

    def refresh(self):
        """Before sending: the outgoing timestamp is at least the wall clock's."""
        if self.state is not None:
            self.state.timestamp = max(self.state.timestamp, signing_timestamp(self._unix_clock()))

    def classify(self, msg):
        """For a message pymavlink handed back as BAD_DATA: the signing drop it was (counted),
        or None when it was bad for another reason (CRC, length, garbage)."""
        if getattr(msg, "reason", None) != "Invalid signature":
            return None
        reason = self._verdict or "unsigned"
        self._verdict = None
        self.drops[reason] += 1
        return reason

    def total_drops(self):
        return sum(self.drops.values())


def is_signed(msg):
    """Whether a decoded message carried a MAVLink 2 signature (whatever its key)."""
    header = getattr(msg, "_header", None)
    return header is not None and bool(getattr(header, "incompat_flags", 0) & 0x01)
