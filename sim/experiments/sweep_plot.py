"""aggregate.png: each aggregated figure of a sweep against the one numeric swept key, drawn with OpenCV."""

from pathlib import Path

import cv2
import numpy as np

PANEL_W, PANEL_H, MARGIN = 420, 300, 50
# Columns of an aggregate row with one swept key: key, runs, success rate, then median and p95 per figure.
PANELS = (("success rate", (2,)), ("final position m", (3, 4)), ("cross-track RMS m", (5, 6)))


def plot_aggregate(key: str, table: list[list], path: Path) -> None:
    """Three panels (success rate; final error and cross-track median and p95) against the swept key's value."""
    order = np.argsort([float(r[0]) for r in table])
    x = np.array([float(table[i][0]) for i in order])
    image = np.full((PANEL_H + 2 * MARGIN, len(PANELS) * (PANEL_W + MARGIN) + MARGIN, 3), 255, np.uint8)
    for k, (title, cols) in enumerate(PANELS):
        left = MARGIN + k * (PANEL_W + MARGIN)
        series = [np.array([np.nan if table[i][c] is None else float(table[i][c]) for i in order]) for c in cols]
        top = max([np.nanmax(s) for s in series if np.isfinite(s).any()] + [1e-9])
        cv2.rectangle(image, (left, MARGIN), (left + PANEL_W, MARGIN + PANEL_H), (0, 0, 0), 1)
        cv2.putText(image, f"{title} (max {top:.3g})", (left, MARGIN - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
        span = max(x[-1] - x[0], 1e-12)
        for s, colour in zip(series, ((200, 80, 20), (40, 40, 220))):
            pts = [
                (int(left + (xi - x[0]) / span * PANEL_W), int(MARGIN + PANEL_H * (1 - v / top)))
                for xi, v in zip(x, s)
                if np.isfinite(v)
            ]
            for a, b in zip(pts[:-1], pts[1:]):
                cv2.line(image, a, b, colour, 2, cv2.LINE_AA)
            for p in pts:
                cv2.circle(image, p, 4, colour, -1, cv2.LINE_AA)
        cv2.putText(
            image,
            f"{key}: {x[0]:g} .. {x[-1]:g}",
            (left, MARGIN + PANEL_H + 25),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (0, 0, 0),
            1,
        )
    cv2.putText(
        image, "blue: median, red: p95", (MARGIN, image.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1
    )
    ok, png = cv2.imencode(".png", image)
    if ok:
        path.write_bytes(png.tobytes())
