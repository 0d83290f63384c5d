"""What the camera's optics and its link do to a frame before the decoder sees it, each physically derived:

- defocus: a Gaussian point-spread function of `defocus_px` sigma (a lens focused off the floor's plane);
- vignetting: the natural cos^4 fall-off of a wide lens, scaled so the image corners are `vignetting` darker;
- the stream: frames that reach the decoder JPEG-compressed at `stream_jpeg_quality` (1-100; 0: raw),
  as a USB webcam's MJPEG stream delivers them.
Motion blur is not here: it integrates renders over the exposure (sim/camera/render.py). Read noise is sim/camera/noise.py's.
"""

import math

import cv2
import numpy as np

from sim.camera.config import CameraConfig
from sim.camera.noise import SensorNoise

JPEG_BLOCK = 8  # px: the stream's blocks (sim/camera/windows.py starts windows on them)


class Optics:
    """The frame's path from the lens to the decoder for one camera configuration; grey frames (H, W) uint8."""

    def __init__(self, config: CameraConfig) -> None:
        self.config = config
        self.gain: np.ndarray | None = None
        if config.vignetting > 0:
            self.gain = vignetting_gain(config.height, config.width, config.vignetting)

    @property
    def ideal(self) -> bool:
        c = self.config
        return c.defocus_px == 0 and c.vignetting == 0 and c.stream_jpeg_quality == 0

    def lens(self, gray: np.ndarray, offset: tuple[int, int] = (0, 0)) -> np.ndarray:
        """Defocus, then vignetting: what reaches the sensor (before its read noise). A window of the frame (its
        top-left pixel at `offset`, (x, y)) is darkened as the full frame is there."""
        c = self.config
        if c.defocus_px > 0:
            gray = cv2.GaussianBlur(gray, (0, 0), c.defocus_px)
        if self.gain is not None:
            h, w = gray.shape
            gain = self.gain[offset[1] : offset[1] + h, offset[0] : offset[0] + w]
            gray = np.clip(gray.astype(np.float32) * gain + 0.5, 0, 255).astype(np.uint8)
        return gray

    def deliver(
        self, rgb: np.ndarray, noise: SensorNoise, offset: tuple[int, int] = (0, 0), again: bool = False
    ) -> np.ndarray:
        """The grey frame the decoder receives from a render: lens, read noise, then the stream. A window of the
        frame (top-left pixel at `offset`) gets what the full frame would there, but at its own borders (see
        window_border_px). again: another window of the last frame's exposure, with its read noise."""
        gray = self.lens(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), offset)
        return self.stream(noise.apply(gray, offset, again))

    @property
    def window_border_px(self) -> int:
        """How far in from a window's border (px) its pixels may differ from the full frame's: the defocus blur's
        kernel (OpenCV's for 8-bit images reaches 3 sigma, rounded), widened to whole 8 x 8 blocks when the stream
        compresses them (windows start on the block grid)."""
        sigma = self.config.defocus_px
        reach = int(round(3 * sigma)) if sigma > 0 else 0
        if reach and self.config.stream_jpeg_quality:
            return JPEG_BLOCK * math.ceil(reach / JPEG_BLOCK)
        return reach

    def stream(self, gray: np.ndarray) -> np.ndarray:
        """The frame as it arrives over a JPEG-compressed link."""
        quality = self.config.stream_jpeg_quality
        if quality == 0:
            return gray
        ok, data = cv2.imencode(".jpg", gray, [cv2.IMWRITE_JPEG_QUALITY, quality])
        return cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if ok else gray


def vignetting_gain(height: int, width: int, corner_loss: float) -> np.ndarray:
    """(H, W) gain: cos^4 of each pixel's angle off the axis, for the field of view that darkens the corners by
    corner_loss (1 at the centre, 1 - corner_loss at the corners)."""
    # cos^4(atan(r / f)) = 1 / (1 + (r/f)^2)^2; choose f so that the corner (r = r_max) gets 1 - loss.
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = (x - (width - 1) / 2) ** 2 + (y - (height - 1) / 2) ** 2
    r2_max = float(r2.max())
    ratio2 = (1.0 / np.sqrt(1.0 - corner_loss) - 1.0) / r2_max  # (1 / f^2) that makes the corner's gain 1 - loss
    return (1.0 / (1.0 + r2 * ratio2) ** 2).astype(np.float32)
