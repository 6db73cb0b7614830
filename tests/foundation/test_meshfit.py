"""Collision primitives fitted to meshes: the 5 %/5 mm containment contract, tightness, STL reading.

The fitting is tested on synthetic meshes (no third-party data in the repository); the shipped
geometry is checked against Fourier's real meshes when ``fourier-robot-descriptions`` is installed.
"""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armor_runtime.core.errors import InputError
from armor_runtime.robot.meshfit import (
    SHARE,
    TOL,
    assess,
    distance_outside,
    fit_link,
    primitive_volume,
    read_stl,
)
from armor_runtime.robot.urdf import Primitive


def cylinder_surface(r, length, n, rng):
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(-length / 2, length / 2, n)
    return np.stack([r * np.cos(th), r * np.sin(th), z], 1)


def box_surface(size, n, rng, centre=(0, 0, 0)):
    half = np.asarray(size) / 2
    p = rng.uniform(-half, half, (n, 3))
    ax = rng.integers(0, 3, n)
    p[np.arange(n), ax] = np.where(rng.random(n) < 0.5, -1, 1) * half[ax]
    return p + centre


def test_cylinder_mesh_with_outliers_is_fitted_tightly():
    rng = np.random.default_rng(1)
    pose = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]).T
    core = cylinder_surface(0.04, 0.2, 800, rng) @ pose + [0.01, 0.02, -0.1]
    spikes = rng.normal(0, 0.15, (16, 3))  # 2 % stray vertices far out (a cable clip, a fillet)
    pts = np.vstack([core, spikes])
    fit = fit_link(pts)
    share, worst = assess(fit.primitives, pts)
    assert share <= SHARE and share == pytest.approx(fit.share_outside)
    assert worst > 0.05  # the spikes really are left outside ...
    true_volume = np.pi * 0.04**2 * 0.2
    assert fit.volume < 1.15 * true_volume  # ... and the shape stays close to the cylinder
    # what the spikes leave of the budget is all the core may use
    assert (distance_outside(fit.primitives, core) > TOL).mean() <= (int(SHARE * len(pts)) - 16) / 800


def test_l_shaped_mesh_gets_two_parts_smaller_than_one_box():
    rng = np.random.default_rng(2)
    pts = np.vstack([box_surface((0.3, 0.05, 0.05), 500, rng, (0.15, 0, 0)),
                     box_surface((0.05, 0.05, 0.3), 500, rng, (0.0, 0, 0.15))])
    fit = fit_link(pts)
    assert len(fit.primitives) == 2
    assert assess(fit.primitives, pts)[0] <= SHARE
    assert fit.volume < 0.3 * (0.3 * 0.05 * 0.3)  # far below the L's bounding box


def test_sphere_like_mesh_prefers_a_sphere():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(800, 3))
    pts = 0.1 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0.0, 0.02, 0.09]
    fit = fit_link(pts)
    assert [p.kind for p in fit.primitives] == ["sphere"]
    assert fit.primitives[0].dims[0] == pytest.approx(0.1 - TOL, abs=1.5e-3)  # 5 mm slack used, not more


@settings(max_examples=5, deadline=None)
@given(st.floats(0.02, 0.1), st.permutations([1.0, 1.6, 2.6]), st.floats(0, 3.1), st.integers(0, 10_000))
def test_any_rotated_box_mesh_meets_the_contract(a, ratios, angle, seed):
    # distinct side lengths: the principal axes then find the box's frame (a cube's are arbitrary)
    size = [a * r for r in ratios]
    rng = np.random.default_rng(seed)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    pts = box_surface(size, 400, rng) @ rot.T
    fit = fit_link(pts, search_points=400)
    share, _ = assess(fit.primitives, pts)
    assert share <= SHARE
    assert sum(primitive_volume(p) for p in fit.primitives) <= 1.05 * np.prod(np.asarray(size) + 2 * TOL) + 1e-9


def test_containment_is_measured_against_the_union():
    a = Primitive("box", (0, 0, 0), (0, 0, 0), (0.1, 0.1, 0.1))
    b = Primitive("sphere", (0.2, 0, 0), (0, 0, 0), (0.05,))
    pts = np.array([[0, 0, 0], [0.2, 0, 0.04], [0.06, 0, 0], [0.5, 0, 0]])
    np.testing.assert_allclose(distance_outside([a, b], pts), [0, 0, 0.01, 0.25], atol=1e-12)


def _binary_stl(tris):
    head = b"COLOR=" + b" " * 74 + struct.pack("<I", len(tris))
    return head + b"".join(struct.pack("<12fH", 0, 0, 0, *np.ravel(t), 0) for t in tris)


def test_read_stl_binary_and_ascii(tmp_path):
    tris = [((0, 0, 0), (1, 0, 0), (0, 1, 0)), ((1, 0, 0), (0, 1, 0), (0, 0, 1))]
    (tmp_path / "b.stl").write_bytes(_binary_stl(tris))
    ascii_text = "solid x\n" + "".join(
        "facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {a} {b} {c}\n" for a, b, c in t) + "endloop\nendfacet\n"
        for t in tris) + "endsolid x\n"
    (tmp_path / "a.stl").write_text(ascii_text)
    for name in ("b.stl", "a.stl"):
        v = read_stl(tmp_path / name)
        assert v.shape == (4, 3)  # shared vertices are merged
    (tmp_path / "bad.stl").write_bytes(b"\x00" * 10)
    with pytest.raises(InputError, match="bad.stl: not a binary or ASCII STL"):
        read_stl(tmp_path / "bad.stl")
    with pytest.raises(InputError, match="cannot read mesh"):
        read_stl(tmp_path / "missing.stl")


# -- the shipped geometry against Fourier's meshes (needs the [fourier] extra) -----------
@pytest.fixture(scope="module")
def fourier():
    # A failure, not a skip: `make setup` installs the [fourier] extra (training's dev extra), and a
    # skip here let a geometry regression pass CI unnoticed.
    try:
        import fourier_robot_descriptions  # noqa: F401
    except ImportError:
        pytest.fail("fourier-robot-descriptions is not installed: run 'make setup' (the dev extra pulls in "
                    "armor-runtime[fourier]); the shipped geometry is checked against its meshes")
    from armor_runtime.robot.fourier_import import DEFAULT_BODY, DEFAULT_HAND, FourierModel, description_dir

    assets, _ = description_dir()
    return (FourierModel.load(assets / "urdf" / f"{DEFAULT_BODY}.urdf"),
            FourierModel.load(assets / "urdf" / f"{DEFAULT_HAND}.urdf"))


def test_shipped_geometry_contains_fourier_meshes(fourier, robot):
    from armor_runtime.robot.fourier_import import link_sources, sphere_distance

    body, hand = fourier
    sources = link_sources(robot.urdf.links, body, hand)
    assert {"torso_link", "base_link", "head_yaw_link", "left_thigh_pitch_link", "right_upper_arm_yaw_link",
            "left_hand_yaw_link", "right_end_effector_link"} <= set(sources)
    for link, pairs in sources.items():
        pts = np.vstack([m.vertices(ln, link) for m, ln in pairs])
        share, _ = assess(robot.urdf.links[link].collisions, pts)
        assert share <= SHARE, f"{link}: {share:.1%} of the mesh more than 5 mm outside its primitives"
        sph = (sphere_distance(robot, link, pts) > TOL).mean()
        assert sph <= SHARE, f"{link}: {sph:.1%} of the mesh more than 5 mm outside its spheres"


def test_shipped_links_sit_at_fourier_origins(fourier, robot):
    body, _ = fourier
    _, t = robot.forward_kinematics(np.zeros(14))
    for name in robot.link_names:
        if name in body.pose:  # a link bearing Fourier's name must be at Fourier's place
            ref = body.relative("torso_link", name)
            np.testing.assert_allclose(t[robot.link_index(name)], ref[:3, 3], atol=1e-8, err_msg=name)
