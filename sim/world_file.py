"""Vector world files: one's own world for `mpc-wall sim --world FILE` and `mpc-wall compare --world FILE`.

A world file is YAML (or JSON, a subset of YAML; a `.json` file is read as strict JSON). World frame x/y [m],
angles [rad], times [s]. Every key is optional but there must be at least one wall (segments, polylines or
polygons); any other key is an error:

    segments:            # walls as single segments [x0, y0, x1, y1]
      - [-3, 0, 30, 0]
    polylines:           # walls as open polylines [[x, y], [x, y], ...] (>= 2 vertices)
      - [[-3, 4], [20, 4], [20, 10]]
    polygons:            # closed outlines (the last vertex joins the first; >= 3 vertices): rooms, pillars
      - [[10, 1.5], [11, 1.5], [11, 2.5], [10, 2.5]]
    boxes:               # static axis-aligned boxes [cx, cy, length along x, width along y]
      - [15, 3.0, 0.4, 0.4]
    people:              # moving boxes (sim.world.MovingBox): the centre moves piecewise-linearly through timed
      - path: [[6, 12.5, 2.7], [7, 12.5, 1.0], [9, 12.5, 1.0], [10.3, 12.5, -0.6]]   # waypoints [t, x, y],
        size: [0.4, 0.4] # t increasing; present for t_first <= t < t_last; size [length, width], default 0.4 x 0.4
    start: [0, 1, 0]     # rear-axle start pose [x, y, yaw] (the command line's --start overrides it)
    end: [25, 2, 0.5]    # end area [x, y] or [x, y, radius] (radius > 0, default DEFAULT_END_RADIUS); --end overrides

`load_world(path)` returns a `WorldFile`; every problem raises WorldFileError (a ValueError) with one line naming
the file and the entry (e.g. "w.yaml: segments[2] must be [x0, y0, x1, y1] (4 numbers), got [0, 1]").
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld

#: radius of an end area given as [x, y] (a world file's `end`, the command line's --end x,y) [m]
DEFAULT_END_RADIUS = 0.5
#: size of a person given without one [m] (length along x, width along y)
DEFAULT_PERSON_SIZE = (0.4, 0.4)
KEYS = ("segments", "polylines", "polygons", "boxes", "people", "start", "end")


class WorldFileError(ValueError):
    """A world file that cannot be used; the message is one line naming the file and the entry."""


def _is_number(v: object) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _numbers(where: str, value: object, sizes: tuple[int, ...], shape: str) -> tuple[float, ...]:
    """`value` as a tuple of finite numbers whose length is one of `sizes`, else WorldFileError."""
    if not isinstance(value, (list, tuple)) or len(value) not in sizes or not all(_is_number(v) for v in value):
        raise WorldFileError(f"{where} must be {shape}, got {value!r}")
    return tuple(float(v) for v in value)


def _list(where: str, value: object) -> list:
    if not isinstance(value, list):
        raise WorldFileError(f"{where} must be a list, got {value!r}")
    return value


def _vertices(where: str, value: object, minimum: int) -> list[tuple[float, ...]]:
    pts = [_numbers(f"{where}[{k}]", p, (2,), "[x, y] (2 numbers)") for k, p in enumerate(_list(where, value))]
    if len(pts) < minimum:
        raise WorldFileError(f"{where} needs at least {minimum} vertices [x, y], got {len(pts)}")
    return pts


@dataclass(frozen=True)
class WorldFile:
    """A loaded world file.

    Attributes:
        name: the file's stem, made safe for file names (plots are path_<name>.png).
        scene: the walls (a SegmentWorld) plus the static boxes and the people (MovingBox).
        start: rear-axle start pose (x [m], y [m], yaw [rad]) or None (then --start is needed).
        end: end area (x [m], y [m], radius [m]) or None (the run goes to its time limit).
    """

    name: str
    scene: Scene
    start: tuple[float, float, float] | None = None
    end: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"WorldFile.name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.scene, Scene) or self.scene.is_grid:
            raise ValueError("WorldFile.scene must be a Scene of a SegmentWorld")
        if self.start is not None:
            object.__setattr__(self, "start", _numbers("WorldFile.start", self.start, (3,), "(x, y, yaw)"))
        if self.end is not None:
            end = _numbers("WorldFile.end", self.end, (3,), "(x, y, radius)")
            if end[2] <= 0.0:
                raise ValueError(f"WorldFile.end radius must be > 0 [m], got {end[2]!r}")
            object.__setattr__(self, "end", end)


def load_world(path: str | Path) -> WorldFile:
    """Read a world file (module docstring) -> WorldFile; raises WorldFileError with one line on any problem."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldFileError(f"{path}: cannot read the world file ({getattr(exc, 'strerror', None) or exc})") from None
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise WorldFileError(f"{path}: not valid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    else:
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            raise WorldFileError(f"{path}: not valid YAML{where}: {getattr(exc, 'problem', None) or exc}") from None
    if not isinstance(data, dict):
        raise WorldFileError(f"{path}: a world file is a mapping with keys {', '.join(KEYS)}")
    unknown = [k for k in data if k not in KEYS]
    if unknown:
        raise WorldFileError(f"{path}: unknown key(s) {', '.join(map(repr, unknown))}; the keys are {', '.join(KEYS)}")
    try:
        return _parse(path, data)
    except WorldFileError as exc:
        raise WorldFileError(f"{path}: {exc}") from None


def _parse(path: Path, data: dict) -> WorldFile:
    rows: list[tuple[float, ...]] = [_numbers(f"segments[{k}]", s, (4,), "[x0, y0, x1, y1] (4 numbers)")
                                     for k, s in enumerate(_list("segments", data.get("segments", [])))]
    lines = [_vertices(f"polylines[{k}]", p, 2) for k, p in enumerate(_list("polylines", data.get("polylines", [])))]
    rings = [_vertices(f"polygons[{k}]", p, 3) for k, p in enumerate(_list("polygons", data.get("polygons", [])))]
    for ring in rings:
        lines.append(ring + ring[:1])
    for line in lines:
        rows.extend((*a, *b) for a, b in zip(line[:-1], line[1:], strict=True))
    walls = SegmentWorld(np.array(rows, dtype=float).reshape(-1, 4))
    if walls.segments.shape[0] == 0:
        raise WorldFileError("no walls: give at least one segment, polyline or polygon (of non-zero length)")
    movers: list[MovingBox] = []
    for k, b in enumerate(_list("boxes", data.get("boxes", []))):
        cx, cy, length, width = _numbers(f"boxes[{k}]", b, (4,), "[cx, cy, length, width] (4 numbers [m])")
        if length <= 0.0 or width <= 0.0:
            raise WorldFileError(f"boxes[{k}] length and width must be > 0 [m], got {b!r}")
        movers.append(MovingBox.static(cx, cy, size=(length, width)))
    for k, person in enumerate(_list("people", data.get("people", []))):
        where = f"people[{k}]"
        if not isinstance(person, dict) or "path" not in person or set(person) - {"path", "size"}:
            raise WorldFileError(f"{where} must be a mapping with path (and optional size), got {person!r}")
        wps = [_numbers(f"{where}.path[{j}]", w, (3,), "[t, x, y] (3 numbers [s, m, m])")
               for j, w in enumerate(_list(f"{where}.path", person["path"]))]
        if len(wps) < 2 or any(b[0] <= a[0] for a, b in zip(wps[:-1], wps[1:], strict=True)):
            raise WorldFileError(f"{where}.path needs >= 2 waypoints [t, x, y] with increasing t")
        size = _numbers(f"{where}.size", person.get("size", list(DEFAULT_PERSON_SIZE)), (2,),
                        "[length, width] (2 numbers [m])")
        if min(size) <= 0.0:
            raise WorldFileError(f"{where}.size must be > 0 [m], got {list(size)!r}")
        movers.append(MovingBox(path=tuple(wps), size=size))  # type: ignore[arg-type]
    start = end = None
    if "start" in data:
        start = _numbers("start", data["start"], (3,), "[x, y, yaw] (3 numbers [m, m, rad])")
    if "end" in data:
        end = _numbers("end", data["end"], (2, 3), "[x, y] or [x, y, radius] (numbers [m])")
        if len(end) == 2:
            end = (*end, DEFAULT_END_RADIUS)
        if end[2] <= 0.0:
            raise WorldFileError(f"end radius must be > 0 [m], got {end[2]!r}")
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", path.stem) or "world"
    return WorldFile(name, Scene(walls, tuple(movers)), start, end)  # type: ignore[arg-type]
