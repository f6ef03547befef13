"""The shard format: bit-exact 16-bit depth, float depth, masks, deterministic atomic writes, and
clips opened lazily (header checks at once, pixels when a frame is indexed)."""

from __future__ import annotations

import io

import cv2
import numpy as np
import pytest
import webdataset as wds

from datamodules.shards.format import ClipData, LazyFrames, SampleError, decode_clip, encode_clip, open_clip
from datamodules.shards.writer import read_index, write_index, write_shard


def _clip(metric=True, n=3, seed=0, far=False):
    rng = np.random.default_rng(seed)
    depth = [rng.uniform(0.3, 80.0 if far else 9.0, (12, 16)).astype(np.float32) for _ in range(n)]
    depth[0][0, 0] = 0
    sky = [np.zeros((12, 16), bool) for _ in range(n)]
    sky[1][:2] = True
    return ClipData(
        dataset="unit",
        scene="s",
        clip="s/000000",
        images=[rng.integers(0, 256, (12, 16, 3), dtype=np.uint8) for _ in range(n)],
        depth=depth,
        intrinsics=np.repeat(np.eye(3, dtype=np.float32)[None], n, 0),
        c2w=np.repeat(np.eye(4, dtype=np.float32)[None], n, 0),
        frame_ids=[f"f{i}" for i in range(n)],
        is_metric=metric,
        is_video=True,
        sky=sky,
        overlap=np.eye(n, dtype=np.float32),
        max_stride=3,
    )


def _roundtrip(tmp_path, clip, **kw):
    write_shard(tmp_path / "a.tar", [encode_clip(clip, **kw)])
    (sample,) = list(wds.WebDataset(str(tmp_path / "a.tar"), shardshuffle=False))
    return sample, decode_clip(sample)


def test_png16_depth_is_bit_exact_through_webdataset(tmp_path):
    clip = _clip()
    sample, back = _roundtrip(tmp_path, clip)
    raw = cv2.imdecode(np.frombuffer(sample["f000.depth.png"], np.uint8), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    expected = np.round(clip.depth[0] / 1e-3).astype(np.uint16)
    assert np.array_equal(raw, expected)  # the stored integers survive the tar and WebDataset
    assert np.array_equal(back.depth[0], expected.astype(np.float32) * np.float32(1e-3))
    assert back.sky is not None and back.sky[1][:2].all() and not back.sky[0].any()
    assert np.array_equal(back.overlap, clip.overlap) and back.max_stride == 3 and back.frame_ids == clip.frame_ids


def test_float_depth_and_long_ranges(tmp_path):
    clip = _clip(far=True)
    _, back = _roundtrip(tmp_path, clip, depth_format="npy")
    assert all(np.array_equal(a, b) for a, b in zip(back.depth, clip.depth, strict=True))
    _, quantised = _roundtrip(tmp_path, clip)  # 80 m does not fit 1 mm steps: max / 65535
    step = max(float(d.max()) for d in clip.depth) / 65535
    assert (
        max(float(np.abs(a - b).max()) for a, b in zip(quantised.depth, clip.depth, strict=True)) <= 0.5 * step * 1.001
    )


def test_writes_are_deterministic_and_indexed(tmp_path):
    a = write_shard(tmp_path / "x.tar", [encode_clip(_clip())])
    b = write_shard(tmp_path / "y.tar", [encode_clip(_clip())])
    assert a["sha256"] == b["sha256"] and a["samples"] == 1
    write_index(tmp_path, "unit", [a, b])
    index = read_index(tmp_path)
    assert index["samples"] == 2 and [s["file"] for s in index["shards"]] == ["x.tar", "y.tar"]
    assert not list(tmp_path.glob("*.tmp"))


def test_missing_fields_raise_a_sample_error():
    sample = encode_clip(_clip())
    del sample["f001.jpg"]
    with pytest.raises(SampleError, match=r"lacks 'f001\.jpg'"):
        decode_clip(sample)
    with pytest.raises(SampleError, match=r"lacks 'meta\.json'"):
        decode_clip({"__key__": "k", "cams.npz": io.BytesIO().getvalue()})


def _broken_pixels(png: bytes) -> bytes:
    """The PNG with its header and end intact but its image data scrambled (decodes to nothing)."""
    data = bytearray(png)
    for i in range(41, len(data) - 12):
        data[i] ^= 0x5A
    return bytes(data)


@pytest.mark.parametrize("depth_format", ["png16", "npy"])
def test_open_clip_decodes_the_same_frames_on_access(depth_format):
    clip = _clip(n=4)
    sample = encode_clip(clip, depth_format=depth_format)
    lazy, eager = open_clip(sample), decode_clip(sample)
    assert isinstance(lazy.images, LazyFrames) and len(lazy) == 4 and lazy.sky is not None
    assert isinstance(eager.images, list)
    for i in (3, 0, -1):
        assert np.array_equal(lazy.images[i], eager.images[i]) and np.array_equal(lazy.depth[i], eager.depth[i])
        assert np.array_equal(lazy.sky[i], eager.sky[i])
    assert len(lazy.depth[1:3]) == 2 and lazy.max_stride == 3 and lazy.frame_ids == clip.frame_ids
    with pytest.raises(IndexError):
        lazy.images[4]


def test_broken_pixels_fail_when_their_frame_is_read():
    sample = encode_clip(_clip(n=4))
    sample["f002.depth.png"] = _broken_pixels(sample["f002.depth.png"])
    lazy = open_clip(sample)  # the header of every member is fine
    assert lazy.depth[1].shape == (12, 16)
    with pytest.raises(SampleError, match=r"frame 2 depth is not a 16-bit PNG"):
        lazy.depth[2]
    with pytest.raises(SampleError, match="frame 2 depth"):
        decode_clip(sample)  # the eager reader checks every pixel


def test_header_problems_are_found_when_the_clip_is_opened():
    good = encode_clip(_clip(n=3))
    rgb = np.zeros((10, 16, 3), np.uint8)
    eight_bit = cv2.imencode(".png", np.zeros((12, 16), np.uint8))[1].tobytes()
    objects = io.BytesIO()
    np.save(objects, np.zeros((12, 16), dtype=object), allow_pickle=True)
    cases = {
        r"lacks 'f001\.depth\.png'": {k: v for k, v in good.items() if k != "f001.depth.png"},
        r"frame 1 depth \(12, 16\) is not the image's \(10, 16\)": {
            **good,
            "f001.jpg": cv2.imencode(".jpg", rgb)[1].tobytes(),
        },
        "frame 0 depth is not a 16-bit PNG": {**good, "f000.depth.png": eight_bit},
        "truncated JPEG": {**good, "f002.jpg": good["f002.jpg"][:200]},
        "sky mask does not have the image's size": {
            **good,
            "f001.sky.png": cv2.imencode(".png", np.zeros((5, 5), np.uint8))[1].tobytes(),
        },
    }
    for match, sample in cases.items():
        with pytest.raises(SampleError, match=match):
            open_clip(sample)
    npy = encode_clip(_clip(n=3), depth_format="npy")
    with pytest.raises(SampleError, match="holds Python objects"):
        open_clip({**npy, "f001.depth.npy": objects.getvalue()})


def test_member_names_over_100_characters_survive(tmp_path):
    """Waymo segment names and DL3DV hashes make keys longer than ustar's 100-character names."""
    clip = _clip()
    long_scene = "segment-" + "1234567890" * 8 + "_with_camera_labels/4"
    clip = ClipData(**{**clip.__dict__, "scene": long_scene, "clip": f"{long_scene}/000000"})
    sample, back = _roundtrip(tmp_path, clip)
    assert len(sample["__key__"]) > 100 and back.clip == clip.clip and back.scene == long_scene
    assert b"PaxHeader" in (tmp_path / "a.tar").read_bytes()
    _, short = _roundtrip(tmp_path, _clip())  # short names: plain ustar headers, the same pixels
    assert b"PaxHeader" not in (tmp_path / "a.tar").read_bytes()
    for a, b in zip(back.images + back.depth, short.images + short.depth, strict=True):
        assert np.array_equal(a, b)
