"""The AprilTag 36h11 marker printed on the robot's top plate, generated with cv2.aruco."""

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

DICTIONARY = cv2.aruco.DICT_APRILTAG_36h11
# A 36h11 marker is 6 x 6 data cells inside a one-cell black frame; the family has 587 ids.
MARKER_CELLS = 6 + 2
TAG_IDS = 587


@dataclass(frozen=True, kw_only=True)
class TagConfig:
    """The tag on the top plate: its id, the side of its black square (m), its white quiet zone."""

    id: int = 0
    size_m: float = 0.144
    border_cells: int = 1
    px_per_cell: int = 16

    @property
    def cell_m(self) -> float:
        return self.size_m / MARKER_CELLS

    @property
    def plate_cells(self) -> int:
        return MARKER_CELLS + 2 * self.border_cells

    @property
    def plate_side_m(self) -> float:
        """Side of the square white plate that carries the tag and its quiet zone (m)."""
        return self.plate_cells * self.cell_m


def dictionary() -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(DICTIONARY)


def tag_image(tag: TagConfig) -> np.ndarray:
    """The plate texture as (side, side, 3) uint8 RGB: the marker inside its white quiet zone."""
    n_markers = len(dictionary().bytesList)
    if not 0 <= tag.id < n_markers:
        raise ValueError(f"tag id {tag.id} is not in AprilTag 36h11 (0..{n_markers - 1})")
    marker_px = MARKER_CELLS * tag.px_per_cell
    marker = cv2.aruco.generateImageMarker(dictionary(), tag.id, marker_px, borderBits=1)
    pad = tag.border_cells * tag.px_per_cell
    plate = cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    return np.repeat(plate[:, :, None], 3, axis=2)


def write_tag_png(tag: TagConfig, path: Path) -> None:
    """Write the plate texture that `models/robot.xml` loads when compiled on its own."""
    cv2.imwrite(str(path), tag_image(tag))
