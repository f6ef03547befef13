"""The geometry module: torch and numpy twins pinned to each other, and to scipy / evo where they
overlap (quaternions, axis-angle, angles, TUM files)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from gcut3r import geometry as G
from gcut3r.io.tum import c2w_to_tum_row, read_tum, tum_row_to_c2w, write_tum


def _quats(n: int = 16, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _poses(n: int = 4, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return T


def test_quaternions_agree_with_scipy_and_each_other():
    q = _quats()  # [w, x, y, z]
    ref = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # scipy: scalar last
    torch_m = G.quaternion_to_matrix(torch.from_numpy(q)).numpy()
    np_m = np.stack([G.quaternion_to_matrix_np(x) for x in q])
    np.testing.assert_allclose(torch_m, ref, atol=1e-12)
    np.testing.assert_allclose(np_m, ref, atol=1e-12)
    back = G.matrix_to_quaternion(torch.from_numpy(ref)).numpy()
    np.testing.assert_allclose(np.abs(back), np.abs(q), atol=1e-9)  # q and -q are one rotation
    assert (back[:, 0] >= 0).all()
    np.testing.assert_allclose(G.quaternion_to_matrix_np(3 * q[0]), ref[0], atol=1e-12)  # any length
    with pytest.raises(ValueError, match="zero or non-finite"):
        G.quaternion_to_matrix_np([0, 0, 0, 0])


def test_axis_angle_and_angles_agree_with_scipy():
    rng = np.random.default_rng(2)
    axes = rng.normal(size=(8, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(-3, 3, size=8)
    ref = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    t = G.axis_angle_to_matrix(torch.from_numpy(axes), torch.from_numpy(angles)).numpy()
    n = np.stack([G.axis_angle_to_matrix_np(a, x) for a, x in zip(axes, angles, strict=True)])
    np.testing.assert_allclose(t, ref, atol=1e-12)
    np.testing.assert_allclose(n, ref, atol=1e-12)
    np.testing.assert_allclose(G.rotation_angle_deg_np(ref), np.degrees(np.abs(angles)), atol=1e-9)


def test_random_rotations_have_the_asked_spread():
    R = G.random_rotation(20000, 2.0, torch.Generator().manual_seed(0)).double().numpy()
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.tile(np.eye(3), (20000, 1, 1)), atol=1e-5)
    angle = G.rotation_angle_deg_np(R)  # |N(0, 2)| degrees: mean 2 sqrt(2 / pi)
    assert abs(angle.mean() - 2 * math.sqrt(2 / math.pi)) < 0.03
    again = G.random_rotation(20000, 2.0, torch.Generator().manual_seed(0)).double().numpy()
    assert np.array_equal(R, again)


def test_rigid_transforms_torch_and_numpy():
    T = _poses()
    rel = G.relative_pose(torch.from_numpy(T), torch.from_numpy(T[0]).expand(4, 4, 4)).numpy()
    np.testing.assert_allclose(rel, G.relative_pose_np(T, T[0]), atol=1e-12)
    np.testing.assert_allclose(rel[0], np.eye(4), atol=1e-12)
    pts = np.random.default_rng(3).normal(size=(4, 5, 6, 3))
    t = G.apply_rigid(torch.from_numpy(T), torch.from_numpy(pts)).numpy()
    n = np.stack([G.apply_rigid_np(T[i], pts[i]) for i in range(4)])
    np.testing.assert_allclose(t, n, atol=1e-12)


def test_unprojection_torch_numpy_and_rays():
    rng = np.random.default_rng(4)
    depth = rng.uniform(0.5, 4, size=(6, 8)).astype(np.float32)
    K = np.array([[7.0, 0, 3.6], [0, 6.5, 2.4], [0, 0, 1]])
    cam = G.unproject_depth_np(depth, K)
    t = G.unproject_depth(torch.from_numpy(depth)[None].double(), torch.from_numpy(K)[None]).numpy()[0]
    np.testing.assert_allclose(cam, t, atol=1e-12)
    rays = G.camera_rays(torch.tensor(K, dtype=torch.float32)[None], 6, 8)[0].double().numpy()
    np.testing.assert_allclose(cam, rays * depth[..., None], atol=1e-5)  # z = 1 rays times depth
    uv = cam @ K.T
    _, u = np.mgrid[0:6, 0:8]
    np.testing.assert_allclose(uv[..., 0] / uv[..., 2], u, atol=1e-12)  # pixel centres at integers
    T = _poses(1)[0]
    world = G.depth_to_world_np(depth, K, T)
    np.testing.assert_allclose(G.apply_rigid_np(np.linalg.inv(T), world), cam, atol=1e-9)


@pytest.mark.parametrize("size", [512, 224])
def test_image_transform_moves_k_and_pixels_consistently(size):
    t = G.plan_transform(640, 480, size=size)
    K = np.array([[500.0, 0.3, 318.2], [0, 505.0, 241.7], [0, 0, 1]])
    np.testing.assert_allclose(t.intrinsics_to_input(t.intrinsics(K)), K, atol=1e-9)
    X = np.random.default_rng(5).normal(size=(20, 3)) + np.array([0.0, 0.0, 4.0])
    uv_in = (X @ K.T)[:, :2] / X[:, 2:]
    K_out = t.intrinsics(K)
    uv_out = (X @ K_out.T)[:, :2] / X[:, 2:]
    np.testing.assert_allclose(t.pixels(uv_in), uv_out, atol=1e-9)  # points follow the image like K
    mask = np.zeros((480, 640), bool)
    mask[100:200, 300:400] = True
    small = t.nearest(mask)
    assert small.dtype == bool and small.shape == t.out_size[::-1]


def test_image_normalisation_round_trip():
    rgb = np.arange(256, dtype=np.uint8).reshape(16, 16)[..., None].repeat(3, axis=2)
    a = G.to_model_image(rgb)
    b = G.to_model_image_tensor(rgb).numpy()
    assert np.array_equal(a, b) and a.min() == -1 and a.max() == 1
    assert np.array_equal(G.from_model_image(a), rgb)  # every grey level back exactly
    assert np.array_equal(G.from_model_image(torch.from_numpy(a)), rgb)


def test_tum_round_trip_and_evo(tmp_path):
    T = _poses(5)
    stamps = [1305031102.175304 + 0.1 * i for i in range(5)]
    write_tum(tmp_path / "t.txt", stamps, list(T))
    got_t, got_T = read_tum(tmp_path / "t.txt")
    np.testing.assert_allclose(got_t, stamps, atol=1e-6)
    np.testing.assert_allclose(got_T, T, atol=1e-8)
    np.testing.assert_allclose(tum_row_to_c2w(c2w_to_tum_row(T[2])), T[2], atol=1e-12)
    from evo.tools import file_interface

    traj = file_interface.read_tum_trajectory_file(str(tmp_path / "t.txt"))
    np.testing.assert_allclose(np.stack(traj.poses_se3), T, atol=1e-8)


def test_ray_maps_follow_the_official_convention_in_torch_and_numpy():
    K = G.pinhole_np(50.0, 40.0, 31.0, 23.0)
    T = _poses(1, seed=3)[0]
    rm_np = G.ray_map_np(K, T, 48, 64)
    rm = G.ray_map(torch.from_numpy(K)[None], torch.from_numpy(T)[None], 48, 64)[0].numpy()
    assert rm.shape == rm_np.shape == (48, 64, 6)
    np.testing.assert_allclose(rm, rm_np, atol=1e-6)
    # channels 0:3 the camera centre everywhere; 3:6 unit(R K^-1 [u, v, 1] + t) at pixel (u, v) = (10, 5)
    np.testing.assert_allclose(rm_np[..., :3], np.broadcast_to(T[:3, 3], (48, 64, 3)), atol=1e-6)
    d = T[:3, :3] @ np.array([(10 - 31.0) / 50.0, (5 - 23.0) / 40.0, 1.0]) + T[:3, 3]
    np.testing.assert_allclose(rm_np[5, 10, 3:], d / np.linalg.norm(d), atol=1e-6)
    # the first camera itself: the centre is 0 and the principal point looks along +z
    first = G.ray_map_np(K, np.eye(4), 48, 64)
    np.testing.assert_allclose(first[23, 31], [0, 0, 0, 0, 0, 1], atol=1e-7)
