"""TUIO 1.1 out: the decoded tag streamed over UDP as reacTIVision streams fiducials, so a TUIO client (a
reacTIVision user's existing code) can watch the run instead of a real camera.

The layout follows the TUIO 1.1 specification (Kaltenbrunner, "TUIO 1.1 Protocol Specification",
tuio.org/?specification) and its reference server (TUIO11_CPP, TuioServer.cpp and TuioObject.cpp). Every
camera frame that reaches the decoder is one OSC bundle, immediate time tag, of the 2Dobj profile:

    /tuio/2Dobj source diffbot@127.0.0.1
    /tuio/2Dobj alive s...                  session ids in view
    /tuio/2Dobj set s i x y a X Y A m r     per visible tag
    /tuio/2Dobj fseq f                      the frame's sequence number, strictly increasing

s: session id (int32), one per tag while it stays in view: a tag lost and found gets a new one. i: the tag's
id. x, y: the tag's centre normalised to the camera image, x right and y down, 0 at the image's left/top
edge and 1 at its right/bottom edge (pixel u covers [u, u + 1) / width). a: the tag's angle in the image's
sense, [0, 2 pi), the direction of the marker's top edge (which runs along the robot's heading) measured
from the image's x axis towards its y axis. X, Y: velocity, normalised units per second; A: rotation speed,
turns per second; m, r: motion and rotation acceleration, per second; all by finite differences between
the session's consecutive frames, as TuioObject::update computes them (zero on the session's first frame).

What the stream carries is what the decoder saw: a frame's bundle leaves when its pose reaches the
estimator (latency_s after the exposure), a frame lost to dropout sends nothing, a frame where the tag was
not found sends an empty alive. Positions are the decoded corners' mean in the distorted image, as
reacTIVision reports them; a client maps them to the floor with the camera's calibration.
"""

import ipaddress
import math
import socket
import sys
from dataclasses import dataclass, field

import numpy as np
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from planner.bounds import BoundsError
from planner.geometry import wrap_angle
from sim.errors import BadInput

PROFILE = "/tuio/2Dobj"


@dataclass(frozen=True, kw_only=True)
class TuioConfig:
    """[tuio]: where the run streams TUIO 1.1 (HOST:PORT; empty: nowhere) and the source name it announces."""

    address: str = ""
    source: str = "diffbot"

    def __post_init__(self) -> None:
        if self.address:
            try:
                parse_address(self.address, "")
            except AddressError as error:
                raise BoundsError("address", str(error).lstrip()) from None
        if not self.source.isprintable() or not 0 < len(self.source) <= 100:
            raise BoundsError("source", "must be a printable name of 1 to 100 characters")


class AddressError(BadInput):
    """A HOST:PORT that cannot be parsed or used."""


def parse_address(text: str, what: str) -> tuple[str, int]:
    """(host, port) of a HOST:PORT; AddressError, naming `what`, for anything else."""
    host, sep, port_text = text.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise AddressError(f"{what} {text!r}: must be HOST:PORT with a port from 1 to 65535")
    try:
        socket.getaddrinfo(host, int(port_text), socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as error:
        raise AddressError(f"{what} {text!r}: {host} does not resolve ({error.strerror})") from None
    return host, int(port_text)


def warn_beyond_loopback(host: str, text: str, what: str) -> None:
    """One line on stderr when a link's host is not this machine's loopback: other hosts can then reach (or read)
    the run, and an external controller's socket takes commands from whoever sends them first."""
    try:
        address = ipaddress.ip_address(socket.gethostbyname(host))
    except (OSError, ValueError):
        return
    if not address.is_loopback:
        print(f"diffbot: warning: {what} {text} is beyond this machine's loopback (127.0.0.1)", file=sys.stderr)


@dataclass
class _Session:
    """A tag's state in view: what its last set message said."""

    session_id: int
    time: float  # the frame's exposure (sim s)
    position: np.ndarray  # normalised (x, y)
    angle: float  # rad, [0, 2 pi)
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))  # per second
    rotation_speed: float = 0.0  # turns per second
    motion_accel: float = 0.0
    rotation_accel: float = 0.0


class TuioStream:
    """Sends one 2Dobj bundle per delivered camera frame to (host, port) over UDP."""

    def __init__(self, address: tuple[str, int], width: int, height: int, source: str = "diffbot") -> None:
        self.address = address
        self.size = np.array([width, height], dtype=float)
        self.source = f"{source}@127.0.0.1"
        warn_beyond_loopback(address[0], f"{address[0]}:{address[1]}", "--tuio")
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.socket.bind(("127.0.0.1", 0))
            self.socket.connect(address)
        except OSError as error:
            self.socket.close()
            raise AddressError(f"--tuio {address[0]}:{address[1]}: {error.strerror or error}") from None
        self.fseq = 0
        self.next_session = 1
        self.sessions: dict[int, _Session] = {}  # by tag id
        self.sent = 0

    def frame(self, exposure_time: float, tags: dict[int, np.ndarray]) -> None:
        """One delivered frame: the corners (4, 2), in the marker's order, of each tag id the decoder found."""
        for tag_id in [t for t in self.sessions if t not in tags]:
            del self.sessions[tag_id]  # lost: found again, it is a new session
        messages = []
        for tag_id, corners in sorted(tags.items()):
            session = self._update(tag_id, exposure_time, corners)
            messages.append(self._set(tag_id, session))
        self.fseq += 1
        bundle = OscBundleBuilder(IMMEDIATELY)
        bundle.add_content(_message("source", self.source))
        bundle.add_content(_message("alive", *[self.sessions[t].session_id for t in sorted(tags)]))
        for message in messages:
            bundle.add_content(message)
        bundle.add_content(_message("fseq", self.fseq))
        try:
            self.socket.send(bundle.build().dgram)
            self.sent += 1
        except OSError:
            pass  # UDP: a client that is not listening (connection refused) loses the frame, as with reacTIVision

    def close(self) -> None:
        self.socket.close()

    def _update(self, tag_id: int, time: float, corners: np.ndarray) -> _Session:
        position = (corners.mean(axis=0) + 0.5) / self.size
        edge = corners[1] - corners[0]
        angle = math.atan2(edge[1], edge[0]) % (2 * math.pi)
        previous = self.sessions.get(tag_id)
        if previous is None or time <= previous.time:
            session = _Session(self.next_session, time, position, angle)
            self.next_session += 1
        else:
            dt = time - previous.time
            velocity = (position - previous.position) / dt
            rotation_speed = float(wrap_angle(angle - previous.angle)) / (2 * math.pi) / dt
            speed, last_speed = float(np.linalg.norm(velocity)), float(np.linalg.norm(previous.velocity))
            session = _Session(
                previous.session_id,
                time,
                position,
                angle,
                velocity,
                rotation_speed,
                (speed - last_speed) / dt,
                (rotation_speed - previous.rotation_speed) / dt,
            )
        self.sessions[tag_id] = session
        return session

    def _set(self, tag_id: int, s: _Session):
        return _message(
            "set",
            s.session_id,
            tag_id,
            float(s.position[0]),
            float(s.position[1]),
            float(s.angle),
            float(s.velocity[0]),
            float(s.velocity[1]),
            float(s.rotation_speed),
            float(s.motion_accel),
            float(s.rotation_accel),
        )


def _message(kind: str, *args):
    builder = OscMessageBuilder(address=PROFILE)
    builder.add_arg(kind)
    for value in args:
        builder.add_arg(value)
    return builder.build()
