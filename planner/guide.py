"""Guide routes: short, mutually distant routes through the free space, found on a grid, to steer the planner.

A swarm of polylines with a few waypoints names homotopy classes coarsely: in a hall of 200 obstacles the
shortest path bends round twenty of them, and no polyline of five segments passes each on the right side. A
grid sees every corridor at once. Its cells span the bounds edge to edge (the outer cells' centres lie on
them, so a channel along a wall is seen); a cell is free where its centre is clear of every grown circle,
and a gap narrower than a few cells, between two circles or a circle and a wall, is opened along a line
across its middle. Two chamfer distance fields, from the start and from the goal, are relaxed over sixteen
neighbours (the knight's moves too, so a straight route's length is within 2.7 % of its true length
whatever its heading). The cells whose distance start -> cell -> goal is within `slack` of the shortest are
the near-shortest corridors; routes through them are picked shortest first, each through a cell at least
`apart_m` from the routes before it, so that each runs down a different corridor.

A route is a polyline of cell centres: it names a homotopy class, and may graze a circle (a move between free
cells is not checked against the circles). The planner pulls it taut, and builds the taut path of its class
(planner/refine.py); either is kept only if valid.
"""

from dataclasses import dataclass

import numpy as np

from planner.geometry import segments_clear
from planner.problem import Problem

# (dy, dx) moves between cells: the eight neighbours, then the knight's moves; each with the cells it passes
# (besides its ends), which must be free too.
_KING = [(0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)]
_KNIGHT = [(1, 2), (2, 1), (-1, 2), (-2, 1), (1, -2), (2, -1), (-1, -2), (-2, -1)]
MOVES = np.array(_KING + _KNIGHT)
# A diagonal move passes between its two orthogonal neighbours, a knight's move through two cells: all must be
# free, or a route would slip between two circles that overlap at a corner of the grid.
_PASSED = (
    [[] for _ in _KING[:4]]
    + [[(dy, 0), (0, dx)] for dy, dx in _KING[4:]]
    + [
        [
            (dy // 2 if abs(dy) == 2 else 0, dx // 2 if abs(dx) == 2 else 0),
            (dy // 2 if abs(dy) == 2 else dy, dx // 2 if abs(dx) == 2 else dx),
        ]
        for dy, dx in _KNIGHT
    ]
)
# The finest and coarsest cells (m), and the most cells a grid may have: the cell is the finest that keeps to it.
MIN_CELL_M, MAX_CELL_M, MAX_CELLS = 0.05, 0.5, 5_000
# Start and goal join the grid through the free cells they see within this many cells.
JOIN_CELLS = 4


@dataclass(frozen=True)
class Grid:
    origin: np.ndarray  # (2,) the centre of cell (0, 0): the bounds' lower corner, m
    spacing: np.ndarray  # (2,) m between cell centres along x and y
    free: np.ndarray  # (ny, nx) bool

    def centres(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return self.origin + self.spacing * np.column_stack([cols, rows])

    def index(self, point: np.ndarray) -> tuple[int, int]:
        """(row, col) of the cell nearest a point (perhaps off the grid)."""
        col, row = np.rint((point - self.origin) / self.spacing).astype(int)
        return int(row), int(col)

    def steps(self) -> np.ndarray:
        """The length (m) of each move."""
        return np.hypot(MOVES[:, 0] * self.spacing[1], MOVES[:, 1] * self.spacing[0])


def cell_size(problem: Problem) -> float:
    """The finest cell (m) in [MIN_CELL_M, MAX_CELL_M] whose grid over the bounds keeps to MAX_CELLS."""
    width, height = problem.bounds[2:] - problem.bounds[:2]
    return float(np.clip(np.sqrt(width * height / MAX_CELLS), MIN_CELL_M, MAX_CELL_M))


def free_grid(problem: Problem, cell: float) -> Grid:
    """Cells about `cell` apart from edge to edge of the bounds; free where the centre is clear of every grown
    circle, or on the line across a narrow gap."""
    lo, hi = problem.bounds[:2], problem.bounds[2:]
    pieces = np.maximum(np.rint((hi - lo) / cell).astype(int), 1)
    spacing = (hi - lo) / pieces
    nx, ny = int(pieces[0]) + 1, int(pieces[1]) + 1
    free = np.ones((ny, nx), dtype=bool)
    xs, ys = lo[0] + spacing[0] * np.arange(nx), lo[1] + spacing[1] * np.arange(ny)
    for cx, cy, r in problem.inflated:
        c0, c1 = np.searchsorted(xs, [cx - r, cx + r])
        r0, r1 = np.searchsorted(ys, [cy - r, cy + r])
        if c0 >= c1 or r0 >= r1:
            continue
        dx, dy = xs[c0:c1] - cx, ys[r0:r1] - cy
        free[r0:r1, c0:c1] &= dy[:, None] ** 2 + dx[None, :] ** 2 >= r * r
    grid = Grid(origin=lo.astype(float), spacing=spacing, free=free)
    # A gap narrower than a cell may hold no free centre: open the cells along a line across its middle, each
    # next to the one before (a diagonal step also opens the cell beside it, so the line can be walked).
    for line in _gap_crossings(problem, float(spacing.max())):
        cells = [grid.index(point) for point in line]
        for (r0, c0), (r1, c1) in zip(cells[:-1], cells[1:]):
            for row, col in ((r0, c0), (r0, c1), (r1, c1)):
                if 0 <= row < ny and 0 <= col < nx:
                    free[row, col] = True
    return grid


# Gaps narrower than this many cells are opened across; wider ones have free centres of their own.
NARROW_CELLS = 3.0
# How far (cells) either side of a narrow gap's middle its crossing line runs, while it stays clear.
CROSSING_CELLS = 6.0


def _gap_crossings(problem: Problem, cell: float) -> list[np.ndarray]:
    """For each narrow gap (between two grown circles, or a circle and the bounds), points (k, 2) half a cell
    apart on a line across its middle, CROSSING_CELLS either way, for as long as they stay clear and in bounds."""
    circles = problem.inflated
    if len(circles) == 0:
        return []
    centres, radii = circles[:, :2], circles[:, 2]
    mids, across = [], []
    i, j = np.triu_indices(len(circles), 1)
    delta = centres[j] - centres[i]
    d = np.hypot(delta[:, 0], delta[:, 1])
    gap = d - radii[i] - radii[j]
    narrow = (gap > 0) & (gap < NARROW_CELLS * cell)
    i, j, delta, d, gap = i[narrow], j[narrow], delta[narrow], d[narrow], gap[narrow]
    unit = delta / d[:, None]
    mids.append(centres[i] + unit * (radii[i] + 0.5 * gap)[:, None])
    across.append(np.column_stack([-unit[:, 1], unit[:, 0]]))
    lo, hi = problem.bounds[:2], problem.bounds[2:]
    for axis in range(2):
        for wall, sign in ((lo[axis], -1.0), (hi[axis], 1.0)):
            gap = sign * (wall - centres[:, axis]) - radii
            near = (gap > 0) & (gap < NARROW_CELLS * cell)
            mid = centres[near].copy()
            mid[:, axis] += sign * (radii[near] + 0.5 * gap[near])
            direction = np.zeros((int(near.sum()), 2))
            direction[:, 1 - axis] = 1.0
            mids.append(mid)
            across.append(direction)
    mid, direction = np.concatenate(mids), np.concatenate(across)
    if not len(mid):
        return []
    offsets = cell * np.arange(-CROSSING_CELLS, CROSSING_CELLS + 0.01, 0.5)
    points = mid[:, None, :] + offsets[None, :, None] * direction[:, None, :]  # (gaps, k, 2)
    gaps = np.hypot(*(points[:, :, None, :] - centres).transpose(3, 0, 1, 2))
    clear = np.all(gaps >= radii, axis=2) & problem.inside(points)
    lines = []
    middle = len(offsets) // 2
    for row, ok in zip(points, clear):
        # The run of clear points through the middle of the gap.
        blocked = np.flatnonzero(~ok)
        first = blocked[blocked < middle].max() + 1 if (blocked < middle).any() else 0
        last = blocked[blocked > middle].min() if (blocked > middle).any() else len(ok)
        if ok[middle]:
            lines.append(row[first:last])
    return lines


def _allowed(free: np.ndarray) -> np.ndarray:
    """(moves, ny, nx) whether a cell can be reached by each move from the cell the move comes from."""
    ny, nx = free.shape
    padded = np.zeros((ny + 4, nx + 4), dtype=bool)
    padded[2:-2, 2:-2] = free

    def back(dy: int, dx: int) -> np.ndarray:  # free[y - dy, x - dx], False off the grid
        return padded[2 - dy : 2 - dy + ny, 2 - dx : 2 - dx + nx]

    allowed = np.empty((len(MOVES), ny, nx), dtype=bool)
    for k, (dy, dx) in enumerate(MOVES):
        ok = free & back(dy, dx)
        for py, px in _PASSED[k]:
            ok &= back(dy - py, dx - px)
        allowed[k] = ok
    return allowed


def distance_field(grid: Grid, allowed: np.ndarray, seeds: np.ndarray, seed_cost: np.ndarray) -> np.ndarray:
    """Chamfer distances (ny, nx), m, from seed cells (m, 2) of (row, col) at their own costs; inf where unreached.

    Jacobi relaxation over the sixteen moves until nothing changes: each round is a handful of array operations
    on every cell's sixteen neighbours at once, and the rounds needed are the moves in the longest shortest
    route."""
    ny, nx = grid.free.shape
    steps = grid.steps()
    move_cost = np.where(allowed, steps[:, None, None], np.inf).transpose(1, 2, 0)  # (ny, nx, moves)
    d = np.full((ny + 4, nx + 4), np.inf)
    inner = d[2:-2, 2:-2]
    np.minimum.at(inner, (seeds[:, 0], seeds[:, 1]), seed_cost)
    windows = np.lib.stride_tricks.sliding_window_view(d, (5, 5))  # (ny, nx, 5, 5): windows[y, x] centred on (y, x)
    rows, cols = 2 - MOVES[:, 0], 2 - MOVES[:, 1]  # where in its window each move comes from
    for _ in range(ny * nx):
        best = (windows[:, :, rows, cols] + move_cost).min(axis=2)
        if not (best < inner).any():
            break
        np.minimum(inner, best, out=inner)
    return inner.copy()


def _predecessors(field: np.ndarray, allowed: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(ny, nx) the move by which each cell is reached most cheaply from the cell before it; -1 where none leads
    to it (a seed, or a cell never reached)."""
    ny, nx = field.shape
    d = np.full((ny + 4, nx + 4), np.inf)
    d[2:-2, 2:-2] = field
    before = np.stack([d[2 - dy : 2 - dy + ny, 2 - dx : 2 - dx + nx] for dy, dx in MOVES])
    before = np.where(allowed, before, np.inf)
    k = np.argmin(before + steps[:, None, None], axis=0)
    lower = np.take_along_axis(before, k[None], axis=0)[0] < field
    return np.where(lower, k, -1)


def _descend(predecessor: np.ndarray, row: int, col: int) -> list[tuple[int, int]]:
    """Cells from (row, col) back along the predecessors to a seed."""
    route = [(row, col)]
    for _ in range(predecessor.size):
        k = predecessor[row, col]
        if k < 0:
            break
        row, col = row - int(MOVES[k, 0]), col - int(MOVES[k, 1])
        route.append((row, col))
    return route


def _joins(problem: Problem, grid: Grid, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Free cells (m, 2) within JOIN_CELLS of a point that it sees in a straight line, and their distances (m)."""
    ny, nx = grid.free.shape
    row, col = grid.index(point)
    rows, cols = np.mgrid[row - JOIN_CELLS : row + JOIN_CELLS + 1, col - JOIN_CELLS : col + JOIN_CELLS + 1]
    rows, cols = rows.reshape(-1), cols.reshape(-1)
    on = (rows >= 0) & (rows < ny) & (cols >= 0) & (cols < nx)
    rows, cols = rows[on], cols[on]
    keep = grid.free[rows, cols]
    rows, cols = rows[keep], cols[keep]
    centres = grid.centres(rows, cols)
    seen = segments_clear(np.broadcast_to(point, centres.shape), centres, problem.inflated)
    return np.column_stack([rows[seen], cols[seen]]), np.hypot(*(centres[seen] - point).T)


def guide_routes(problem: Problem, count: int, slack: float = 0.1, apart_m: float | None = None) -> list[np.ndarray]:
    """Up to `count` routes (each (n, 2), start to goal, through free cell centres), shortest first, each through a
    cell at least apart_m (default: 4 cells) from every route before it, none longer than (1 + slack) times the
    shortest. Empty if the grid joins no route from start to goal."""
    if count <= 0:
        return []
    grid = free_grid(problem, cell_size(problem))
    allowed = _allowed(grid.free)
    (s_cells, s_cost), (g_cells, g_cost) = (
        _joins(problem, grid, problem.start_xy),
        _joins(problem, grid, problem.goal_xy),
    )
    if not len(s_cells) or not len(g_cells):
        return []
    from_start = distance_field(grid, allowed, s_cells, s_cost)
    to_goal = distance_field(grid, allowed, g_cells, g_cost)
    through = from_start + to_goal
    shortest = float(through.min())
    if not np.isfinite(shortest):
        return []
    from_start_pred = _predecessors(from_start, allowed, grid.steps())
    to_goal_pred = _predecessors(to_goal, allowed, grid.steps())
    apart = 4 * float(grid.spacing.max()) if apart_m is None else apart_m
    rows, cols = np.nonzero(through <= (1.0 + slack) * shortest)
    order = np.argsort(through[rows, cols], kind="stable")
    rows, cols = rows[order], cols[order]
    centres = grid.centres(rows, cols)
    far = np.full(len(rows), np.inf)  # each candidate via cell's distance to the routes chosen so far
    routes = []
    while len(routes) < count:
        eligible = np.flatnonzero(far >= apart)
        if not len(eligible):
            break
        via = int(eligible[0])
        back = _descend(from_start_pred, int(rows[via]), int(cols[via]))[::-1]
        ahead = _descend(to_goal_pred, int(rows[via]), int(cols[via]))[1:]
        cells = np.array(back + ahead)
        points = grid.centres(cells[:, 0], cells[:, 1])
        routes.append(np.vstack([problem.start_xy, points, problem.goal_xy]))
        for chunk in range(0, len(points), 256):
            gaps = np.hypot(*(centres[:, None, :] - points[None, chunk : chunk + 256, :]).transpose(2, 0, 1))
            far = np.minimum(far, gaps.min(axis=1))
    return routes
