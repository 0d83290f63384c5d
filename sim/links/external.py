"""An external controller in the loop, over OSC on UDP: another process (a lab's own controller) drives the wheels.

The run listens on `--control HOST:PORT`. Messages (OSC 1.0, python-osc):

    controller -> run   /diffbot/hello                          "here I am": the run answers to this address
    controller -> run   /diffbot/wheels i:seq f:left f:right i:done
                                                                wheel speed setpoints (rad/s, left then right)
                                                                for control period `seq`; done = 1 when the
                                                                controller considers itself at the goal
    run -> controller   /diffbot/tick i:seq f:sim_time i:fseq   period `seq` starts at sim_time; every TUIO
                                                                bundle up to `fseq` has been sent before it
    run -> controller   /diffbot/end                            the run is over

Lockstep (the default): the run starts once the controller has said hello (so it hears the first frame), and
each control period waits for the wheels message of its `seq`; the simulation advances
one period per command, so the run is as deterministic as the controller and as fast as it. A command that
does not come within RESEND_S is asked for again (the tick is re-sent; a repeated command is applied once),
so lost datagrams cost time, not determinism. Silence for `timeout_s` ends the run (ControllerSilent, exit 1).
Real time (`--realtime`): the run is paced by the wall clock, applies the newest command when it arrives, and
stops the wheels once the newest is older than `stale_s`, as a robot's watchdog would.
Anything else that arrives (unknown addresses, wrong argument types, bytes that are not OSC) is counted as
malformed and dropped.
"""

import math
import select
import socket
import sys
import time
from dataclasses import dataclass

import numpy as np
from pythonosc.osc_message import OscMessage, ParseError
from pythonosc.osc_message_builder import OscMessageBuilder

from sim.errors import ControllerSilent
from sim.links.tuio import AddressError, parse_address, warn_beyond_loopback

HELLO, WHEELS, TICK, END = "/diffbot/hello", "/diffbot/wheels", "/diffbot/tick", "/diffbot/end"
RESEND_S = 0.02


@dataclass
class ControlStats:
    """What the link carried: commands applied, ticks re-sent, messages dropped as malformed, watchdog stops, and
    datagrams from other senders dropped."""

    commands: int = 0
    resent: int = 0
    malformed: int = 0
    stale_stops: int = 0
    foreign: int = 0  # datagrams from anyone but the controller that said hello first


class ExternalController:
    """The Controller protocol (reset, step, done) answered by a process on the other end of a UDP socket. It
    commands the wheels themselves (`wheel_commands`): step gives (left, right) wheel speeds in rad/s."""

    wheel_commands = True

    def __init__(
        self,
        address: str,
        realtime: bool = False,
        timeout_s: float = 5.0,
        stale_s: float = 0.25,
    ) -> None:
        host, port = parse_address(address, "--control")
        self.address = address
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.socket.bind((host, port))
        except OSError as error:
            self.socket.close()
            raise AddressError(f"--control {address}: cannot listen there ({error.strerror or error})") from None
        self.socket.setblocking(False)
        warn_beyond_loopback(host, address, "--control")
        self.realtime, self.timeout_s, self.stale_s = realtime, timeout_s, stale_s
        self.peer: tuple[str, int] | None = None
        self.stats = ControlStats()
        self.fseq = 0  # frames delivered so far: the TUIO stream's fseq, when there is one
        self.done = False

    def reset(self, path: np.ndarray, goal: np.ndarray) -> None:
        """A new run; in lockstep, nothing happens until the controller has said hello (so it hears every frame)."""
        self.seq, self.done, self.applied = 0, False, 0
        self.command, self.command_at = (0.0, 0.0), -math.inf
        if not self.realtime:
            started = time.monotonic()
            while self.peer is None:
                self._drain(wait_s=RESEND_S)
                if time.monotonic() - started > self.timeout_s:
                    raise ControllerSilent(
                        f"external control at {self.address}: no controller said hello in {self.timeout_s:g} s"
                    )

    def step(self, estimate: np.ndarray, t: float) -> tuple[float, float]:
        """(left, right) wheel speeds (rad/s) for the period starting at sim time t, as the controller sent them."""
        self.seq += 1
        if self.realtime:
            self._send_tick(t)
            self._drain(wait_s=0.0)
            if time.monotonic() - self.command_at > self.stale_s:
                if self.command != (0.0, 0.0):
                    self.stats.stale_stops += 1
                self.command = (0.0, 0.0)
        else:
            self._await(t)
        return self.command

    def frame(self, exposure_time: float, tags: dict) -> None:
        """A frame sink of the loop's, beside the TUIO stream: it counts the frames as the stream numbers them."""
        self.fseq += 1

    def link_report(self) -> dict:
        """What the link carried, for summary.json's `control`."""
        return {"address": self.address, "pacing": "realtime" if self.realtime else "lockstep", **vars(self.stats)}

    def close(self) -> None:
        """Tell the controller the run is over, and stop listening."""
        if self.peer is not None:
            try:
                self.socket.sendto(OscMessageBuilder(address=END).build().dgram, self.peer)
            except OSError:
                pass
        self.socket.close()

    def _await(self, t: float) -> None:
        """Lockstep: tick, then wait for this period's command, re-sending the tick while it does not come."""
        silent_since = time.monotonic()
        while True:
            if self.peer is not None:
                self._send_tick(t)
            if self._drain(wait_s=RESEND_S, want=self.seq):
                return
            if time.monotonic() - silent_since > self.timeout_s:
                who = "no controller said hello" if self.peer is None else "the controller went silent"
                raise ControllerSilent(
                    f"external control at {self.address}: {who}; nothing came for {self.timeout_s:g} s "
                    f"(period {self.seq}, sim time {t:.3f} s)"
                )
            if self.peer is not None:
                self.stats.resent += 1

    def _drain(self, wait_s: float, want: int | None = None) -> bool:
        """Read what has arrived (waiting up to wait_s for the first datagram); whether command `want` came."""
        got = False
        deadline = time.monotonic() + wait_s
        while True:
            remaining = max(deadline - time.monotonic(), 0.0)
            readable, _, _ = select.select([self.socket], [], [], remaining)
            if not readable:
                return got
            while True:
                try:
                    data, sender = self.socket.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self.stats.malformed += 1
                    break
                got |= self._handle(data, sender, want)
            if got or want is None:
                return got

    def _handle(self, data: bytes, sender: tuple[str, int], want: int | None) -> bool:
        if self.peer is not None and sender != self.peer:
            # The controller that said hello first holds the run: anyone else's datagrams are counted and dropped.
            self.stats.foreign += 1
            if self.stats.foreign == 1:
                print(
                    f"diffbot: --control {self.address}: datagrams from {sender[0]}:{sender[1]}, not the controller "
                    f"at {self.peer[0]}:{self.peer[1]} that said hello first: dropped (counted as control.foreign)",
                    file=sys.stderr,
                )
            return False
        try:
            message = OscMessage(data)
            address, params = message.address, list(message.params)
        except (ParseError, IndexError, ValueError, TypeError):
            self.stats.malformed += 1
            return False
        if address == HELLO:
            self.peer = sender
            return False
        if address != WHEELS or len(params) != 4 or not all(isinstance(p, int | float) for p in params):
            self.stats.malformed += 1
            return False
        seq, left, right, done = params
        if not (isinstance(seq, int) and all(math.isfinite(float(v)) for v in (left, right))):
            self.stats.malformed += 1
            return False
        self.peer = sender
        if self.realtime:
            self.command, self.command_at, self.done = (float(left), float(right)), time.monotonic(), bool(done)
            self.stats.commands += 1
            return True
        if seq != want or seq == self.applied:
            return False  # a repeat of a command already applied, or one from the future: the tick will ask again
        self.command, self.done, self.applied = (float(left), float(right)), bool(done), seq
        self.stats.commands += 1
        return True

    def _send_tick(self, t: float) -> None:
        if self.peer is None:
            return
        builder = OscMessageBuilder(address=TICK)
        for value in (self.seq, float(t), self.fseq):
            builder.add_arg(value)
        try:
            self.socket.sendto(builder.build().dgram, self.peer)
        except OSError:
            pass  # a controller that is gone: the silence timeout will say so
