"""ROS map_server occupancy maps (YAML + PGM/PNG) and their distance transform.

YAML fields (map_server / nav2_map_server):
    image            image file, relative to the YAML
    resolution       cell size [m/px]
    origin           [x, y, yaw]: pose of the lower-left pixel's corner in the map frame [m, m, rad]
    negate           0: white = free, black = occupied; 1: inverted
    occupied_thresh  p > occupied_thresh -> occupied
    free_thresh      p < free_thresh     -> free   (otherwise unknown)
    mode             "trinary" (default); "scale" is treated as trinary here

Pixel value v in [0, 255] (colour images are averaged over their RGB channels,
alpha ignored), occupancy probability p = (255 - v) / 255, or v / 255 with negate.
Unknown cells count as occupied (a car must never drive into unmapped space), and
so does everything outside the image.

Grid frame: cell (i, j) = (column, row counted from the BOTTOM of the image);
its centre in the grid frame is ((i + 0.5) res, (j + 0.5) res). The grid frame is
rotated by yaw about the origin (the lower-left corner):

    p_map = origin_xy + R(yaw) p_grid,      p_grid = R(-yaw) (p_map - origin_xy)

Distance transform: `distance[j, i]` = Euclidean distance [m] from the centre of
cell (i, j) to the centre of the nearest occupied cell (0 on occupied cells),
scipy.ndimage.distance_transform_edt. The LiDAR marches rays over it (sim.lidar).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import distance_transform_edt

MAP_DIR = Path(__file__).resolve().parent / "maps"


@dataclass(frozen=True)
class OccupancyMap:
    """A thresholded occupancy grid and its distance transform.

    Attributes:
        occupied: bool, shape (rows, cols), row 0 = bottom of the map; True for
            occupied and unknown cells.
        resolution: cell size [m].
        origin: (x, y, yaw) of the lower-left corner [m, m, rad].
        state: int8 (rows, cols): 100 occupied, 0 free, -1 unknown (as nav_msgs/OccupancyGrid).
        distance: distance transform [m], same shape.
        name: where it came from.
    """

    occupied: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    state: np.ndarray | None = None
    distance: np.ndarray | None = None
    name: str = ""

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied, dtype=bool)
        if occ.ndim != 2 or occ.size == 0:
            raise ValueError(f"OccupancyMap.occupied must be a non-empty 2-D array, got shape {occ.shape}")
        if not (isinstance(self.resolution, (int, float)) and math.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"OccupancyMap.resolution must be > 0, got {self.resolution!r}")
        if len(self.origin) != 3 or not all(math.isfinite(float(v)) for v in self.origin):
            raise ValueError(f"OccupancyMap.origin must be (x, y, yaw), got {self.origin!r}")
        occ = np.ascontiguousarray(occ)
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "origin", tuple(float(v) for v in self.origin))
        if self.state is None:
            object.__setattr__(self, "state", np.where(occ, 100, 0).astype(np.int8))
        if self.distance is None:
            dist = distance_transform_edt(~occ) * float(self.resolution) if (~occ).any() else np.zeros(occ.shape)
            dist = np.ascontiguousarray(dist, dtype=float)
            dist.setflags(write=False)
            object.__setattr__(self, "distance", dist)
        yaw = self.origin[2]
        object.__setattr__(self, "_cos", math.cos(yaw))
        object.__setattr__(self, "_sin", math.sin(yaw))
        # distance transform padded with a ring of zeros (outside = occupied), flattened for the ray marcher
        # (sim.lidar._GridRays: flat index j (cols + 2) + i of padded cell column i, row j)
        padded = np.zeros((occ.shape[0] + 2, occ.shape[1] + 2))
        padded[1:-1, 1:-1] = self.distance
        object.__setattr__(self, "_flat", padded.ravel())

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape  # type: ignore[return-value]

    # -- frames -----------------------------------------------------------
    def to_grid(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map-frame points [m] -> continuous grid coordinates (u, v) [cells]."""
        dx = np.asarray(x, dtype=float) - self.origin[0]
        dy = np.asarray(y, dtype=float) - self.origin[1]
        c, s = self._cos, self._sin  # type: ignore[attr-defined]
        return (c * dx + s * dy) / self.resolution, (-s * dx + c * dy) / self.resolution

    def cell_center(self, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre of cell (column i, row-from-bottom j) in the map frame [m]."""
        gx = (np.asarray(i, dtype=float) + 0.5) * self.resolution
        gy = (np.asarray(j, dtype=float) + 0.5) * self.resolution
        c, s = self._cos, self._sin  # type: ignore[attr-defined]
        return self.origin[0] + c * gx - s * gy, self.origin[1] + s * gx + c * gy

    def _cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u, v = self.to_grid(x, y)
        i = np.floor(u).astype(np.intp)
        j = np.floor(v).astype(np.intp)
        rows, cols = self.occupied.shape
        inside = (i >= 0) & (i < cols) & (j >= 0) & (j < rows)
        return np.where(inside, i, 0), np.where(inside, j, 0), inside

    # -- queries ------------------------------------------------------------
    def is_occupied(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """True where the point [m] lies in an occupied/unknown cell or outside the map."""
        i, j, inside = self._cells(x, y)
        return ~inside | self.occupied[j, i]

    def distance_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance transform [m] of the cell containing each point (0 outside the map)."""
        i, j, inside = self._cells(x, y)
        return np.where(inside, self.distance[j, i], 0.0)


def threshold_image(pixels: np.ndarray, negate: bool, occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """map_server trinary interpretation -> int8 state (100 occupied, 0 free, -1 unknown), image row order."""
    v = np.asarray(pixels, dtype=float)
    if v.ndim == 3:
        v = v[..., :3].mean(axis=2) if v.shape[2] >= 3 else v[..., 0]
    p = v / 255.0 if negate else (255.0 - v) / 255.0
    state = np.full(p.shape, -1, dtype=np.int8)
    state[p > occupied_thresh] = 100
    state[p < free_thresh] = 0
    return state


class MapError(ValueError):
    """A map_server map that cannot be loaded; the message is one line naming the file and the field."""


def _map_number(path: Path, meta: dict, key: str, default: float | None = None) -> float:
    value = meta.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MapError(f"{path}: {key} must be a finite number, got {value!r}")
    return float(value)


def load_map(yaml_path: str | Path) -> OccupancyMap:
    """Load a map_server YAML (+ its image).

    Every failure raises MapError (a ValueError) with one line naming the file and what is wrong: the YAML
    missing or unreadable, not YAML, not a mapping, a field missing or malformed (origin must be [x, y, yaw]:
    three numbers, as nav2_map_server requires), the image missing or not an image."""
    import yaml
    from PIL import Image, UnidentifiedImageError

    path = Path(yaml_path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read the map YAML ({getattr(exc, 'strerror', None) or exc})") from None
    try:
        meta = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise MapError(f"{path}: not valid YAML{where}: {problem}") from None
    if not isinstance(meta, dict):
        raise MapError(f"{path}: not a map YAML (expected a mapping with image, resolution, origin)")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapError(f"{path}: missing field {key!r}")
    res = _map_number(path, meta, "resolution")
    if res <= 0:
        raise MapError(f"{path}: resolution must be > 0, got {meta['resolution']!r}")
    origin = meta["origin"]
    if (not isinstance(origin, (list, tuple)) or len(origin) != 3
            or not all(not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in origin)):
        raise MapError(f"{path}: origin must be [x, y, yaw] (three numbers [m, m, rad]), got {origin!r}")
    origin = (float(origin[0]), float(origin[1]), float(origin[2]))
    negate = meta.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapError(f"{path}: negate must be 0 or 1, got {negate!r}")
    occ_t = _map_number(path, meta, "occupied_thresh", 0.65)
    free_t = _map_number(path, meta, "free_thresh", 0.196)
    if not 0.0 <= free_t <= occ_t <= 1.0:
        raise MapError(f"{path}: need 0 <= free_thresh <= occupied_thresh <= 1, got {free_t}, {occ_t}")
    mode = str(meta.get("mode", "trinary"))
    if mode not in ("trinary", "scale"):
        raise MapError(f"{path}: mode {mode!r} not supported (trinary, scale)")
    if not isinstance(meta["image"], str) or not meta["image"]:
        raise MapError(f"{path}: image must be a file name, got {meta['image']!r}")
    image_path = Path(meta["image"])
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    if not image_path.is_file():
        raise MapError(f"{path}: image {meta['image']!r} not found (looked for {image_path.absolute()})")
    try:
        with Image.open(image_path) as im:
            pixels = np.asarray(im.convert("RGBA") if im.mode in ("P", "LA") else im)
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise MapError(f"{path}: cannot read image {image_path}: {exc}") from None
    if pixels.ndim not in (2, 3) or pixels.size == 0:
        raise MapError(f"{path}: image {image_path} is not a 2-D picture (shape {pixels.shape})")
    state_img = threshold_image(pixels, bool(negate), occ_t, free_t)
    state = np.ascontiguousarray(state_img[::-1])  # row 0 = bottom of the map
    return OccupancyMap(occupied=state != 0, resolution=res, origin=origin, state=state, name=str(path))


_CACHE: dict[str, OccupancyMap] = {}


def builtin_map(name: str = "stata_basement") -> OccupancyMap:
    """A map shipped in sim/maps (loaded once per process)."""
    if name not in _CACHE:
        path = MAP_DIR / f"{name}.yaml"
        if not path.exists():
            raise ValueError(f"unknown map {name!r}; shipped: {sorted(p.stem for p in MAP_DIR.glob('*.yaml'))}")
        _CACHE[name] = load_map(path)
    return _CACHE[name]
