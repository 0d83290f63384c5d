"""Frames as JPEG, as a recording keeps them: encoded where they are made (the capture, in its own process where
the camera has latency) or where they are logged."""

import cv2
import numpy as np


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of an RGB (H, W, 3) or grey (H, W) frame; a contiguous BGR copy of an RGB one encodes four times
    faster than a reversed view."""
    pixels = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    _, jpeg = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return jpeg.tobytes()
