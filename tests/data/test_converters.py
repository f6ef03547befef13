"""Every converter on a tiny fake tree of its dataset's processed layout: convert to shards, read
back, compare with the values the tree encodes (depth in metres, intrinsics, poses, sky); then the
official loaders' rules one by one (sky / outlier / percentile order, masks, invalid Waymo frames,
HDF5 side files, held-out splits), each checked with exact numbers."""

from __future__ import annotations

import pickle
import sys

import cv2
import numpy as np
import pytest
import webdataset as wds
from fake_trees import (
    BLENDEDMVS_SCENE,
    BUILDERS,
    MEGADEPTH_SCENES,
    WAYMO_SEGMENT,
    H,
    N,
    W,
    blendedmvs,
    dl3dv,
    mapfree,
    megadepth,
    scannetpp,
    waymo,
)

from datamodules.convert import convert
from datamodules.converters.base import get_converter, list_converters
from datamodules.converters.rules import read_official_mask
from datamodules.shards.format import decode_clip, depth_scale_for
from datamodules.shards.writer import read_index
from gcut3r.errors import ConfigError, InputError, MissingFileError


def test_all_twelve_datasets_and_three_generic_readers_exist():
    paper = {
        "scannet",
        "scannetpp",
        "arkitscenes",
        "waymo",
        "megadepth",
        "dl3dv",
        "co3d",
        "wildrgbd",
        "mapfree",
        "tartanair",
        "blendedmvs",
        "hypersim",
    }
    assert paper | {"folder", "tum", "7scenes"} == set(list_converters())


def official_order(raw, sky, outlier=None, far=None, q=98.0):
    """What the official Map-free / DL3DV / TartanAir loaders make of (F, H, W) raw depth, written
    out frame by frame in their order: sky -> -1, outlier -> 0 (even on sky), > far -> 0,
    non-finite -> 0, then > the q-th percentile of the positive values (sky is negative, so not
    among them) -> 0. Returns (F, H, W) float32: > 0 valid, 0 invalid, -1 sky."""
    out = []
    for i in range(len(raw)):
        d = np.asarray(raw[i], np.float32)
        d = np.where(sky[i], np.float32(-1), d)
        if outlier is not None:
            d = np.where(outlier[i], np.float32(0), d)
        if far is not None:
            d = np.where(d > far, np.float32(0), d)
        d = np.where(np.isfinite(d), d, np.float32(0))
        positive = d[d > 0]
        cut = np.percentile(positive, q) if positive.size else 0
        out.append(np.where(d > cut, np.float32(0), d))
    return np.stack(out)


def _read_all(out):
    index = read_index(out)
    clips = []
    for shard in index["shards"]:
        for sample in wds.WebDataset(str(out / shard["file"]), shardshuffle=False, empty_check=False):
            clips.append(decode_clip(sample))
    return index, clips


def _convert(tmp_path, name, build, split="train"):
    root = tmp_path / "root"
    root.mkdir()
    truth = build(root)
    out = tmp_path / "shards"
    index = convert(name, root, out, split=split, clip_length=N, frame_step=1, samples_per_shard=2, progress=False)
    _, clips = _read_all(out)
    return root, truth, index, clips


@pytest.mark.filterwarnings("ignore:.*invalid_files.h5 is missing")
@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_converter_on_a_fake_tree(tmp_path, name):
    _, truth, index, clips = _convert(tmp_path, name, BUILDERS[name])
    assert index["dataset"] == name and index["samples"] >= 1
    clip = next(c for c in clips if c.scene == truth["scene"])
    assert len(clip) == truth["frames"]
    if "frame_ids" in truth:
        assert clip.frame_ids == truth["frame_ids"]
    np.testing.assert_allclose(clip.intrinsics[0], truth["K"], rtol=1e-6)
    np.testing.assert_allclose(clip.c2w, truth["c2w"], atol=1e-6)
    depth = np.stack(clip.depth)
    if "raw" in truth:  # the official sky / outlier / percentile rules on the raw depth
        official = official_order(truth["raw"], truth["sky"], truth.get("outlier"), truth.get("far"))
        expected = np.where(official > 0, official, np.float32(0))
        assert clip.sky is not None
        np.testing.assert_array_equal(np.stack(clip.sky), official < 0)
    else:
        expected = truth["depth"]
    if index["depth_format"] == "npy":
        np.testing.assert_array_equal(depth, expected.astype(np.float32))
    else:  # the shard's own 16-bit quantisation: at most half a step (plus float32 rounding)
        step = depth_scale_for(list(expected), clip.is_metric)
        ulp = float(np.spacing(np.float32(expected.max())))
        np.testing.assert_allclose(depth, expected, atol=0.5 * step * 1.001 + 4 * ulp, rtol=0)
    assert clip.is_video == (not truth.get("unordered", False))
    if truth.get("unordered"):
        assert name != "blendedmvs" or (clip.overlap is not None and clip.overlap.shape == (len(clip), len(clip)))


# ---------------------------------------------------------------------- sky / outliers / masks
@pytest.mark.parametrize("name, build", [("mapfree", mapfree), ("dl3dv", dl3dv)])
def test_sky_is_left_out_of_the_percentile_so_60m_outliers_are_cut(tmp_path, name, build):
    _, truth, _, clips = _convert(tmp_path, name, build)
    raw, sky = truth["raw"], truth["sky"]
    (clip,) = clips
    depth, got_sky = np.stack(clip.depth), np.stack(clip.sky)
    outliers = raw == 60.0
    assert outliers.sum() >= N
    # the data tells the orders apart: with the sky depths counted, the cut would lie above 60 m
    for i in range(N):
        finite = raw[i][np.isfinite(raw[i]) & (raw[i] > 0) & (raw[i] <= truth.get("far", np.inf))]
        assert np.percentile(finite, 98) > 60.0
    assert (depth[outliers] == 0).all() and not got_sky[outliers].any()
    official = official_order(raw, sky, truth.get("outlier"), truth.get("far"))
    np.testing.assert_array_equal(depth, np.where(official > 0, official, 0).astype(np.float32))
    np.testing.assert_array_equal(got_sky, official < 0)
    assert (got_sky == (sky & ~truth.get("outlier", np.zeros_like(sky)))).all()
    assert (depth[:, 12, 20] == 0).all()  # +inf: invalid
    assert got_sky[:, 3, 5].all()  # NaN under the sky mask: sky
    assert (depth[:, 15, 25] == 0).all()  # 450: beyond Map-free's 400 m, or DL3DV's percentile


def test_dl3dv_sky_and_outlier_is_invalid_not_sky(tmp_path):
    _, truth, _, (clip,) = _convert(tmp_path, "dl3dv", dl3dv)
    both = truth["sky"] & truth["outlier"]
    assert both.sum() == N * 2 * 4  # rows 6-7, columns 10-13 of every frame
    depth, sky = np.stack(clip.depth), np.stack(clip.sky)
    assert (depth[both] == 0).all() and not sky[both].any()
    assert (depth[truth["outlier"]] == 0).all()
    assert sky[truth["sky"] & ~truth["outlier"]].all()


def test_masks_are_read_single_channel_and_unchanged(tmp_path):
    grey = np.zeros((H, W), np.uint16)
    grey[0, :4] = [126, 127, 200, 65535]  # 16-bit values compare as they are (a grey conversion would halve them)
    cv2.imwrite(str(tmp_path / "m16.png"), grey)
    got = read_official_mask(tmp_path / "m16.png", (H, W), "fix")
    assert got[0, :4].tolist() == [False, True, True, True] and got.sum() == 3
    same = np.repeat((grey > 126).astype(np.uint8)[..., None] * 255, 3, -1)
    cv2.imwrite(str(tmp_path / "rgb_same.png"), same)
    np.testing.assert_array_equal(read_official_mask(tmp_path / "rgb_same.png", (H, W), "fix"), grey > 126)
    colour = same.copy()
    colour[5, 5] = (0, 255, 0)
    cv2.imwrite(str(tmp_path / "colour.png"), colour)
    with pytest.raises(InputError, match=r"colour\.png.*greyscale"):
        read_official_mask(tmp_path / "colour.png", (H, W), "fix")
    with pytest.raises(InputError, match=r"m16\.png is 32x24"):
        read_official_mask(tmp_path / "m16.png", (H + 1, W), "fix")
    with pytest.raises(MissingFileError, match=r"none\.png does not exist; get the masks"):
        read_official_mask(tmp_path / "none.png", (H, W), "get the masks")


@pytest.mark.parametrize("name, build, mask", [("mapfree", mapfree, "sky_mask"), ("dl3dv", dl3dv, "outlier_mask")])
def test_a_missing_mask_is_an_error_not_sky_kept_as_depth(tmp_path, name, build, mask):
    root = tmp_path / "root"
    root.mkdir()
    build(root)
    path = next(root.rglob(f"{mask}/*"))
    path.unlink()
    conv = get_converter(name)(root, clip_length=N, frame_step=1)
    (ref,) = conv.clips()
    with pytest.raises(MissingFileError, match=f"{mask}/{path.name} does not exist; download the authors'"):
        conv.load_clip(ref)


def test_mapfree_never_unpickles_metadata_pkl(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a pickle was opened")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "Unpickler", refuse)
    root, _, index, _ = _convert(tmp_path, "mapfree", mapfree)
    assert (root / "s00000" / "metadata.pkl").is_file() and index["samples"] == 1


# ---------------------------------------------------------------------- HDF5 side files
SHORT = "segment-10017090168044687777_6380_000_6400_000"  # WAYMO_SEGMENT without _with_camera_labels.tfrecord


def _waymo_frames(root, **kw):
    conv = get_converter("waymo")(root, **kw)
    return {s: conv.frames(s) for s in conv.scenes()}


def test_waymo_skips_the_frames_of_invalid_files_h5(tmp_path):
    pytest.importorskip("h5py")
    truth = waymo(tmp_path)
    assert (tmp_path / "invalid_files.h5").is_file()
    frames = _waymo_frames(tmp_path)
    # camera 5 is never used; frame 00002 of camera 1 is listed as "1_00002"
    assert frames == {truth["scene"]: ["00000_1", "00001_1", "00003_1", "00004_1", "00005_1"]}
    assert truth["frame_ids"] == frames[truth["scene"]] and truth["scene"] == f"{SHORT}/1"


def test_waymo_refuses_an_invalid_files_h5_of_another_layout(tmp_path):
    h5py = pytest.importorskip("h5py")
    waymo(tmp_path, invalid=False)
    with h5py.File(tmp_path / "invalid_files.h5", "w") as f:  # one dataset per segment, not a group
        f.create_dataset(WAYMO_SEGMENT, data=["1_00002"], dtype=h5py.string_dtype())
    with pytest.raises(InputError, match="is not a group holding 'invalid_pairs'"):
        _waymo_frames(tmp_path)


@pytest.mark.parametrize("name", ["waymo", "blendedmvs"])
def test_an_h5_side_file_without_h5py_is_a_clear_error(tmp_path, monkeypatch, name):
    side = {"waymo": "invalid_files.h5", "blendedmvs": "new_overlap.h5"}[name]
    BUILDERS[name](tmp_path)
    (tmp_path / side).write_bytes(b"\x89HDF\r\n\x1a\n")  # there, whatever h5py would make of it
    monkeypatch.setitem(sys.modules, "h5py", None)  # `import h5py` now raises ImportError
    conv = get_converter(name)(tmp_path)
    with pytest.raises(ConfigError, match=rf"{side} .*needs h5py.*pip install 'gcut3r\[h5\]'"):
        conv.clips()


def test_waymo_without_invalid_files_h5_warns_and_keeps_every_frame(tmp_path):
    waymo(tmp_path, invalid=False)
    with pytest.warns(RuntimeWarning, match="invalid_files.h5 is missing"):
        frames = _waymo_frames(tmp_path)
    assert frames == {f"{SHORT}/1": [f"{i:05d}_1" for i in range(N)]}


def test_blendedmvs_uses_the_official_overlap_set(tmp_path):
    pytest.importorskip("h5py")
    truth = blendedmvs(tmp_path, overlap=True)
    conv = get_converter("blendedmvs")(tmp_path)
    (ref,) = conv.clips()
    clip = conv.load_clip(ref)
    assert clip.scene == BLENDEDMVS_SCENE and clip.frame_ids == truth["frame_ids"]
    np.testing.assert_array_equal(np.stack(clip.depth), truth["depth"])
    np.testing.assert_allclose(clip.c2w, truth["c2w"], atol=1e-6)
    expected = np.maximum(truth["scores"] - np.float32(0.2), 0)  # the official walk weights
    np.testing.assert_array_equal(clip.overlap, expected)
    assert clip.overlap[3, 4] == 0 and clip.overlap[0, 1] == np.float32(0.9) - np.float32(0.2)


# ---------------------------------------------------------------------- layouts
def test_scannetpp_stems_sequences_and_images_missing_on_disk(tmp_path):
    truth = scannetpp(tmp_path)
    conv = get_converter("scannetpp")(tmp_path, clip_length=N, frame_step=1)
    clips = conv.clips()
    assert [c.clip for c in clips] == [f"{truth['scene']}/dsc_000000", f"{truth['scene']}/frame_000000"]
    assert clips[0].frames == truth["dsc"] and "DSC00013" not in truth["dsc"] and len(truth["dsc"]) == N
    assert clips[1].frames == truth["iphone"]
    iphone = conv.load_clip(clips[1])
    np.testing.assert_allclose(iphone.c2w, truth["iphone_c2w"], atol=1e-6)


def test_megadepth_reads_names_with_their_suffix_and_the_official_split(tmp_path):
    megadepth(tmp_path)
    assert next((tmp_path / "0001" / "0").glob("*_o.jpg.jpg"), None) is not None
    train = get_converter("megadepth")(tmp_path).clips()
    val = get_converter("megadepth")(tmp_path, split="val").clips()
    assert [c.scene for c in train] == [MEGADEPTH_SCENES[0]] and [c.scene for c in val] == [MEGADEPTH_SCENES[1]]
    assert len(train[0].frames) == 64 and train[0].frames[0].endswith("_o.jpg")
    with pytest.raises(ConfigError, match="--split 'test' is not a split of megadepth"):
        get_converter("megadepth")(tmp_path, split="test").clips()


def test_arkitscenes_lists_all_metadata_and_leaves_out_highres_scenes(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    truth = BUILDERS["arkitscenes"](root)
    conv = get_converter("arkitscenes")(root)
    assert conv.scenes() == [truth["scene"]]
    (tmp_path / "root_highres" / "Training" / truth["highres"]).rmdir()
    assert conv.scenes() == sorted([truth["scene"], truth["highres"]])
    assert conv.frames(truth["scene"])[0] == f"{truth['scene']}_3000.123.png"


# ---------------------------------------------------------------------- held-out splits
SHORTS = tuple(f"segment-{k}000_{k}00_000_{k}20_000" for k in (1, 2, 3))
SEGMENTS = tuple(f"{s}_with_camera_labels.tfrecord" for s in SHORTS)


@pytest.mark.filterwarnings("ignore:.*invalid_files.h5 is missing")
def test_waymo_val_split_selects_the_listed_held_out_segments(tmp_path):
    waymo(tmp_path, segments=SEGMENTS, invalid=False)

    def segs(split):
        return {s.split("/")[0] for s in get_converter("waymo")(tmp_path, split=split).scenes()}

    assert segs("train") == set(SHORTS)  # no lists: every segment, as the official loader
    with pytest.raises(MissingFileError, match=r"--split val of waymo needs the scene list .*splits/validation.txt"):
        segs("val")
    (tmp_path / "splits").mkdir()
    (tmp_path / "splits" / "validation.txt").write_text(f"# held out\n{SEGMENTS[2].removesuffix('.tfrecord')}\n\n")
    train, val = segs("train"), segs("val")
    assert train == set(SHORTS[:2]) and val == {SHORTS[2]} and not train & val
    (tmp_path / "splits" / "training.txt").write_text(f"{SEGMENTS[0]}\n")
    assert segs("train") == {SHORTS[0]}
    (tmp_path / "splits" / "training.txt").write_text(f"{SEGMENTS[0]}\n{SEGMENTS[2]}\n")
    with pytest.raises(ConfigError, match="share 1 scenes"):
        segs("train")
    with pytest.raises(ConfigError, match="--split 'test' is not a split of waymo; use one of train, val"):
        segs("test")


def test_scannetpp_val_split_is_the_official_held_out_list(tmp_path):
    scenes = ("0a5c013435", "1b2c3d4e5f", "7e8f9a0b1c")
    root = tmp_path / "root"
    root.mkdir()
    scannetpp(root, scenes=scenes, splits={"train": list(scenes[:2]), "val": [scenes[2], "not_processed"]})
    train = {c.scene for c in get_converter("scannetpp")(root).clips()}
    index = convert("scannetpp", root, tmp_path / "val", split="val", clip_length=N, frame_step=1, progress=False)
    _, clips = _read_all(tmp_path / "val")
    val = {c.scene for c in clips}
    assert train == set(scenes[:2]) and val == {scenes[2]} and not train & val
    assert index["split"] == "val" and index["samples"] == 2  # its DSLR and iPhone sequences
    (root / "splits" / "nvs_sem_train.txt").unlink()
    assert {c.scene for c in get_converter("scannetpp")(root).clips()} == set(scenes[:2])  # all but the val list
    (root / "splits" / "nvs_sem_val.txt").write_text("not_processed\n")
    with pytest.raises(InputError, match=r"none of the 1 scenes of .*nvs_sem_val\.txt are in the processed scannetpp"):
        get_converter("scannetpp")(root, split="val").clips()
