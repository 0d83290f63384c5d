"""The overhead camera's configuration ([camera]): resolution, rate, mount, and each imperfection of a real one."""

import math
from dataclasses import dataclass

from planner.bounds import BoundsError, bounded, check_bounds

# The distortion coefficients a lens may have: [k1, k2, p1, p2, k3], each within +-this.
DISTORTION_LIMITS = (1.0, 1.0, 0.1, 0.1, 1.0)


CALIBRATION_SOURCES = ("truth", "board")


@dataclass(frozen=True, kw_only=True)
class CameraConfig:
    """The overhead camera: resolution (px), frame rate (Hz), height over the floor (m), margin seen around the arena (m).

    How its frames are recorded: JPEG at jpeg_quality (1-100), or raw RGB when raw_images is true.
    noise_std: Gaussian read noise (grey levels, std) added to the grey image the decoder sees; 0: none.
    """

    width: int = bounded(640, 64, 4096, "pixels; 4096 is the largest offscreen buffer every GL driver here makes")
    height: int = bounded(480, 48, 4096, "pixels; as width")
    fps: float = bounded(30.0, 1.0, 240.0, "frames per second; each frame is rendered and decoded")
    height_m: float = bounded(3.0, 0.5, 20.0, "over the floor; the view is fitted at the tag's height")
    margin_m: float = bounded(0.1, 0.0, 5.0, "seen around the arena")
    jpeg_quality: int = bounded(90, 1, 100, "JPEG's own scale")
    raw_images: bool = False
    noise_std: float = bounded(0.0, 0.0, 64.0, "grey levels; at 64 the image is mostly noise")
    latency_s: float = bounded(0.0, 0.0, 1.0, "s from exposure to the pose reaching the estimator")
    dropout: float = bounded(
        0.0,
        0.0,
        1.0,
        "probability that a frame is lost; with bursts of mean length b (dropout_burst_frames) at most b / (b + 1)",
        open_hi=True,
    )
    dropout_burst_frames: float = bounded(1.0, 1.0, 1000.0, "mean length of a run of lost frames")
    # An occlusion: from occlusion_start_s (sim time) for occlusion_s every frame is lost (someone walks under).
    occlusion_start_s: float = bounded(0.0, 0.0, 3600.0, "s of sim time")
    occlusion_s: float = bounded(0.0, 0.0, 3600.0, "s; 0: none")
    exposure_s: float = bounded(0.0, 0.0, 0.1, "s the shutter is open: renders over it blur the moving robot")
    defocus_px: float = bounded(0.0, 0.0, 5.0, "px, the sigma of the lens's blur")
    vignetting: float = bounded(0.0, 0.0, 0.9, "fraction darker at the image corners (cos^4 fall-off)")
    stream_jpeg_quality: int = bounded(0, 0, 100, "0: raw frames reach the decoder; 1-100: JPEG-compressed")
    # Area-of-interest readout: the decoder reads a window around the predicted tag (a full frame when it must
    # search), and full frames reach the recording at record_fps.
    aoi: bool = True
    record_fps: float = bounded(2.0, 0.1, 240.0, "full frames per second in the recording (at most fps)")
    # OpenCV's model [k1, k2, p1, p2, k3]; the render is warped by it (sim/camera/lens.py).
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    # What the decoder believes of the camera: "truth" (MuJoCo's own camera), "board" (diffbot calibrate's
    # method, run on this camera), or an OpenCV YAML file, which then is the camera's model for the render too.
    calibration: str = "truth"

    def __post_init__(self) -> None:
        check_bounds(self)
        for i, (value, limit) in enumerate(zip(self.distortion, DISTORTION_LIMITS)):
            if not math.isfinite(value) or abs(value) > limit:
                raise BoundsError(f"distortion[{i}]", f"must lie in [-{limit:g}, {limit:g}], not {value!r}")
        if not self.calibration.strip():
            raise BoundsError("calibration", 'must be "truth", "board" or the path of an OpenCV YAML file')
        # Lost frames come in bursts (a two-state chain); its chance of starting a burst cannot pass one.
        burst = self.dropout_burst_frames
        if self.dropout > burst / (burst + 1):
            raise BoundsError(
                "dropout",
                f"{self.dropout:g} cannot come in bursts of {burst:g} frames on average: at most {burst / (burst + 1):.3g}",
            )
