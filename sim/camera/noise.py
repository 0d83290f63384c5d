"""What a real camera's channel does to its frames: read noise on each, and frames lost in bursts."""

import numpy as np


class FrameDropout:
    """Frames lost in bursts (Gilbert's two-state channel): a burst lasts dropout_burst_frames on average, and
    the long-run share of lost frames is `dropout`. Seeded by the rng passed in."""

    def __init__(self, dropout: float, burst_frames: float, rng: np.random.Generator) -> None:
        self.rng = rng
        self.stay_lost = 1.0 - 1.0 / burst_frames
        self.start_losing = dropout / (burst_frames * (1.0 - dropout)) if dropout > 0 else 0.0
        self.lost = False

    def next_lost(self) -> bool:
        """Whether the next frame is lost to the channel."""
        if self.start_losing == 0.0:
            return False
        self.lost = self.rng.random() < (self.stay_lost if self.lost else self.start_losing)
        return self.lost


class SensorNoise:
    """Gaussian read noise on grey frames (H, W) uint8, drawn once into a bank of fields and cut at random offsets.

    Drawing 300 000 normals a frame costs more than rendering it; a bank of 8 fields with 32 x 32 offsets
    gives 8192 distinct fields at the cost of an add. Seeded by the rng passed in.
    """

    FIELDS, PAD = 8, 32

    def __init__(self, std: float, height: int, width: int, rng: np.random.Generator) -> None:
        self.std = std
        self.rng = rng
        self.shape = (height, width)
        if std > 0:
            bank = rng.standard_normal((self.FIELDS, height + self.PAD, width + self.PAD), dtype=np.float32) * std
            self.bank = np.round(bank).astype(np.int16)
        self.last: tuple[int, int, int] | None = None  # the last frame's draw, for another window of it

    def draw(self) -> tuple[int, int, int] | None:
        """The next frame's field and offset into it (field, dy, dx); None when std is 0 (nothing is drawn). A
        frame that is not rendered still draws, so the frames after it get the noise they would have."""
        if self.std <= 0:
            return None
        k = int(self.rng.integers(self.FIELDS))
        dy, dx = (int(v) for v in self.rng.integers(0, self.PAD, 2))
        return k, dy, dx

    def apply(self, gray: np.ndarray, offset: tuple[int, int] = (0, 0), again: bool = False) -> np.ndarray:
        """The frame with noise added, clipped to 0..255; the frame itself when std is 0. A window of the frame
        (its top-left pixel at `offset`, (x, y)) gets the noise the full frame would have had there. again: the
        last frame's noise, not a new draw (another window read out of the same exposure)."""
        if self.std <= 0:
            return gray
        if not again:
            self.last = self.draw()
        k, dy, dx = self.last
        h, w = gray.shape
        dy, dx = dy + offset[1], dx + offset[0]
        noisy = gray.astype(np.int16) + self.bank[k, dy : dy + h, dx : dx + w]
        return np.clip(noisy, 0, 255).astype(np.uint8)
