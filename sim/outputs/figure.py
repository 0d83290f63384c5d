"""plan.png: the overhead view like the paper's Fig. 5, with start X, goal diamond, planned and driven paths."""

import cv2
import numpy as np

from sim.camera.pinhole import PinholeModel

PLAN_BGR = (0, 0, 0)
DRIVEN_BGR = (60, 170, 40)
START_BGR = (200, 80, 20)
GOAL_BGR = (40, 40, 220)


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
    image = cv2.resize(frame_rgb[:, :, ::-1], None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)

    def pixels(points: np.ndarray) -> np.ndarray:
        world = np.column_stack([points, np.zeros(len(points))])
        # Sub-pixel drawing: cv2 takes fixed-point coordinates with `shift` fractional bits.
        return np.round((pinhole.project(world) + 0.5) * scale * 16 - 8).astype(np.int32)

    cv2.polylines(image, [pixels(plan)], False, PLAN_BGR, 2 * scale, cv2.LINE_AA, shift=4)
    if len(driven) > 1:
        cv2.polylines(image, [pixels(driven)], False, DRIVEN_BGR, scale, cv2.LINE_AA, shift=4)
    s, g = pixels(start[None])[0] // 16, pixels(goal[None])[0] // 16
    cv2.drawMarker(image, tuple(int(v) for v in s), START_BGR, cv2.MARKER_TILTED_CROSS, 14 * scale, 2 * scale)
    cv2.drawMarker(image, tuple(int(v) for v in g), GOAL_BGR, cv2.MARKER_DIAMOND, 14 * scale, 2 * scale)
    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("cv2 could not encode plan.png")
    return png.tobytes()
