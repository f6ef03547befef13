"""Tiny fake dataset trees in the processed layouts of the official preprocessing (seeded), and
the ground truth they encode, for the converter tests (torchgeo-style generated fake data)."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import cv2
import numpy as np

from gcut3r.io.exr import write_exr

try:  # the optional extra gcut3r[h5]: the HDF5 side files are written when it is installed
    import h5py
except ImportError:
    h5py = None

H, W, N = 24, 32, 6
HAS_H5PY = h5py is not None


def frames(seed: int, n: int = N, metric_scale: float = 1.0):
    """n frames: RGB, depth (0 holes), K, c2w (small forward motion), as the loaders return them."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (n, H, W, 3), dtype=np.uint8)
    depth = (rng.uniform(1.0, 5.0, (n, H, W)) * metric_scale).astype(np.float32)
    depth[:, :2, :3] = 0
    K = np.array([[30.0, 0, 15.5], [0, 31.0, 11.5], [0, 0, 1]], np.float32)
    c2w = np.repeat(np.eye(4, dtype=np.float32)[None], n, 0)
    c2w[:, 2, 3] = 0.1 * np.arange(n)
    c2w[:, 0, 3] = rng.normal(0, 0.01, n)
    return rgb, depth, K, c2w


def _jpg(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 100])


def _png(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def _png16(path: Path, depth: np.ndarray, scale: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.round(depth / scale).astype(np.uint16))


def _npz(path: Path, **arrays) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)


def _npy(path: Path, a: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, a)


def _mm(depth):  # what a uint16 millimetre PNG round trip gives
    return np.round(depth / 1e-3).astype(np.uint16).astype(np.float32) * np.float32(1e-3)


def scannet(root: Path):
    rgb, depth, K, c2w = frames(1)
    d = root / "scans_train" / "scene0000_00"
    names = [f"{i:05d}" for i in range(N)]
    for i, n in enumerate(names):
        _jpg(d / "color" / f"{n}.jpg", rgb[i])
        _png16(d / "depth" / f"{n}.png", depth[i], 1e-3)
        pose = c2w[i].copy()
        if i == 3:
            pose[0, 0] = np.inf  # a frame with a non-finite pose: skipped
        _npz(d / "cam" / f"{n}.npz", intrinsics=K, pose=pose)
    np.savez(d / "new_scene_metadata.npz", images=np.array(names))
    keep = [0, 1, 2, 4, 5]
    return {"scene": "scene0000_00", "depth": _mm(depth[keep]), "K": K, "c2w": c2w[keep], "frames": len(keep)}


def scannetpp(root: Path, scenes: tuple[str, ...] = ("0a5c013435",), splits: dict[str, list[str]] | None = None):
    """ScanNet++ after ``preprocess_scannetpp.py`` and ``generate_set_scannetpp.py``: per scene
    ``new_scene_metadata.npz`` with image *stems* sorted by name (7 DSLR ``DSC*`` then 6 iPhone
    ``frame_*``; one DSLR image listed but not on disk) and pickled collections (object arrays);
    ``all_metadata.npz``; optionally the official lists ``splits/nvs_sem_<split>.txt``."""
    rgb, depth, K, c2w = frames(2, n=2 * N + 1)
    dslr = [f"DSC{i:05d}" for i in range(10, 11 + N)]
    iphone = [f"frame_{10 * i:06d}" for i in range(N)]
    names = dslr + iphone  # the sorted order generate_set_scannetpp writes ("D" < "f")
    missing = dslr[3]
    for scene in scenes:
        d = root / scene
        for i, n in enumerate(names):
            if n != missing:
                _jpg(d / "images" / f"{n}.jpg", rgb[i])
                _png16(d / "depth" / f"{n}.png", depth[i], 1e-3)
        _npz(
            d / "new_scene_metadata.npz",
            images=np.array(names),
            trajectories=c2w,
            intrinsics=np.repeat(K[None], len(names), 0),
            pairs=np.array([[0, 1, 0.9], [1, 2, 0.8]]),
            image_collection={0: [(1, 0.9)], 1: [(2, 0.8)]},  # a pickled dict: never unpickled
            video_collection={0: [1, 2]},
        )
    _npz(root / "all_metadata.npz", scenes=np.array(scenes), images=np.array(names * len(scenes)))
    for split, listed in (splits or {}).items():
        (root / "splits").mkdir(exist_ok=True)
        (root / "splits" / f"nvs_sem_{split}.txt").write_text("".join(f"{s}\n" for s in listed))
    keep = [i for i, n in enumerate(dslr) if n != missing]
    ios = list(range(len(dslr), len(names)))
    return {
        "scene": scenes[0],
        "depth": _mm(depth[keep]),
        "K": K,
        "c2w": c2w[keep],
        "frames": len(keep),
        "dsc": [dslr[i] for i in keep],
        "iphone": iphone,
        "iphone_c2w": c2w[ios],
    }


def arkitscenes(root: Path):
    """ARKitScenes after ``preprocess_arkitscenes.py`` and ``generate_set_arkitscenes.py``:
    ``Training/all_metadata.npz`` listing two scenes, image names ``<scene>_<timestamp>.png`` (with a
    dot in the timestamp), and a sibling ``<root>_highres/Training/<scene>`` serving the second."""
    rgb, depth, K, c2w = frames(3)
    scene, highres = "41069021", "41069025"
    intr = np.tile(np.array([W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.float32), (N, 1))
    for sc in (scene, highres):
        d = root / "Training" / sc
        names = [f"{sc}_{3000.123 + 0.1 * i:.3f}.png" for i in range(N)]
        for i, n in enumerate(names):
            _jpg(d / "vga_wide" / n.replace(".png", ".jpg"), rgb[i])
            _png16(d / "lowres_depth" / n, depth[i], 1e-3)
        _npz(
            d / "new_scene_metadata.npz",
            images=np.array(names),
            trajectories=c2w,
            intrinsics=intr,
            pairs=np.array([[0, 1, 0.9]]),
            image_collection={0: [(1, 0.9)]},
            video_collection={0: [1]},
        )
    _npz(root / "Training" / "all_metadata.npz", scenes=np.array([scene, highres]))
    (root.parent / f"{root.name}_highres" / "Training" / highres).mkdir(parents=True, exist_ok=True)
    return {"scene": scene, "depth": _mm(depth), "K": K, "c2w": c2w, "frames": N, "highres": highres}


WAYMO_SEGMENT = "segment-10017090168044687777_6380_000_6400_000_with_camera_labels.tfrecord"
#: invalid_files.h5 entries, "<camera>_<frame>": frame 2 of camera 1; a camera-5 entry (camera 5 is skipped anyway)
WAYMO_INVALID = ("1_00002", "5_00004")


def waymo(root: Path, segments: tuple[str, ...] = (WAYMO_SEGMENT,), invalid: bool = True):
    """Waymo after ``preprocess_waymo.py``: one folder per segment (named after its tfrecord),
    cameras 1 and 5, and, when h5py can write it, the authors' ``invalid_files.h5`` layout (one group
    per segment with a string dataset ``invalid_pairs``, plus a group of a segment not in the tree)."""
    rgb, depth, K, c2w = frames(4, metric_scale=20.0)  # outdoor LiDAR ranges beyond 65 m
    depth[:, 5:, :] = np.where(np.random.default_rng(0).random((N, H - 5, W)) < 0.8, 0, depth[:, 5:, :])  # sparse
    for seg in segments:
        d = root / seg
        for i in range(N):
            for cam in ("1", "5"):
                stem = f"{i:05d}_{cam}"
                _jpg(d / f"{stem}.jpg", rgb[i])
                write_exr(d / f"{stem}.exr", depth[i])
                _npz(d / f"{stem}.npz", intrinsics=K, cam2world=c2w[i])
    written = invalid and HAS_H5PY
    if written:
        with h5py.File(root / "invalid_files.h5", "w") as f:
            for seg in (*segments, "segment-999_not_in_this_tree.tfrecord"):
                f.create_group(seg).create_dataset("invalid_pairs", data=list(WAYMO_INVALID), dtype=h5py.string_dtype())
    keep = [i for i in range(N) if not (written and f"1_{i:05d}" in WAYMO_INVALID)]
    return {
        "scene": segments[0].removesuffix("_with_camera_labels.tfrecord") + "/1",  # short: tar names <= 100 chars
        "depth": depth[keep],
        "K": K,
        "c2w": c2w[keep],
        "frames": len(keep),
        "frame_ids": [f"{i:05d}_1" for i in keep],
    }


MEGADEPTH_SCENES = ("0001 0", "0015 1")  # 0015: the official val split


def megadepth(root: Path):
    """MegaDepth after ``preprocess_megadepth.py``: ``megadepth_sets_64.npz`` with (K, 65) sets
    and image names as COLMAP writes them (with ``.jpg``), files ``<name>.jpg`` / ``.exr`` / ``.npz``
    (so ``…_o.jpg.jpg``); one train scene and one val scene (0015), 64 images each."""
    n = 64
    rgb, depth, K, c2w = frames(5, n=n)
    images = [f"{1000557903 + 7919 * i}_{i:010x}_o.jpg" for i in range(n)]
    for scene in MEGADEPTH_SCENES:
        d = root.joinpath(*scene.split())
        for i, name in enumerate(images):
            _jpg(d / f"{name}.jpg", rgb[i])
            write_exr(d / f"{name}.exr", depth[i])
            _npz(d / f"{name}.npz", intrinsics=K, cam2world=c2w[i])
    sets = np.array([[k, *range(n)] for k in range(len(MEGADEPTH_SCENES))])
    _npz(root / "megadepth_sets_64.npz", scenes=np.array(MEGADEPTH_SCENES), images=np.array(images), sets=sets)
    return {"scene": MEGADEPTH_SCENES[0], "depth": depth, "K": K, "c2w": c2w, "frames": n, "unordered": True}


def outdoor(depth: np.ndarray, seed: int):
    """(raw depth, sky) of outdoor MVS frames: the top 8 rows (one JPEG block row) are sky holding
    large finite depths (100-350), 4 pixels per frame are 60 m outliers, one pixel is +inf, one sky
    pixel is NaN and one pixel is 450 (beyond Map-free's 400 m limit)."""
    rng = np.random.default_rng(seed)
    raw = depth.copy()
    sky = np.zeros(raw.shape, bool)
    sky[:, :8, :] = True
    raw[sky] = rng.uniform(100.0, 350.0, int(sky.sum())).astype(np.float32)
    for i in range(len(raw)):
        raw[i, rng.integers(9, 12, 4), rng.integers(0, W, 4)] = 60.0
    raw[:, 12, 20] = np.inf
    raw[:, 3, 5] = np.nan
    raw[:, 15, 25] = 450.0
    return raw, sky


def _mask_png(path: Path, mask: np.ndarray) -> None:
    """A single-channel 8-bit mask PNG (0 / 255)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), mask.astype(np.uint8) * 255)


def dl3dv(root: Path):
    """DL3DV, the authors' release: 1-channel ``sky_mask/`` and ``outlier_mask/`` PNGs named like the
    RGB; the outlier block overlaps the sky (rows 6-7), where the official loader makes it invalid."""
    rgb, depth, K, c2w = frames(6)
    raw, sky = outdoor(depth, 16)
    outlier = np.zeros(raw.shape, bool)
    outlier[:, 6:10, 10:14] = True
    d = root / "1K" / "0a1b2c3d4e5f60718293a4b5c6d7e8f90a1b2c3d4e5f60718293a4b5c6d7e8f9" / "dense"
    for i in range(N):
        n = f"frame_{i + 1:05d}"
        _png(d / "rgb" / f"{n}.png", rgb[i])
        _npy(d / "depth" / f"{n}.npy", raw[i])
        _npz(d / "cam" / f"{n}.npz", intrinsic=K, pose=c2w[i])
        _mask_png(d / "sky_mask" / f"{n}.png", sky[i])
        _mask_png(d / "outlier_mask" / f"{n}.png", outlier[i])
    scene = str(d.parent.relative_to(root))
    return {"scene": scene, "raw": raw, "sky": sky, "outlier": outlier, "K": K, "c2w": c2w, "frames": N}


def co3d(root: Path, wild: bool = False):
    rgb, depth, K, c2w = frames(7 if not wild else 8)
    cat, seq = ("apple", "110_13051_23361") if not wild else ("box", "scenes/scene_001")
    d = root / cat / seq
    ids = list(range(N))
    maxd = float(depth.max())
    expected = []
    for i in ids:
        if wild:
            _jpg(d / "rgb" / f"{i:05d}.jpg", rgb[i])
            _png16(d / "depth" / f"{i:05d}.png", depth[i], 1e-3)
            _npz(d / "metadata" / f"{i:05d}.npz", camera_intrinsics=K, camera_pose=c2w[i])
            expected.append(_mm(depth[i]))
        else:
            _jpg(d / "images" / f"frame{i:06d}.jpg", rgb[i])
            q = np.round(depth[i] / maxd * 65535).astype(np.uint16)
            (d / "depths").mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(d / "depths" / f"frame{i:06d}.jpg.geometric.png"), q)
            _npz(
                d / "images" / f"frame{i:06d}.npz",
                camera_pose=c2w[i],
                camera_intrinsics=K,
                maximum_depth=np.float32(maxd),
            )
            expected.append(q.astype(np.float32) * np.float32(maxd / 65535.0))
    (root / "selected_seqs_train.json").write_text(json.dumps({cat: {seq: ids}}))
    return {"scene": f"{cat}/{seq}", "depth": np.stack(expected), "K": K, "c2w": c2w, "frames": N}


def wildrgbd(root: Path):
    return co3d(root, wild=True)


def mapfree(root: Path):
    """Map-free after the official preprocessing plus the authors' depths and masks: 1-channel JPEG
    ``sky_mask/`` (sky on a JPEG block row, so it decodes exactly) and the per-scene ``metadata.pkl``
    of image groups (a pickle, which the converter must never open)."""
    rgb, depth, K, c2w = frames(9)
    raw, sky = outdoor(depth, 19)
    d = root / "s00000" / "dense0"
    for i in range(N):
        n = f"frame_{i:05d}"
        _jpg(d / "rgb" / f"{n}.jpg", rgb[i])
        _npy(d / "depth" / f"{n}.npy", raw[i])
        _npz(d / "cam" / f"{n}.npz", intrinsic=K, pose=c2w[i])
        (d / "sky_mask").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(d / "sky_mask" / f"{n}.jpg"), sky[i].astype(np.uint8) * 255, [cv2.IMWRITE_JPEG_QUALITY, 100])
    groups = {(0, i): [((0, j), 0.5) for j in range(N) if j != i] for i in range(N)}
    (root / "s00000" / "metadata.pkl").write_bytes(pickle.dumps(groups))
    return {"scene": "s00000/dense0", "raw": raw, "sky": sky, "far": 400.0, "K": K, "c2w": c2w, "frames": N}


def tartanair(root: Path):
    """TartanAir after the official preprocessing: the sky row is rendered at 2000 m (>= 1000: sky)."""
    rgb, depth, K, c2w = frames(10)
    depth[:, 0, :] = 2000.0  # sky
    depth[:, 5, 7] = np.nan
    d = root / "abandonedfactory" / "Easy" / "P000"
    for i in range(N):
        _png(d / f"{i:06d}_rgb.png", rgb[i])
        _npy(d / f"{i:06d}_depth.npy", depth[i])
        _npz(d / f"{i:06d}_cam.npz", camera_pose=c2w[i], camera_intrinsics=K)
    scene = "abandonedfactory/Easy/P000"
    return {"scene": scene, "raw": depth, "sky": depth >= 1000, "K": K, "c2w": c2w, "frames": N}


BLENDEDMVS_SCENE = "5a3ca9cb270f0e3f14d0eddb"


def blendedmvs(root: Path, overlap: bool = False):
    """BlendedMVS after ``preprocess_blendedmvs.py``; with ``overlap`` (needs h5py) also the
    authors' ``new_overlap.h5``: the scene's group lists 5 of the 6 images (not ``00000003``) and a
    sparse score matrix."""
    rgb, depth, K, c2w = frames(11)
    d = root / BLENDEDMVS_SCENE
    names = [f"{i:08d}" for i in range(N)]
    for i, n in enumerate(names):
        _jpg(d / f"{n}.jpg", rgb[i])
        write_exr(d / f"{n}.exr", depth[i])
        _npz(d / f"{n}.npz", intrinsics=K, R_cam2world=c2w[i][:3, :3], t_cam2world=c2w[i][:3, 3])
    truth = {"scene": BLENDEDMVS_SCENE, "depth": depth, "K": K, "c2w": c2w, "frames": N, "unordered": True}
    if overlap:
        listed = [0, 1, 2, 4, 5]
        scores = np.zeros((len(listed), len(listed)), np.float32)
        rows, cols = np.array([0, 1, 1, 2, 3, 4, 4]), np.array([1, 0, 2, 1, 4, 3, 0])
        scores[rows, cols] = np.array([0.9, 0.9, 0.5, 0.5, 0.15, 0.15, 0.3], np.float32)
        with h5py.File(root / "new_overlap.h5", "w") as f:
            g = f.create_group(BLENDEDMVS_SCENE)
            g.create_dataset("basenames", data=[names[i].encode() for i in listed])
            g.create_dataset("indices", data=np.stack([rows, cols]))
            g.create_dataset("values", data=scores[rows, cols])
            g.attrs["shape"] = scores.shape
        truth.update(
            depth=depth[listed],
            c2w=c2w[listed],
            frames=len(listed),
            scores=scores,
            frame_ids=[names[i] for i in listed],
        )
    return truth


def hypersim(root: Path):
    rgb, depth, K, c2w = frames(12)
    d = root / "ai_001_001" / "cam_00"
    for i in range(N):
        _png(d / f"{i:06d}_rgb.png", rgb[i])
        _npy(d / f"{i:06d}_depth.npy", depth[i])
        _npz(d / f"{i:06d}_cam.npz", intrinsics=K, pose=c2w[i])
    return {"scene": "ai_001_001/cam_00", "depth": depth, "K": K, "c2w": c2w, "frames": N}


def folder(root: Path):
    rgb, depth, K, c2w = frames(13)
    for i in range(N):
        _png(root / "images" / f"{i:05d}.png", rgb[i])
        _png16(root / "depth" / f"{i:05d}.png", depth[i], 1e-3)
    np.savetxt(root / "K.txt", K)
    np.savetxt(root / "poses.txt", c2w.reshape(N, 16))
    return {"scene": root.name, "depth": _mm(depth), "K": K, "c2w": c2w, "frames": N}


def tum(root: Path):
    rgb, depth, K, c2w = frames(14)
    rgb_lines, depth_lines, gt = [], [], []
    for i in range(N):
        t = 1305031102.0 + 0.1 * i
        _png(root / "rgb" / f"{t:.6f}.png", rgb[i])
        _png16(root / "depth" / f"{t + 0.005:.6f}.png", depth[i], 1 / 5000)
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
        depth_lines.append(f"{t + 0.005:.6f} depth/{t + 0.005:.6f}.png")
        tx, ty, tz = c2w[i][:3, 3]
        gt.append(f"{t + 0.003:.4f} {tx} {ty} {tz} 0 0 0 1")
    for name, lines in (("rgb.txt", rgb_lines), ("depth.txt", depth_lines), ("groundtruth.txt", gt)):
        (root / name).write_text("# timestamp data\n" + "\n".join(lines) + "\n")
    np.savetxt(root / "K.txt", K)
    expected = np.round(depth / (1 / 5000)).astype(np.uint16).astype(np.float32) * np.float32(1 / 5000)
    return {"scene": root.name, "depth": expected, "K": K, "c2w": c2w, "frames": N}


def sevenscenes(root: Path):
    rgb, depth, _K, c2w = frames(15)
    # 7-Scenes has one fixed K for its 640 x 480 frames: the fake frames get that size (the
    # converter refuses a K whose principal point lies outside the image)
    rgb, depth = (x.repeat(20, axis=1).repeat(20, axis=2) for x in (rgb, depth))
    d = root / "chess" / "seq-01"
    for i in range(N):
        n = f"frame-{i:06d}"
        _png(d / f"{n}.color.png", rgb[i])
        q = np.round(depth[i] / 1e-3).astype(np.uint16)
        q[0, 0] = 65535  # invalid in 7-Scenes
        d.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(d / f"{n}.depth.png"), q)
        np.savetxt(d / f"{n}.pose.txt", c2w[i])
    expected = _mm(depth)
    expected[:, 0, 0] = 0
    K7 = np.array([[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1]], np.float32)
    return {"scene": "chess/seq-01", "depth": expected, "K": K7, "c2w": c2w, "frames": N}


BUILDERS = {
    "scannet": scannet,
    "scannetpp": scannetpp,
    "arkitscenes": arkitscenes,
    "waymo": waymo,
    "megadepth": megadepth,
    "dl3dv": dl3dv,
    "co3d": co3d,
    "wildrgbd": wildrgbd,
    "mapfree": mapfree,
    "tartanair": tartanair,
    "blendedmvs": blendedmvs,
    "hypersim": hypersim,
    "folder": folder,
    "tum": tum,
    "7scenes": sevenscenes,
}
