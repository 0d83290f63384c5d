"""plan.png: the overhead view like the paper's Fig. 5, with start X, goal diamond, planned and driven paths."""

from dataclasses import dataclass

import cv2
import numpy as np

from sim.camera.pinhole import PinholeModel

PLAN_BGR = (0, 0, 0)
DRIVEN_BGR = (60, 170, 40)
START_BGR = (200, 80, 20)
GOAL_BGR = (40, 40, 220)


@dataclass(frozen=True)
class Route:
    """One robot's way on the figure: its plan (n, 2), where it drove (m, 2), its start and goal poses, and its name
    (a fleet's robot is labelled)."""

    plan: np.ndarray
    driven: np.ndarray
    start: object  # a Pose: x, y
    goal: object
    name: str | None = None


def draw_plan_figure(
    frame_rgb: np.ndarray,
    pinhole: PinholeModel,
    plan: np.ndarray,
    driven: np.ndarray,
    start: np.ndarray,
    goal: np.ndarray,
    scale: int = 2,
) -> bytes:
    """Draw on an overhead frame (H, W, 3) RGB, upscaled by `scale`; the PNG file's bytes."""
    return _png(_draw(frame_rgb, pinhole, [(plan, driven, start, goal, None)], scale))


def draw_routes(frame_rgb: np.ndarray, pinhole: PinholeModel, routes: list[Route], scale: int = 2) -> bytes:
    """The figure of one robot's route or of a fleet's, each labelled by its name; the PNG file's bytes."""
    rows = [
        (r.plan, r.driven, np.array([r.start.x, r.start.y]), np.array([r.goal.x, r.goal.y]), r.name) for r in routes
    ]
    return _png(_draw(frame_rgb, pinhole, rows, scale))


def _draw(frame_rgb: np.ndarray, pinhole: PinholeModel, rows: list[tuple], scale: int) -> np.ndarray:
    image = cv2.resize(frame_rgb[:, :, ::-1], None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)

    def pixels(points: np.ndarray) -> np.ndarray:
        world = np.column_stack([points, np.zeros(len(points))])
        # Sub-pixel drawing: cv2 takes fixed-point coordinates with `shift` fractional bits.
        return np.round((pinhole.project(world) + 0.5) * scale * 16 - 8).astype(np.int32)

    for plan, driven, start, goal, name in rows:
        # The driven trail as a wide band under the plan's thin line: the robot drives within millimetres of its
        # plan, so the one drawn over the other at its width would hide it.
        if len(driven) > 1:
            cv2.polylines(image, [pixels(driven)], False, DRIVEN_BGR, 4 * scale, cv2.LINE_AA, shift=4)
        cv2.polylines(image, [pixels(plan)], False, PLAN_BGR, scale, cv2.LINE_AA, shift=4)
        s, g = pixels(start[None])[0] // 16, pixels(goal[None])[0] // 16
        cv2.drawMarker(image, tuple(int(v) for v in s), START_BGR, cv2.MARKER_TILTED_CROSS, 14 * scale, 2 * scale)
        cv2.drawMarker(image, tuple(int(v) for v in g), GOAL_BGR, cv2.MARKER_DIAMOND, 14 * scale, 2 * scale)
        if name is not None:
            cv2.putText(
                image,
                name,
                (int(s[0]) + 8 * scale, int(s[1]) - 8 * scale),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.5 * scale,
                START_BGR,
                scale,
                cv2.LINE_AA,
            )
    return image


def _png(image: np.ndarray) -> bytes:
    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("cv2 could not encode plan.png")
    return png.tobytes()
