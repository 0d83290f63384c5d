"""Calibrating the overhead camera as a lab does: a ChArUco board shown to the camera at many poses, OpenCV's
`calibrateCamera` on the detected corners, then the board laid flat on the floor at a surveyed spot for the
camera's pose over the floor (`solvePnP`).

The board is a textured box added to a scene (the arena cleared of obstacles, the robot carried out of view:
sim/world/build.py's board_scene), rendered through the camera's whole chain: lens distortion, defocus, vignetting, read noise and the
JPEG stream. It is held still, so exposure blurs nothing. Nothing here reads MuJoCo's camera: what the
calibration knows comes from the images and the board's printed geometry alone.
"""

import dataclasses
import math

import cv2
import mujoco
import numpy as np

from sim.camera.calibration import CameraCalibration
from sim.camera.config import CameraConfig
from sim.camera.noise import SensorNoise
from sim.camera.optics import Optics
from sim.camera.pinhole import CAMERA
from sim.camera.render import OverheadCamera
from sim.errors import RunFailed

BOARD = "charuco_board"
BOARD_DICTIONARY = cv2.aruco.DICT_4X4_100
BOARD_SQUARES = (9, 6)  # (columns, rows)
MARKER_FRACTION = 0.72  # marker side / square side
BOARD_THICKNESS_M = 0.003
TEXTURE_PX_PER_SQUARE = 96
# Views: the board's centre within this share of the view's half-size of the axis, raised up to this share of
# the camera's height, tilted by TILT_DEG; a view counts when it shows at least MIN_CORNERS_SHARE of the corners.
OFFSET_SHARE, RAISE_SHARE, TILT_DEG, MIN_CORNERS_SHARE = 0.35, 0.4, (10.0, 40.0), 0.5
DEFAULT_VIEWS = 24
# Where the board is laid on the floor for the camera's pose, as shares of the view's half-size from its centre.
FLOOR_SPOTS = ((0.0, 0.0), (-0.45, -0.4), (0.45, -0.4), (-0.45, 0.4), (0.45, 0.4))
# ChArUco corners are found in frames upsampled this much: the board's markers are some 25 px wide.
UPSAMPLE = 2


class CalibrationFailed(RunFailed):
    """The board was not seen in enough views to calibrate."""

    prefix = "calibration failed: "


@dataclasses.dataclass(frozen=True)
class Board:
    """The printed board: its OpenCV description, square side (m), and its texture with a one-square white margin."""

    charuco: cv2.aruco.CharucoBoard
    square_m: float
    image: np.ndarray

    @property
    def size_m(self) -> tuple[float, float]:
        """(x, y) extent of the printed sheet, margin included (m)."""
        columns, rows = BOARD_SQUARES
        return (columns + 2) * self.square_m, (rows + 2) * self.square_m

    def object_points(self, ids: np.ndarray) -> np.ndarray:
        """The board-frame points (n, 3) of ChArUco corners `ids` on the printed face (its centre at the origin, z up,
        x along the image's columns, y against its rows), as the textured box carries them."""
        corners = self.charuco.getChessboardCorners()[ids.ravel()]
        columns, rows = BOARD_SQUARES
        x = corners[:, 0] - columns * self.square_m / 2
        y = rows * self.square_m / 2 - corners[:, 1]
        return np.column_stack([x, y, np.zeros(len(x))])


def make_board(view_height_m: float) -> Board:
    """A board of BOARD_SQUARES whose squares are a tenth of the floor's view height, a printed sheet's size."""
    square = round(view_height_m / 10, 2)
    dictionary = cv2.aruco.getPredefinedDictionary(BOARD_DICTIONARY)
    charuco = cv2.aruco.CharucoBoard(BOARD_SQUARES, square, MARKER_FRACTION * square, dictionary)
    columns, rows = BOARD_SQUARES
    px = TEXTURE_PX_PER_SQUARE
    inner = charuco.generateImage(((columns) * px, (rows) * px), marginSize=0, borderBits=1)
    image = cv2.copyMakeBorder(inner, px, px, px, px, cv2.BORDER_CONSTANT, value=255)
    return Board(charuco=charuco, square_m=square, image=image)


def calibrate_camera(
    scene: mujoco.MjSpec, camera: CameraConfig, views: int = DEFAULT_VIEWS, seed: int = 0
) -> CameraCalibration:
    """The camera of `scene` (an arena with nothing in view, its camera configured by `camera`) calibrated from
    `views` board poses and the board on the floor; CalibrationFailed if too few views show the board."""
    rig = _BoardRig(scene, camera, seed)
    try:
        object_points, image_points = [], []
        for _ in range(20 * views):
            if len(object_points) == views:
                break
            found = rig.view(rig.random_pose())
            if found is not None:
                object_points.append(found[0])
                image_points.append(found[1])
        if len(object_points) < max(6, views // 2):
            raise CalibrationFailed(f"the board was found in {len(object_points)} views; calibration needs {views}")
        size = (camera.width, camera.height)
        flags = cv2.CALIB_USE_LU
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        rms, K, coefficients, _, _ = cv2.calibrateCamera(
            object_points, image_points, size, None, None, flags=flags, criteria=criteria
        )
        rotation, position = rig.floor_pose(K, coefficients.ravel())
    finally:
        rig.close()
    return CameraCalibration(
        K=K,
        distortion=coefficients.ravel()[:5],
        width=size[0],
        height=size[1],
        rotation=rotation,
        position=position,
        reprojection_rms_px=float(rms),
        views=len(object_points),
    )


class _BoardRig:
    """The scene with the board on a mocap body added, and the camera's whole chain."""

    def __init__(self, spec: mujoco.MjSpec, c: CameraConfig, seed: int) -> None:
        camera = spec.camera(CAMERA)
        self.centre = np.array(camera.pos[:2], dtype=float)
        self.camera_height = float(camera.pos[2])
        # The floor's view: the image's height over the focal length, at the camera's height.
        focal = float(camera.focal_pixel[1])
        view_height = self.camera_height * c.height / focal
        self.view_half = 0.5 * np.array([view_height * c.width / c.height, view_height])
        self.board = make_board(view_height)
        _add_board(spec, self.board)
        self.model = spec.compile()
        self.mocap = int(self.model.body_mocapid[self.model.body(BOARD).id])
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.camera = OverheadCamera(self.model, self.data, c)
        self.optics = Optics(c)
        self.rng = np.random.default_rng([seed, 7])
        self.noise = SensorNoise(c.noise_std, c.height, c.width, np.random.default_rng([seed, 8]))
        params = cv2.aruco.CharucoParameters()
        detector_params = cv2.aruco.DetectorParameters()
        detector_params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self.detector = cv2.aruco.CharucoDetector(self.board.charuco, params, detector_params)
        self.min_corners = MIN_CORNERS_SHARE * (BOARD_SQUARES[0] - 1) * (BOARD_SQUARES[1] - 1)

    def random_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, quaternion) of a board held up to the camera, tilted and turned."""
        offset = self.rng.uniform(-1, 1, 2) * OFFSET_SHARE * self.view_half
        height = self.rng.uniform(0.05, RAISE_SHARE) * self.camera_height
        axis_angle = self.rng.uniform(0, 2 * math.pi)
        tilt = math.radians(self.rng.uniform(*TILT_DEG))
        yaw = self.rng.uniform(-math.pi, math.pi)
        q_yaw = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        axis = np.array([math.cos(axis_angle), math.sin(axis_angle), 0.0])
        q_tilt = np.concatenate([[math.cos(tilt / 2)], math.sin(tilt / 2) * axis])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, q_tilt, q_yaw)
        return np.array([*(self.centre + offset), height]), quat

    def view(self, pose: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
        """(board-frame points (n, 3), pixels (n, 2)) of the corners found with the board at pose, or None."""
        self.data.mocap_pos[self.mocap], self.data.mocap_quat[self.mocap] = pose
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        gray = self.optics.deliver(self.camera.render(self.data), self.noise)
        big = cv2.resize(gray, None, fx=UPSAMPLE, fy=UPSAMPLE, interpolation=cv2.INTER_CUBIC)
        corners, ids, _, _ = self.detector.detectBoard(big)
        if ids is None or len(ids) < self.min_corners:
            return None
        pixels = (corners.reshape(-1, 2) + 0.5) / UPSAMPLE - 0.5
        return self.board.object_points(ids).astype(np.float32), pixels.astype(np.float32)

    def floor_pose(self, K: np.ndarray, coefficients: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The camera's (rotation world to camera, position) from the board laid flat on the floor at FLOOR_SPOTS:
        spots marked on the floor, so the board's world pose is known at each; one solvePnP on all their corners."""
        world, pixels = [], []
        for spot in FLOOR_SPOTS:
            position = np.array([*(self.centre + np.array(spot) * self.view_half), BOARD_THICKNESS_M / 2])
            found = self.view((position, np.array([1.0, 0.0, 0.0, 0.0])))
            if found is not None:
                world.append(found[0].astype(np.float64) + position + [0.0, 0.0, BOARD_THICKNESS_M / 2])
                pixels.append(found[1].astype(np.float64))
        if not world:
            raise CalibrationFailed("the board lying on the floor was not found")
        ok, rvec, tvec = cv2.solvePnP(
            np.vstack(world), np.vstack(pixels), K, coefficients, flags=cv2.SOLVEPNP_ITERATIVE
        )
        if not ok:
            raise CalibrationFailed("the floor's pose could not be solved from the board on it")
        rotation, _ = cv2.Rodrigues(rvec)
        return rotation, (-rotation.T @ tvec).ravel()

    def close(self) -> None:
        self.camera.close()


def _add_board(spec: mujoco.MjSpec, board: Board) -> None:
    """The board as a thin box on a mocap body named BOARD, its texture on the top face."""
    image = cv2.cvtColor(board.image, cv2.COLOR_GRAY2RGB)
    texture = spec.add_texture(name=BOARD, type=mujoco.mjtTexture.mjTEXTURE_2D)
    texture.width, texture.height, texture.nchannel = image.shape[1], image.shape[0], 3
    texture.data = np.ascontiguousarray(image).tobytes()
    material = spec.add_material(name=BOARD, rgba=[1, 1, 1, 1], specular=0.0, shininess=0.0)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = BOARD
    body = spec.worldbody.add_body(name=BOARD, mocap=True)
    sx, sy = board.size_m
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[sx / 2, sy / 2, BOARD_THICKNESS_M / 2],
        material=BOARD,
        contype=0,
        conaffinity=0,
    )
