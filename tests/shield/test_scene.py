"""The scene: exact and lower-bound distances, unknown = occupied, depth back-projection,
validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jepa_shield.shield import Heightmap, OccupancyGrid2D, Scene
from jepa_shield.shield.geometry import box_signed_distance, polygon_signed_distance
from jepa_shield.types import CameraModel, InputError

LO, HI = [-2.0, -2.0, -1.0], [2.0, 2.0, 2.0]
BOX = ((0.0, 0.0, 0.5), (0.2, 0.3, 0.1))  # lower (-0.2, -0.3, 0.4), upper (0.2, 0.3, 0.6)


def test_box_clearance_known_answers():
    s = Scene.from_boxes([BOX], LO, HI, 1.0)
    q = np.array([[1.0, 0.0, 0.5], [0.0, 0.0, 0.5], [0.5, 0.7, 0.5], [0.0, 0.0, 1.5]])
    c = s.clearance(q)
    assert c[0] == pytest.approx(0.8)
    assert c[1] == pytest.approx(-0.1)  # inside: negative (depth to the nearest face)
    assert c[2] == pytest.approx(0.5)  # corner region: distance to the edge
    assert c[3] == pytest.approx(0.5)  # nearest is the known region's top at z = 2.0


def test_outside_known_region_is_occupied():
    s = Scene.from_boxes([], LO, HI, 0.0)
    assert s.clearance(np.array([[2.5, 0.0, 0.0]]))[0] == pytest.approx(-0.5)
    assert s.clearance(np.array([[0.0, 0.0, 0.0]]))[0] == pytest.approx(1.0)  # to z = -1
    assert s.clearance(np.array([[np.nan, 0.0, 0.0]]))[0] == -np.inf


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(*[st.floats(-1.9, 1.9)] * 2, st.floats(-0.9, 1.9)), min_size=1, max_size=30)
)
def test_point_cloud_distances_are_lower_bounds_of_the_exact_box_distance(qs):
    """Sampled surfaces: never more clearance than the exact solid (outside it), never much less."""
    exact = Scene.from_boxes([BOX], LO, HI, 0.0)
    sampled = Scene.from_boxes([BOX], LO, HI, 0.0, as_points_resolution_m=0.02)
    q = np.array(qs)
    ce, cs = exact.clearance(q), sampled.clearance(q)
    outside = ce >= 0
    assert np.all(cs[outside] <= ce[outside] + 1e-12)
    slack = 0.02 / np.sqrt(2)
    assert np.all(cs[outside] >= np.minimum(ce[outside], 0.6) - slack - 1e-9)


def test_scene_arrays_are_read_only_and_inputs_are_copied():
    pts = np.array([[0.0, 0.0, 0.5]])
    s = Scene.from_points(pts, LO, HI, 0.0, point_slack_m=0.0)
    pts[0, 0] = 1.0  # the caller's array changes: the scene does not
    assert s.points[0, 0] == 0.0
    with pytest.raises(ValueError):
        s.points[0, 0] = np.nan


@pytest.mark.parametrize(
    "kwargs",
    [
        {"bounds_lower": [0, 0, np.nan]},
        {"bounds_lower": [0, 0, 0], "bounds_upper": [1, 1, 0]},
        {"bounds_upper": [1, 1]},
        {"points": np.array([[0.0, np.inf, 0.0]])},
        {"points": np.zeros((3, 2))},
        {"boxes": [((0, 0, 0), (np.nan, 1, 1))]},
        {"stamp": np.nan},
        {"geofences": [np.array([[0, 0], [1, 0]])]},
        {"point_slack_m": -1.0},
    ],
)
def test_malformed_scene_inputs_raise_input_error(kwargs):
    args = {"stamp": 0.0, "bounds_lower": [-1, -1, -1], "bounds_upper": [1, 1, 1]}
    args.update(kwargs)
    with pytest.raises(InputError):
        Scene.create(args.pop("stamp"), args.pop("bounds_lower"), args.pop("bounds_upper"), **args)


# ------------------------------------------------------------------------------------- depth
def _camera(w=32, h=24, f=20.0):
    """A camera at the origin looking along +z (world = camera frame)."""
    k = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
    return CameraModel(k, np.eye(4), w, h)


def test_depth_scene_wall_in_front_free_between_unknown_behind():
    cam = _camera()
    depth = np.full((24, 32), 2.0)  # a wall at z = 2
    s = Scene.from_depth(depth, cam, [-0.5, -0.4, 0.2], [0.5, 0.4, 3.0], 0.0, voxel_m=0.05)
    assert s.points.shape[0] > 0 and np.allclose(s.points[:, 2], 2.0)
    c = s.clearance(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.5], [0.0, 0.0, 1.95]]))
    assert c[0] > 0.3  # seen free: 0.4 m to the known region's side, 1 m to the wall
    assert c[1] < 0  # behind the wall: unknown
    assert c[2] < 0.1  # just in front of the wall


def test_depth_invalid_pixels_are_unknown_not_free():
    cam = _camera()
    depth = np.full((24, 32), 2.0)
    depth[:, :16] = np.nan  # the left half of the image has no valid depth
    depth[0, 20] = 0.0
    s = Scene.from_depth(depth, cam, [-0.5, -0.4, 0.2], [0.5, 0.4, 3.0], 0.0, voxel_m=0.05)
    left = np.array([[-0.3, 0.0, 1.0]])  # projects into the invalid half
    right = np.array([[0.3, 0.0, 1.0]])
    assert s.clearance(left)[0] < 0
    assert s.clearance(right)[0] > 0


def test_depth_outside_the_view_is_unknown_and_self_filter_frees_the_robot():
    cam = _camera()
    depth = np.full((24, 32), 2.0)
    s = Scene.from_depth(depth, cam, [-3, -3, 0.2], [3, 3, 3.0], 0.0, voxel_m=0.1)
    assert s.clearance(np.array([[2.5, 0.0, 0.5]]))[0] < 0  # outside the frustum
    depth2 = depth.copy()
    depth2[10:14, 14:18] = 1.0  # the robot's own arm in view at z = 1
    robot = (np.array([[0.0, 0.0, 1.0]]), np.array([0.15]))
    a = Scene.from_depth(depth2, cam, [-0.5, -0.4, 0.2], [0.5, 0.4, 3.0], 0.0, voxel_m=0.05)
    b = Scene.from_depth(depth2, cam, [-0.5, -0.4, 0.2], [0.5, 0.4, 3.0], 0.0, voxel_m=0.05,
                         exclude_spheres=robot)
    assert a.points.shape[0] > b.points.shape[0]
    assert np.all(np.linalg.norm(b.points - robot[0], axis=1) > 0.15)


@pytest.mark.parametrize("bad", ["shape", "intrinsics", "extrinsics"])
def test_depth_malformed_inputs_raise(bad):
    cam = _camera()
    depth = np.full((24, 32), 2.0)
    if bad == "shape":
        depth = depth[:, :10]
    elif bad == "intrinsics":
        k = cam.intrinsics.copy()
        k[0, 0] = np.nan
        cam = CameraModel(k, cam.world_from_camera, 32, 24)
    else:
        cam = CameraModel(cam.intrinsics, np.eye(3), 32, 24)
    with pytest.raises(InputError):
        Scene.from_depth(depth, cam, [-1, -1, 0], [1, 1, 3], 0.0)


# ------------------------------------------------------------------------------- grids, terrain
def test_occupancy_grid_clearance_and_outside_extent():
    occ = np.zeros((60, 60), dtype=bool)
    occ[30, 35] = True  # cell centre (0.775, 0.525) with res 0.05 and origin (-1, -1)
    g = OccupancyGrid2D.create(occ, (-1.0, -1.0), 0.05)
    s = Scene.from_boxes([], [-2, -2, -1], [3, 3, 2], 0.0, grid=g)
    c = s.clearance(np.array([[0.775, 0.525, 0.5], [0.2, 0.525, 0.5], [2.5, 0.5, 0.5]]))
    assert c[0] < 0
    assert 0.5 < c[1] <= 0.575  # a lower bound of the true 0.55 distance to the occupied cell
    assert c[2] < 0  # beyond the grid: unknown


def test_heightmap_slope_step_and_bilinear_height():
    z = np.zeros((5, 5))
    z[:, 3:] = 0.2
    hm = Heightmap.create(z, (0.0, 0.0), 0.1)
    slope, step, known = hm.lookup(np.array([[0.0, 0.0], [0.25, 0.2], [5.0, 0.0]]))
    assert step[0] == 0.0 and slope[0] == 0.0 and known[0]
    assert step[1] == pytest.approx(0.2) and slope[1] > 0.5
    assert not known[2]
    assert hm.height(np.array([0.25, 0.1])) == pytest.approx(0.1)
    s = Scene.from_boxes([], [-1, -1, -1], [2, 2, 2], 0.0, heightmap=hm)
    assert s.terrain(np.array([[0.35, 0.0]]))[0] == pytest.approx(0.2)
    assert Scene.from_boxes([], [-1, -1, -1], [2, 2, 2], 0.0).terrain(np.zeros((4, 2))).shape == (
        4,
    )
    with pytest.raises(InputError):
        Heightmap.create(np.full((3, 3), np.nan), (0, 0), 0.1)


def test_geometry_helpers_known_answers():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float)
    d = polygon_signed_distance(np.array([[1.0, 1.0], [3.0, 1.0], [2.0, 1.0]]), sq)
    assert d.tolist() == [1.0, -1.0, 0.0]
    b = box_signed_distance(np.array([[3.0, 4.0, 0.0]]), np.zeros((1, 3)), np.zeros((1, 3)))
    assert b[0, 0] == pytest.approx(5.0)
