"""map_server map loading: origin (with yaw), negate, thresholds, unknown = occupied."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from mpc_wall.sim.occupancy import MapError, builtin_map, load_map, threshold_image


def _write_map(tmp_path, pixels: np.ndarray, **meta) -> str:
    Image.fromarray(pixels.astype(np.uint8)).save(tmp_path / "m.pgm")
    fields = {"image": "m.pgm", "resolution": 0.1, "origin": [1.0, 2.0, 0.0], "negate": 0,
              "occupied_thresh": 0.65, "free_thresh": 0.196}
    fields.update(meta)
    text = "\n".join(f"{k}: {v}" for k, v in fields.items())
    (tmp_path / "m.yaml").write_text(text + "\n")
    return str(tmp_path / "m.yaml")


def test_thresholds_negate_unknown():
    px = np.array([[0, 254, 205, 100]])
    # p = (255 - v) / 255: 1.0 occ, 0.004 free, 0.196 -> not < free_thresh -> unknown, 0.608 unknown
    assert threshold_image(px, False, 0.65, 0.196).tolist() == [[100, 0, -1, -1]]
    assert threshold_image(px, True, 0.65, 0.196).tolist() == [[0, 100, 100, -1]]


def test_load_rows_bottom_up_and_unknown_is_occupied(tmp_path):
    px = np.full((4, 6), 254)
    px[0, 0] = 0      # top-left pixel occupied -> row index 3 from the bottom
    px[3, 5] = 205    # bottom-right unknown
    m = load_map(_write_map(tmp_path, px))
    assert m.state[3, 0] == 100 and m.state[0, 5] == -1
    assert m.occupied[3, 0] and m.occupied[0, 5] and not m.occupied[0, 0]
    # cell (i=0, j=3) centre: origin + ((0.5) res, (3.5) res)
    x, y = m.cell_center(0, 3)
    assert (x, y) == (pytest.approx(1.05), pytest.approx(2.35))
    assert m.is_occupied(np.array([1.05]), np.array([2.35]))[0]
    assert m.is_occupied(np.array([-5.0]), np.array([0.0]))[0]  # outside the map


def test_origin_yaw_rotates_about_lower_left(tmp_path):
    px = np.full((2, 3), 254)
    m = load_map(_write_map(tmp_path, px, origin=[1.0, 2.0, math.pi / 2]))
    # grid +x -> map +y: cell (i=2, j=0) centre at grid (0.25, 0.05) -> map (1 - 0.05, 2 + 0.25)
    x, y = m.cell_center(2, 0)
    assert (x, y) == (pytest.approx(0.95), pytest.approx(2.25))
    u, v = m.to_grid(np.array([0.95]), np.array([2.25]))
    assert (u[0], v[0]) == (pytest.approx(2.5), pytest.approx(0.5))


def test_negate_flag(tmp_path):
    px = np.array([[0, 255]])
    m = load_map(_write_map(tmp_path, px, negate=1))
    assert m.state.tolist() == [[0, 100]]


@pytest.mark.parametrize(("meta", "match"), [
    ({"resolution": -1}, "resolution"), ({"origin": "[1]"}, "origin"),
    ({"free_thresh": 0.9}, "free_thresh"), ({"mode": "raw"}, "mode"),
    ({"origin": [1.0, 2.0]}, r"origin must be \[x, y, yaw\]"),  # nav2_map_server needs all three
    ({"origin": "[1.0, 2.0, .nan]"}, "origin"), ({"origin": "[1.0, 2.0, abc]"}, "origin"),
    ({"resolution": "abc"}, "resolution must be a finite number"), ({"negate": 2}, "negate"),
    ({"occupied_thresh": "high"}, "occupied_thresh"), ({"image": "other.pgm"}, "image 'other.pgm' not found"),
    ({"image": "[1, 2]"}, "image must be a file name"),
])
def test_bad_fields(tmp_path, meta, match):
    with pytest.raises(MapError, match=match) as exc:
        load_map(_write_map(tmp_path, np.full((2, 2), 254), **meta))
    assert "\n" not in str(exc.value) and str(tmp_path) in str(exc.value)  # one line naming the file


def test_unreadable_files_give_one_line(tmp_path):
    assert issubclass(MapError, ValueError)
    cases = []
    with pytest.raises(MapError, match="cannot read the map YAML") as exc:
        load_map(tmp_path / "none.yaml")
    cases.append(exc)
    (tmp_path / "bad.yaml").write_text("image: [m.pgm\nresolution: 0.1\n")
    with pytest.raises(MapError, match="not valid YAML at line") as exc:
        load_map(tmp_path / "bad.yaml")
    cases.append(exc)
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(MapError, match="not a map YAML") as exc:
        load_map(tmp_path / "list.yaml")
    cases.append(exc)
    path = _write_map(tmp_path, np.full((2, 2), 254))
    (tmp_path / "m.pgm").write_bytes(b"not an image at all")
    with pytest.raises(MapError, match="cannot read image") as exc:
        load_map(path)
    cases.append(exc)
    for e in cases:
        assert "\n" not in str(e.value), str(e.value)


def test_stata_basement():
    m = builtin_map("stata_basement")
    assert m.shape == (1300, 1730)
    assert m.origin[2] == pytest.approx(3.14)
    assert m.resolution == pytest.approx(0.0504)
    # the simulator's start pose in the top corridor is free, > 1 m from any wall
    rows = m.shape[0]
    x, y = m.cell_center(150, rows - 1 - 320)
    assert not m.is_occupied(np.array([x]), np.array([y]))[0]
    assert m.distance_at(np.array([x]), np.array([y]))[0] > 1.0
    # unknown (grey) dominates the image and counts as occupied
    assert (m.state == -1).mean() > 0.5 and m.occupied[m.state == -1].all()
