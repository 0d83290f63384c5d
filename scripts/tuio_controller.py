"""A standalone controller that drives a diffbot run through the wire, as a lab's reacTIVision client would.

It knows only what a lab's client knows: the TUIO 1.1 stream of the tag (`diffbot run --tuio`), the plan
(`diffbot plan` JSON: the path, start and goal), the camera's calibration (`diffbot calibrate` YAML) and
the robot's datasheet (wheel radius, half-track, plate height). It turns each TUIO position into a floor
point with the calibration (undistort, then the ray meets the plate's plane), follows the path by pure
pursuit, turns to the goal's heading, and sends wheel speeds to `diffbot run --control` (sim/links/external.py
documents the messages). With --drop it loses that share of its commands on purpose, as a lossy link would.

    python scripts/tuio_controller.py --plan plan.json --calibration camera.yaml --tuio-port 3333 \\
        --run 127.0.0.1:7000
"""

import argparse
import json
import math
import random
import socket
import sys
import time

import cv2
import numpy as np
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

LOOKAHEAD_M, CRUISE_M_S, MAX_TURN_RAD_S = 0.15, 0.25, 2.0
ARRIVED_M, ALIGNED_RAD = 0.004, math.radians(0.6)


class Calibration:
    """The camera from an OpenCV YAML: normalised TUIO positions to points on the plate's plane."""

    def __init__(self, path: str, plate_height: float) -> None:
        storage = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
        self.K = storage.getNode("camera_matrix").mat()
        self.D = storage.getNode("distortion_coefficients").mat().ravel()
        self.R = storage.getNode("rotation").mat()
        self.C = storage.getNode("camera_position").mat().ravel()
        self.size = np.array([storage.getNode("image_width").real(), storage.getNode("image_height").real()])
        storage.release()
        self.plate_height = plate_height

    def floor(self, normalised: np.ndarray) -> np.ndarray:
        """(n, 2) normalised image positions (x right, y down, 0..1 over the image's edges) to floor (x, y)."""
        pixels = normalised * self.size - 0.5
        ideal = cv2.undistortPoints(pixels.reshape(-1, 1, 2).astype(np.float64), self.K, self.D).reshape(-1, 2)
        rays = np.column_stack([ideal, np.ones(len(ideal))]) @ self.R  # camera to world: R^T applied as row @ R
        t = (self.plate_height - self.C[2]) / rays[:, 2]
        return (self.C + rays * t[:, None])[:, :2]

    def pose(self, x: float, y: float, angle: float) -> np.ndarray:
        """The robot's (x, y, heading) from a TUIO object: its centre, and a point along its angle, on the floor."""
        centre = np.array([x, y])
        ahead = centre + 5.0 * np.array([math.cos(angle), math.sin(angle)]) / self.size  # 5 px along the angle
        a, b = self.floor(np.array([centre, ahead]))
        return np.array([a[0], a[1], math.atan2(b[1] - a[1], b[0] - a[0])])


class PurePursuit:
    """Follow the path to its end, then turn in place to the goal's heading, then stop and say so."""

    def __init__(self, path: np.ndarray, goal_heading: float) -> None:
        self.path, self.goal_heading = path, goal_heading
        self.arrived = False

    def command(self, pose: np.ndarray) -> tuple[float, float, bool]:
        """(v, omega, done) for the robot at pose."""
        x, y, heading = pose
        end = self.path[-1]
        to_end = math.hypot(end[0] - x, end[1] - y)
        if self.arrived or to_end < ARRIVED_M:
            self.arrived = True
            error = math.remainder(self.goal_heading - heading, 2 * math.pi)
            if abs(error) < ALIGNED_RAD:
                return 0.0, 0.0, True
            return 0.0, max(-MAX_TURN_RAD_S, min(MAX_TURN_RAD_S, 3.0 * error)), False
        target = self._lookahead(np.array([x, y]))
        bearing = math.atan2(target[1] - y, target[0] - x)
        alpha = math.remainder(bearing - heading, 2 * math.pi)
        if abs(alpha) > math.radians(60):  # facing away: turn first
            return 0.0, math.copysign(MAX_TURN_RAD_S, alpha), False
        v = min(CRUISE_M_S, 1.5 * to_end + 0.01)
        distance = max(math.hypot(target[0] - x, target[1] - y), 1e-6)
        omega = max(-MAX_TURN_RAD_S, min(MAX_TURN_RAD_S, 2 * v * math.sin(alpha) / distance))
        return v, omega, False

    def _lookahead(self, point: np.ndarray) -> np.ndarray:
        """The path point LOOKAHEAD_M on from the nearest point of the path (the path's end at the end)."""
        segments = np.diff(self.path, axis=0)
        lengths = np.linalg.norm(segments, axis=1)
        t = np.clip(np.einsum("ij,ij->i", point - self.path[:-1], segments) / np.maximum(lengths**2, 1e-12), 0, 1)
        nearest = self.path[:-1] + t[:, None] * segments
        k = int(np.argmin(np.linalg.norm(nearest - point, axis=1)))
        along = np.concatenate([[0.0], np.cumsum(lengths)])
        goal_s = min(along[k] + t[k] * lengths[k] + LOOKAHEAD_M, along[-1])
        j = int(np.clip(np.searchsorted(along, goal_s) - 1, 0, len(segments) - 1))
        return self.path[j] + (goal_s - along[j]) / max(lengths[j], 1e-12) * segments[j]


class PursuitController:
    """The same law as a controller plug-in in the testbed's own process (sim.run(controller=PursuitController())):
    what a run driven through the wire is measured against."""

    def reset(self, path: np.ndarray, goal: np.ndarray) -> None:
        self.law, self.done = PurePursuit(np.asarray(path, dtype=float), float(goal[2])), False

    def follow(self, path: np.ndarray) -> None:
        self.law = PurePursuit(np.asarray(path, dtype=float), self.law.goal_heading)

    def step(self, estimate: np.ndarray, t: float) -> tuple[float, float]:
        v, omega, self.done = self.law.command(estimate)
        return v, omega


def message(address: str, *args) -> bytes:
    builder = OscMessageBuilder(address=address)
    for value in args:
        builder.add_arg(value)
    return builder.build().dgram


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plan", required=True, help="diffbot plan's JSON")
    parser.add_argument("--calibration", required=True, help="diffbot calibrate's YAML")
    parser.add_argument("--tuio-port", type=int, required=True, help="where the run's TUIO stream arrives (UDP)")
    parser.add_argument("--run", required=True, help="the run's --control HOST:PORT")
    parser.add_argument("--tag-id", type=int, default=0)
    parser.add_argument("--wheel-radius", type=float, default=0.035, help="m (the robot's datasheet)")
    parser.add_argument("--half-track", type=float, default=0.08, help="m")
    parser.add_argument("--plate-height", type=float, default=0.105, help="m: the tag's surface over the floor")
    parser.add_argument("--drop", type=float, default=0.0, help="share of commands lost on purpose")
    parser.add_argument("--seed", type=int, default=0, help="draws the lost commands")
    parser.add_argument("--timeout", type=float, default=10.0, help="s of silence from the run before giving up")
    args = parser.parse_args(argv)
    plan = json.loads(open(args.plan).read())
    follower = PurePursuit(np.array(plan["path"], dtype=float), math.radians(plan["goal"]["theta_deg"]))
    calibration = Calibration(args.calibration, args.plate_height)
    host, port = args.run.rsplit(":", 1)
    run_address = (host, int(port))
    tuio = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tuio.bind(("127.0.0.1", args.tuio_port))
    link = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    link.bind(("127.0.0.1", 0))
    link.settimeout(0.1)
    losses = random.Random(args.seed)
    pose, fseq, last_seq, last_command = None, 0, 0, (0.0, 0.0, 0)
    heard = time.monotonic()
    while time.monotonic() - heard < args.timeout:
        if last_seq == 0:
            link.sendto(message("/diffbot/hello"), run_address)
        try:
            data, _ = link.recvfrom(65536)
        except TimeoutError:
            continue
        tick = OscMessage(data)
        if tick.address == "/diffbot/end":
            return 0
        if tick.address != "/diffbot/tick":
            continue
        heard = time.monotonic()
        seq, _, wanted_fseq = tick.params
        # Every TUIO frame up to the tick's fseq was sent before it: read them all (loopback keeps them).
        tuio.settimeout(0.2)
        while fseq < wanted_fseq:
            try:
                packet, _ = tuio.recvfrom(65536)
            except TimeoutError:
                break
            fseq, seen = read_bundle(packet, args.tag_id)
            if seen is not None:
                pose = calibration.pose(*seen)
        if seq != last_seq:
            if pose is None:
                left = right = 0.0
                done = 0
            else:
                v, omega, finished = follower.command(pose)
                left = (v - omega * args.half_track) / args.wheel_radius
                right = (v + omega * args.half_track) / args.wheel_radius
                done = int(finished)
            last_seq, last_command = seq, (left, right, done)
        if losses.random() >= args.drop:
            link.sendto(message("/diffbot/wheels", last_seq, *last_command[:2], last_command[2]), run_address)
    return 0


def read_bundle(packet: bytes, tag_id: int) -> tuple[int, tuple[float, float, float] | None]:
    """(fseq, (x, y, angle) of the tag or None) of one TUIO 2Dobj bundle."""
    fseq, seen = 0, None
    for content in OscBundle(packet):
        params = list(content.params)
        if params[0] == "set" and params[2] == tag_id:
            seen = (params[3], params[4], params[5])
        elif params[0] == "fseq":
            fseq = params[1]
    return fseq, seen


if __name__ == "__main__":
    sys.exit(main())
