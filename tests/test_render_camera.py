"""Camera framing, orbit angles, settings validation and materials (no GL needed)."""

import math

import numpy as np
import pytest

from fapstream.errors import ConfigError
from fapstream.face.rig import PART_NAMES
from fapstream.render import DEFAULT_MATERIALS, CameraSettings, Material, RenderSettings, check_size, material_for
from fapstream.render.camera import orbit_rotation, resolve_camera
from fapstream.render.lights import PRESETS, light_pose
from fapstream.testing import sphere_mesh


def _project(view, points):
    """Normalised device x, y of (N, 3) world points (inside the picture when both are within -1..1)."""
    world_to_cam = np.linalg.inv(view.pose)
    p = (world_to_cam[:3, :3] @ points.T).T + world_to_cam[:3, 3]
    depth = -p[:, 2]
    t = math.tan(view.yfov / 2)
    return p[:, 0] / (depth * t * view.aspect), p[:, 1] / (depth * t), depth


def test_front_view_looks_down_minus_z_with_x_to_the_right():
    _, verts = sphere_mesh(2)
    view = resolve_camera(CameraSettings(), verts, None, 4 / 3)
    np.testing.assert_allclose(view.pose[:3, :3], np.eye(3), atol=1e-12)
    assert view.position[2] > 1
    assert abs(view.position[0]) < 1e-9
    x, y, _ = _project(view, np.array([[1.0, 0, 0], [0, 1.0, 0]]))
    assert x[0] > 0
    assert y[1] > 0  # the face's own left (+x) is on the right of the picture, +y is up


@pytest.mark.parametrize("yaw,pitch", [(0, 0), (35, 0), (-60, 20), (90, -30), (180, 45)])
@pytest.mark.parametrize("aspect", [4 / 3, 0.75])
def test_auto_framing_fits_everything_snugly(yaw, pitch, aspect):
    _, verts = sphere_mesh(3)
    verts = verts * np.array([0.8, 1.2, 0.9]) + np.array([3.0, -2.0, 1.0])
    view = resolve_camera(CameraSettings(yaw_deg=yaw, pitch_deg=pitch), verts, None, aspect)
    x, y, depth = _project(view, verts)
    extent = max(np.abs(x).max(), np.abs(y).max())
    margin = CameraSettings().margin
    assert extent <= 1 / margin + 1e-9  # everything inside, with the margin
    assert extent > 1 / margin - 0.02  # and no further away than needed
    assert view.znear < depth.min()
    assert depth.max() < view.zfar
    np.testing.assert_allclose(view.target, (verts.min(0) + verts.max(0)) / 2)


def test_yaw_and_pitch_move_the_camera_the_documented_way():
    r = orbit_rotation(30, 0)
    assert r[0, 2] > 0  # positive yaw: camera toward +x (the face's left)
    r = orbit_rotation(0, 30)
    assert r[1, 2] > 0  # positive pitch: camera above, looking down
    np.testing.assert_allclose(orbit_rotation(20, 10) @ orbit_rotation(20, 10).T, np.eye(3), atol=1e-12)


def test_frame_vertices_target_and_distance():
    _, verts = sphere_mesh(2)
    top = np.flatnonzero(verts[:, 1] > 0.5)
    view = resolve_camera(CameraSettings(), verts, top, 1.0)
    assert view.target[1] > 0.5
    x, y, _ = _project(view, verts[top])
    assert max(np.abs(x).max(), np.abs(y).max()) < 1
    fixed = resolve_camera(CameraSettings(distance=10, target=(0, 0, 0)), verts, None, 1.0)
    np.testing.assert_allclose(fixed.position, [0, 0, 10])
    with pytest.raises(ConfigError, match="frame_vertices"):
        resolve_camera(CameraSettings(), verts, np.array([], int), 1.0)


def test_lights_follow_the_camera():
    key = PRESETS["three-point"][0]
    pose = np.eye(4)
    pose[:3, :3] = orbit_rotation(90, 0)
    lp = light_pose(key.toward, pose)
    np.testing.assert_allclose(lp[:3, 2], pose[:3, :3] @ np.array(key.toward), atol=1e-12)
    np.testing.assert_allclose(lp[:3, :3].T @ lp[:3, :3], np.eye(3), atol=1e-12)
    names = [s.name for s in PRESETS["three-point"]]
    assert names == ["key", "fill", "rim"]
    rim = PRESETS["three-point"][2]
    assert rim.toward[2] < 0  # behind the subject


@pytest.mark.parametrize("w,h", [(641, 480), (640, 470), (0, 480), (-16, 16), (640.5, 480)])
def test_sizes_must_be_multiples_of_16(w, h):
    with pytest.raises(ConfigError, match=f"size {w}x{h}: width and height must be"):
        check_size(w, h)
    with pytest.raises(ConfigError, match="multiples of 16"):
        RenderSettings(width=w, height=h).check()


def test_settings_validation_names_the_field():
    assert RenderSettings().check().size == (640, 480)
    for bad, field in [(dict(msaa=3), "msaa"), (dict(gl="glx"), "render.gl"), (dict(lights="disco"), "lights"),
                       (dict(background=(2, 0, 0)), "background"), (dict(shading="toon"), "shading"),
                       (dict(normals="volume"), "normals"), (dict(camera=CameraSettings(fov_deg=0)), "fov_deg"),
                       (dict(camera=CameraSettings(pitch_deg=95)), "pitch_deg")]:
        with pytest.raises(ConfigError, match=field):
            RenderSettings(**bad).check()


def test_every_rig_part_has_a_plausible_opaque_material():
    for name in PART_NAMES:
        m = material_for(name)
        assert m is DEFAULT_MATERIALS[name]
        m.check(name)
    lum = {n: sum(DEFAULT_MATERIALS[n].color) / 3 for n in PART_NAMES}
    assert lum["mouth"] < 0.2
    assert lum["pupil"] < 0.1
    assert lum["lashes"] < 0.1  # dark parts are dark
    assert lum["sclera"] > 0.85
    assert lum["teeth"] > 0.8  # light parts are light
    skin = DEFAULT_MATERIALS["skin"].color
    assert skin[0] > skin[1] > skin[2]  # warm
    assert material_for("earring") is DEFAULT_MATERIALS["skin"]  # unknown names render as skin


def test_material_overrides():
    m = material_for("lips", {"lips": {"color": (1, 0, 0)}})
    assert m.color == (1.0, 0.0, 0.0)
    assert m.roughness == DEFAULT_MATERIALS["lips"].roughness
    assert material_for("x", {"skin": Material((0.1, 0.2, 0.3))}).color == (0.1, 0.2, 0.3)
    with pytest.raises(ConfigError, match="render.materials.lips: unknown field"):
        material_for("lips", {"lips": {"colour": (1, 0, 0)}})
    with pytest.raises(ConfigError, match="render.materials.lips.color"):
        material_for("lips", {"lips": {"color": (2, 0, 0)}})
