"""The vehicle's mission, read from the companion computer (MAVSDK's ``mission_raw``).

:meth:`Mission.upload` stores a mission as a ground station does (MAVSDK's
``mission_raw.upload_mission``): MISSION_COUNT, then the vehicle asks for each item with
MISSION_REQUEST_INT (or the legacy MISSION_REQUEST) and is answered with MISSION_ITEM_INT,
until its MISSION_ACK; the count is sent again every ``RETRY_S`` until the first request,
``TRIES`` times, and a vehicle that stops asking for ``UPLOAD_TIMEOUT_S`` ends it (the
vehicle's own retries ask again meanwhile). :meth:`Mission.download` reads the stored mission as a ground station does: MISSION_REQUEST_LIST
-> MISSION_COUNT, then MISSION_REQUEST_INT for each item in turn -> MISSION_ITEM_INT, and a
MISSION_ACK ACCEPTED at the end. Each request is sent again after ``RETRY_S`` without its
answer, ``TRIES`` times, the figures of MAVSDK's mission transfer (0.25 s, a handful of
retries) and of PX4's own mission manager; a count above ``MAX_ITEMS`` (PX4's and the simulated
vehicle's room for a mission) is refused before any item is asked for, and the items are kept
as they arrive, so memory is never sized from a count the link gave. :meth:`Mission.set_current`
picks the item flown next (MISSION_SET_CURRENT) and waits for the vehicle's MISSION_CURRENT to
show it, so a ground station watching the vehicle sees the mission advance.
:meth:`Mission.home` is where the local frame lies on the earth (HOME_POSITION: home's
latitude, longitude and altitude and its local position), which turns an item's latitude and
longitude into the local ENU frame the runner flies in (``onboard/mission.py``).

Items stay as the wire gave them (:class:`MissionItem`: latitude and longitude in 1e-7
degrees, z in metres). A wait that ends without its answer raises
:class:`~.errors.LinkError` naming the call and the message it waited for; a MISSION_ACK with
an error raises :class:`~.errors.MissionError`. Python 3.6 compatible.
"""
from typing import NamedTuple

from deepflight.link import frames
from deepflight.link.errors import LinkError, MissionError
from deepflight.link.mav import M

RETRY_S = 0.25  # ask again after this long without the answer (MAVSDK, PX4's mission manager)
TRIES = 8  # of one request: 2 s of silence ends a download
MAX_ITEMS = 500  # PX4's room for a mission (and the simulated vehicle's, autopilot_bridge/plan.py)
CURRENT_TIMEOUT_S = 2.0  # set_current: the MISSION_CURRENT that shows the new item
HOME_TIMEOUT_S = 3.0
UPLOAD_TIMEOUT_S = 5.0  # upload: silence from the vehicle this long after a request ends it (PX4's own timeout)


class MissionItem(NamedTuple):
    """One item as MISSION_ITEM_INT carries it."""

    seq: int
    frame: int  # MAV_FRAME
    command: int  # MAV_CMD
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int  # latitude, 1e-7 degrees, in the global frames
    y: int  # longitude, 1e-7 degrees
    z: float  # altitude, metres (above home in the *_RELATIVE_ALT frames)


class Home(NamedTuple):
    """Where the vehicle's home is, on the earth and in its local frame (ENU metres)."""

    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    x_m: float
    y_m: float
    z_m: float

    def to_local(self, lat_deg, lon_deg):
        """(x, y) ENU metres in the vehicle's local frame of a point on the earth (flat earth
        around home, :func:`~.frames.geodetic_to_ned`)."""
        n, e, _ = frames.geodetic_to_ned(lat_deg, lon_deg, self.alt_m,
                                         frames.GeoOrigin(self.lat_deg, self.lon_deg, self.alt_m))
        return self.x_m + e, self.y_m + n

    def to_global(self, x_m, y_m):
        """(lat_deg, lon_deg) of a point (x, y) ENU metres of the local frame: :meth:`to_local`'s inverse."""
        lat, lon, _ = frames.ned_to_geodetic(y_m - self.y_m, x_m - self.x_m, 0.0,
                                             frames.GeoOrigin(self.lat_deg, self.lon_deg, self.alt_m))
        return lat, lon


class Mission(object):
    def __init__(self, connection):
        self.connection = connection
        connection.listeners.append(self._handle)
        self.current_seq = None  # the item the vehicle's newest MISSION_CURRENT names (None: none heard)
        self.total = None  # and its item count
        self.home_position = None  # the newest HOME_POSITION as a Home
        self._count = None
        self._item = None
        self._ack = None
        self._requested = []  # the item seqs the vehicle asked for during an upload, in order

    def _handle(self, msg, now):
        kind = msg.get_type()
        if kind == "MISSION_CURRENT":
            self.current_seq, self.total = msg.seq, getattr(msg, "total", None)
        elif kind == "HOME_POSITION":
            x, y, z = frames.ned_to_enu(msg.x, msg.y, msg.z)
            self.home_position = Home(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0, x, y, z)
        elif getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION) != M.MAV_MISSION_TYPE_MISSION:
            return
        elif kind == "MISSION_COUNT":
            self._count = msg.count
        elif kind == "MISSION_ITEM_INT":
            self._item = msg
        elif kind == "MISSION_ACK":
            self._ack = msg.type
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._requested.append(msg.seq)

    def _target(self):
        c = self.connection
        c.may_send()
        return c.target_system or 1, c.target_component

    def _ask(self, send, answered, call, what, feed):
        """``send()`` until ``answered()`` is true, ``TRIES`` times ``RETRY_S`` apart; a MISSION_ACK
        that arrives meanwhile is the vehicle's refusal."""
        c = self.connection
        for _ in range(TRIES):
            send()
            deadline = c.clock.now_s() + RETRY_S
            while c.clock.now_s() < deadline:
                c.wait_readable(0.01)
                c.poll()
                if feed is not None:
                    feed()
                if answered():
                    return
                if self._ack is not None and self._ack != M.MAV_MISSION_ACCEPTED:
                    raise MissionError(call, self._ack)
        raise LinkError("%s: no %s from the vehicle after %d requests %.2f s apart"
                        % (call, what, TRIES, RETRY_S))

    def upload(self, items, feed=None, timeout_s=UPLOAD_TIMEOUT_S):
        """Store ``items`` (:class:`MissionItem`, seq 0, 1, ... in order) as the vehicle's mission.
        Returns when the vehicle's MISSION_ACK accepts it; :class:`~.errors.MissionError` with the
        vehicle's MAV_MISSION_RESULT when it refuses, :class:`~.errors.LinkError` when it is silent."""
        call = "mission.upload()"
        items = tuple(items)
        if [it.seq for it in items] != list(range(len(items))):
            raise ValueError("%s: item seqs must run 0, 1, ... in order (got %s)" % (call, [it.seq for it in items]))
        if len(items) > MAX_ITEMS:
            raise ValueError("%s: %d items, more than a mission has room for (%d)" % (call, len(items), MAX_ITEMS))
        sysid, compid = self._target()
        c, mav = self.connection, self.connection.conn.mav
        self._ack, self._requested = None, []
        asked = False  # the vehicle has asked for an item: the count arrived
        counts = 0
        next_count = last_heard = c.clock.now_s()
        while True:
            now = c.clock.now_s()
            if not asked and now >= next_count:
                if counts == TRIES:
                    raise LinkError("%s: no MISSION_REQUEST_INT for the count of %d items after %d tries %.2f s apart"
                                    % (call, len(items), TRIES, RETRY_S))
                mav.mission_count_send(sysid, compid, len(items), M.MAV_MISSION_TYPE_MISSION)
                counts += 1
                next_count = now + RETRY_S
            c.wait_readable(0.01)
            c.poll()
            if feed is not None:
                feed()
            while self._requested:
                seq = self._requested.pop(0)
                if not 0 <= seq < len(items):
                    raise LinkError("%s: the vehicle asked for item %d of %d" % (call, seq, len(items)))
                it = items[seq]
                mav.mission_item_int_send(sysid, compid, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                          it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                          M.MAV_MISSION_TYPE_MISSION)
                asked, last_heard = True, c.clock.now_s()
            if self._ack is not None:
                if self._ack != M.MAV_MISSION_ACCEPTED:
                    raise MissionError(call, self._ack)
                if asked or not items:
                    return
                self._ack = None  # an answer to an earlier transfer
            if asked and c.clock.now_s() - last_heard > timeout_s:
                raise LinkError("%s: the vehicle stopped asking for items (%.0f s without a MISSION_REQUEST_INT or "
                                "its MISSION_ACK)" % (call, timeout_s))

    def download(self, feed=None):
        """The vehicle's mission, a tuple of :class:`MissionItem` in order (empty: none stored)."""
        call = "mission.download()"
        sysid, compid = self._target()
        mav = self.connection.conn.mav
        self._count = self._ack = None
        self._ask(lambda: mav.mission_request_list_send(sysid, compid, M.MAV_MISSION_TYPE_MISSION),
                  lambda: self._count is not None, call, "MISSION_COUNT", feed)
        count = self._count
        if count > MAX_ITEMS:
            mav.mission_ack_send(sysid, compid, M.MAV_MISSION_NO_SPACE, M.MAV_MISSION_TYPE_MISSION)
            raise LinkError("%s: the vehicle says it holds %d items, more than a mission has room for (%d)"
                            % (call, count, MAX_ITEMS))
        items = []
        for seq in range(count):
            self._item = None
            self._ask(lambda: mav.mission_request_int_send(sysid, compid, seq, M.MAV_MISSION_TYPE_MISSION),
                      lambda: self._item is not None and self._item.seq == seq, call,
                      "MISSION_ITEM_INT %d of %d" % (seq, count), feed)
            m = self._item
            items.append(MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2,
                                     m.param3, m.param4, m.x, m.y, m.z))
        mav.mission_ack_send(sysid, compid, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
        return tuple(items)

    def set_current(self, seq, feed=None, timeout_s=CURRENT_TIMEOUT_S):
        """Make item ``seq`` the one flown next and wait until MISSION_CURRENT shows it."""
        call = "mission.set_current(%d)" % seq
        sysid, compid = self._target()
        c = self.connection
        deadline = c.clock.now_s() + timeout_s
        while True:
            c.conn.mav.mission_set_current_send(sysid, compid, seq)
            try:
                c.wait_until(lambda: self.current_seq == seq, min(RETRY_S * 2, max(0.0, deadline - c.clock.now_s())),
                             feed, "MISSION_CURRENT %d" % seq)
                return
            except LinkError:
                if c.clock.now_s() >= deadline:
                    raise LinkError("%s: the vehicle's MISSION_CURRENT did not show item %d within %.1f s (it shows %s)"
                                    % (call, seq, timeout_s, self.current_seq))

    def home(self, feed=None, timeout_s=HOME_TIMEOUT_S):
        """The vehicle's :class:`Home`: the newest HOME_POSITION, asked for (REQUEST_MESSAGE) if none was heard."""
        c = self.connection
        if self.home_position is None:
            sysid, compid = self._target()
            c.conn.mav.command_long_send(sysid, compid, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                         M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
            try:
                c.wait_until(lambda: self.home_position is not None, timeout_s, feed, "HOME_POSITION")
            except LinkError:
                raise LinkError("mission.home(): no HOME_POSITION from the vehicle within %.0f s (no position fix "
                                "yet?): the mission's latitudes and longitudes cannot be placed" % timeout_s)
        return self.home_position
