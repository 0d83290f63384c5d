"""The world's configuration: the robot's tag, its motors, the physics, and the arena's layout (poses, obstacles)."""

from dataclasses import dataclass
from typing import Literal

from planner.bounds import bounded, check_bounds
from sim.camera.config import CameraConfig
from sim.camera.tag import TAG_IDS, TagConfig

# The physics step's ceiling: the tyres' contacts have a 5 ms time constant, and half of it is resolved.
MAX_TIMESTEP = 0.0025


@dataclass(frozen=True, kw_only=True)
class RobotConfig:
    """The robot's tag: AprilTag 36h11 id, black-square side (m), white quiet zone (cells)."""

    tag_id: int = bounded(0, 0, TAG_IDS - 1, "AprilTag 36h11 has 587 markers")
    tag_size_m: float = bounded(0.144, 0.02, 0.5, "the black square's side; its plate must fit the robot's top")
    tag_border_cells: int = bounded(1, 1, 4, "white quiet zone; the plate grows with it")

    def __post_init__(self) -> None:
        check_bounds(self)

    @property
    def tag(self) -> TagConfig:
        return TagConfig(id=self.tag_id, size_m=self.tag_size_m, border_cells=self.tag_border_cells)


@dataclass(frozen=True, kw_only=True)
class MotorConfig:
    """`eq11` integrates the armature current (inductance on); `eq12` is the reduced model, L_a = 0."""

    model: Literal["eq11", "eq12"] = "eq11"
    supply_voltage: float = bounded(12.0, 1.0, 24.0, "V; the 12 V motor's windings take twice that at most")

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Physics step (s), obstacle height (m), and the run's timeout: base + per metre of path (s)."""

    # The tyres' contacts have a 5 ms time constant: steps past half of it are not resolved.
    timestep: float = bounded(0.002, 1e-4, MAX_TIMESTEP, "s; half the tyres' 5 ms contact time constant at most")
    obstacle_height: float = bounded(0.2, 0.01, 2.0, "m")
    timeout_base_s: float = bounded(15.0, 1.0, 600.0, "s of sim time before the path's share")
    timeout_per_m_s: float = bounded(6.0, 0.0, 120.0, "s of sim time per metre of path")

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True, kw_only=True)
class Pose:
    """A planar pose in the world frame: metres, and radians counter-clockwise from +x."""

    x: float
    y: float
    theta: float


REPEATS = ("hold", "loop", "pingpong")


@dataclass(frozen=True, kw_only=True)
class Obstacle:
    """An upright cylinder (m): fixed at (x, y), or moving along `motion`'s (t s, x m, y m) keyframes (x, y then
    its first keyframe's), repeated by `repeat` (REPEATS) past the last; present from `appears_s` (s) on."""

    x: float
    y: float
    radius: float
    motion: tuple[tuple[float, float, float], ...] = ()
    repeat: str = "hold"
    appears_s: float = 0.0

    @property
    def moves(self) -> bool:
        return len(self.motion) >= 2

    @property
    def dynamic(self) -> bool:
        """Whether it moves or appears late: MuJoCo holds it as a mocap body, not in the fixed obstacles' body."""
        return self.moves or self.appears_s > 0.0


@dataclass(frozen=True, kw_only=True)
class Placement:
    """One more robot of a fleet in the world: its MJCF names' prefix, its start, its tag's id (the first robot
    is the world's own `start` and `robot`, unprefixed)."""

    prefix: str
    start: Pose
    tag_id: int


@dataclass(frozen=True, kw_only=True)
class World:
    """What the MjSpec build reads: the arena (m), its obstacles, the robot's start, tag and motors, the physics and
    the overhead camera."""

    arena_size: tuple[float, float]
    obstacles: tuple[Obstacle, ...]
    start: Pose
    robot: RobotConfig
    motors: MotorConfig
    sim: SimConfig
    camera: CameraConfig
    others: tuple[Placement, ...] = ()  # a fleet's robots after the first
