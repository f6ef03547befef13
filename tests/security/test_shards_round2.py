"""Shards, round two: compressed shards and oversized members are refused, every field of a sample
is validated where it is decoded (a counted skip, never a crash), corrupt JPEGs are refused,
``--overwrite`` removes only indexed shards, and a re-conversion notices edited inputs."""

from __future__ import annotations

import gzip
import io
import json
import os
import shutil
import sys
import time
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from datamodules.convert import convert
from datamodules.mix import DatasetSpec, MixDataModule
from datamodules.shards import reader
from datamodules.shards.format import SampleError, decode_clip, encode_clip
from datamodules.shards.writer import sha256_of, write_index, write_shard
from datamodules.synthetic.shards import SyntheticScenes, write_synthetic_shards
from gcut3r.errors import InputError
from gcut3r.io.images import decode_image, read_rgb
from workflows.cli import main

sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
from fake_trees import hypersim


def _sample(video: bool = True, **change) -> dict:
    conv = SyntheticScenes(1, frames=3, height=32, width=48, seed=1)
    clip = conv.load_clip(conv.clips()[0])
    if not video:
        clip.is_video = False
        clip.overlap = np.full((3, 3), 0.5, np.float32)
    sample = encode_clip(clip)
    sample.update(change)
    return sample


def _meta(sample: dict, **fields) -> dict:
    return {**sample, "meta.json": json.dumps({**json.loads(sample["meta.json"]), **fields}).encode()}


def _cams(sample: dict, **arrays) -> dict:
    cams = dict(np.load(io.BytesIO(sample["cams.npz"])))
    buf = io.BytesIO()
    np.savez(buf, **{**cams, **arrays})
    return {**sample, "cams.npz": buf.getvalue()}


# ---------------------------------------------------------------- 8: compressed shards, member sizes
def _shard(out: Path, samples: list[dict], name: str = "x-000000.tar") -> Path:
    entry = write_shard(out / name, [{**s, "__key__": f"k{i}"} for i, s in enumerate(samples)])
    write_index(out, "x", [entry])
    return out / name


def _reindex(out: Path, shard: Path) -> None:
    write_index(
        out, "x", [{"file": shard.name, "samples": 1, "bytes": shard.stat().st_size, "sha256": sha256_of(shard)}]
    )


def test_a_gzip_shard_is_refused_by_info_verify_setup_and_the_reader(tmp_path, capsys):
    out = tmp_path / "s"
    shard = _shard(out, [_sample()])
    shard.write_bytes(gzip.compress(shard.read_bytes()))  # a .tar that is really .tar.gz
    _reindex(out, shard)  # a consistent index: size and checksum match the gzip file
    assert main(["shards", "info", str(out), "--verify"]) == 2
    assert "gzip-compressed" in capsys.readouterr().out
    with pytest.raises(InputError, match="gzip-compressed"):
        MixDataModule([DatasetSpec("s", str(out))], num_workers=0).setup("fit")
    problems = []
    assert list(reader.iter_samples(str(shard), problems.append)) == []
    assert len(problems) == 1 and "gzip-compressed" in str(problems[0])


def test_members_over_the_size_limit_are_refused_before_they_are_read(tmp_path, capsys, monkeypatch):
    out = tmp_path / "s"
    good, big = _sample(), _sample()
    big["f001.jpg"] = big["f001.jpg"] + b"\0" * 30_000  # declares 30 kB more than the lowered limit
    shard = _shard(out, [big, good])
    monkeypatch.setattr(reader, "MAX_MEMBER_BYTES", 20_000)
    assert main(["shards", "info", str(out), "--verify"]) == 2
    assert "k0.f001.jpg declares" in capsys.readouterr().out
    read = []
    monkeypatch.setattr(reader.tarfile.TarFile, "extractfile", lambda self, m: read.append(m.name) or _extract(self, m))
    problems = []
    samples = list(reader.iter_samples(str(shard), problems.append))
    assert [s["__key__"] for s in samples] == ["k1"] and len(problems) == 1
    assert "k0.f001.jpg declares" in str(problems[0]) and "k0.f001.jpg" not in read
    assert len(decode_clip(samples[0])) == 3


_extract = reader.tarfile.TarFile.extractfile


def test_json_members_have_their_own_smaller_limit(tmp_path, monkeypatch):
    shard = _shard(tmp_path / "s", [_meta(_sample(), extra={"pad": "x" * 5000})])
    monkeypatch.setattr(reader, "MAX_META_BYTES", 4000)
    problems = []
    assert list(reader.iter_samples(str(shard), problems.append)) == []
    assert "member k0.meta.json declares" in str(problems[0]) and "MAX_META_BYTES" in str(problems[0])
    assert reader.MAX_META_BYTES < reader.MAX_MEMBER_BYTES


def test_a_cams_npz_that_inflates_past_its_layout_is_refused_from_its_headers():
    sample = _sample()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:  # 400 MB of zeros in 400 kB
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False, "shape": (10**8,)})
        with z.open("intrinsics.npy", "w", force_zip64=True) as f:
            f.write(header.getvalue())
            for _ in range(100):
                f.write(bytes(4_000_000))
        z.writestr("c2w.npy", b"")
    t = time.perf_counter()
    with pytest.raises(SampleError, match=r"cams.npz member intrinsics.npy"):
        decode_clip({**sample, "cams.npz": buf.getvalue()})
    assert time.perf_counter() - t < 1.0


# ---------------------------------------------------------------- 9: depth_scale
@pytest.mark.parametrize("scale", [float("nan"), -1e-3, 0.0, 1e30, "0.001", True, None])
def test_a_depth_scale_out_of_range_is_a_sample_error(scale):
    with pytest.raises(SampleError, match="depth_scale"):
        decode_clip(_meta(_sample(), depth_scale=scale))


def test_the_converter_refuses_depths_whose_scale_leaves_the_range():
    conv = SyntheticScenes(1, frames=3, height=32, width=48, seed=1)
    clip = conv.load_clip(conv.clips()[0])
    clip.is_metric = False
    clip.depth = [d * 1e12 for d in clip.depth]  # depths of 1e12 units: a step of ~1e7
    with pytest.raises(SampleError, match="depth_scale"):
        encode_clip(clip)
    clip.depth = [np.zeros_like(d) for d in clip.depth]  # no valid depth at all: a plain millimetre scale
    assert json.loads(encode_clip(clip)["meta.json"])["depth_scale"] == 1e-3


def test_npy_depth_beyond_the_range_is_a_sample_error():
    conv = SyntheticScenes(1, frames=3, height=32, width=48, seed=1)
    clip = conv.load_clip(conv.clips()[0])
    sample = encode_clip(clip, depth_format="npy")
    buf = io.BytesIO()
    np.save(buf, np.full((32, 48), 1e30, np.float32))
    with pytest.raises(SampleError, match="frame 1 depth reaches 1e\\+30"):
        decode_clip({**sample, "f001.depth.npy": buf.getvalue()})


# ---------------------------------------------------------------- 13: every field validated
BAD_FIELDS = {
    "NaN overlap": lambda s: _cams(s, overlap=np.full((3, 3), np.nan, np.float32)),
    "negative overlap": lambda s: _cams(s, overlap=np.full((3, 3), -0.5, np.float32)),
    "text overlap": lambda s: _cams(s, overlap=np.full((3, 3), "a")),
    "text intrinsics": lambda s: _cams(s, intrinsics=np.full((3, 3, 3), "a")),
    "numeric frame ids": lambda s: _meta(s, frame_ids=[1, 2, 3]),
    "numeric dataset": lambda s: _meta(s, dataset=5),
    "a list as scene": lambda s: _meta(s, scene=["a"]),
    "numeric clip": lambda s: _meta(s, clip=7),
    "a string is_video": lambda s: _meta(s, is_video="no"),
    "a fractional num_frames": lambda s: _meta(s, num_frames=3.5),
    "a zero max_stride": lambda s: _meta(s, max_stride=0),
    "a text max_stride": lambda s: _meta(s, max_stride="2"),
    "a list as extra": lambda s: _meta(s, extra=[1]),
    "an unknown depth format": lambda s: _meta(s, depth_format="exr"),
}


@pytest.mark.parametrize("what", sorted(BAD_FIELDS))
def test_every_field_of_a_sample_is_validated_where_it_is_decoded(what):
    with pytest.raises(SampleError):
        decode_clip(BAD_FIELDS[what](_sample(video=False)))


def test_a_nan_overlap_is_a_counted_skip_in_training_not_a_crash(tmp_path):
    good = _sample(video=False)
    bad = BAD_FIELDS["NaN overlap"](_sample(video=False))
    out = tmp_path / "s"
    _shard(out, [bad, good])
    dm = MixDataModule(
        [DatasetSpec("s", str(out))], resolutions=[(48, 32)], num_workers=0, batch_size=1, num_views=2,
        shuffle_buffer=1, aug_crop=0,
    )  # fmt: skip
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert int(batch.stream[1]) >= 1 and "overlap" in batch.notes[0]


# ---------------------------------------------------------------- 14: corrupt JPEGs
def _jpeg(*params: int) -> bytes:
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (64, 96, 3), dtype=np.uint8), (7, 7), 3)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95, *params])
    assert ok
    return buf.tobytes()


def _damaged(data: bytes, garbage: bytes) -> bytes:
    """Scan data overwritten in the middle, the end-of-image marker intact."""
    sos = data.find(b"\xff\xda")
    start = sos + 2 + int.from_bytes(data[sos + 2 : sos + 4], "big")
    mid = (start + len(data) - 2) // 2
    return data[:mid] + garbage + data[mid + len(garbage) :]


@pytest.mark.parametrize(
    "garbage",
    [b"\xff\x99" * 20, bytes(np.random.default_rng(1).integers(0, 255, 40, np.uint8))],
    ids=["an invalid marker", "random bytes"],
)
def test_a_jpeg_with_damaged_data_but_an_end_marker_is_refused(tmp_path, garbage):
    bad = _damaged(_jpeg(), garbage)
    assert bad.endswith(b"\xff\xd9") and cv2.imdecode(np.frombuffer(bad, np.uint8), cv2.IMREAD_COLOR) is not None
    path = tmp_path / "frame.jpg"
    path.write_bytes(bad)
    with pytest.raises(InputError, match=r"image .*frame.jpg is a corrupt JPEG \(libjpeg: Corrupt JPEG data"):
        read_rgb(path)
    conv = SyntheticScenes(1, frames=3, height=64, width=96, seed=1)
    sample = encode_clip(conv.load_clip(conv.clips()[0]))
    with pytest.raises(SampleError, match="frame 1 image is a corrupt JPEG"):
        decode_clip({**sample, "f001.jpg": bad})


def test_a_corrupt_jpeg_is_a_counted_skip_in_training(tmp_path):
    conv = SyntheticScenes(2, frames=3, height=64, width=96, seed=1)
    good, bad = (encode_clip(conv.load_clip(ref)) for ref in conv.clips())
    bad = {**bad, **{f"f{i:03d}.jpg": _damaged(bad[f"f{i:03d}.jpg"], b"\xff\x99" * 20) for i in range(3)}}
    out = tmp_path / "s"
    _shard(out, [bad, good])
    dm = MixDataModule(
        [DatasetSpec("s", str(out))], resolutions=[(96, 64)], num_workers=0, batch_size=1, num_views=2,
        shuffle_buffer=1, aug_crop=0,
    )  # fmt: skip
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert int(batch.stream[1]) >= 1 and "corrupt JPEG" in batch.notes[0]


def _decode_alternately(args: tuple[bytes, bytes, int]) -> int:
    """Decode ``good`` and ``bad`` in turn ``n`` times each; how many were refused."""
    good, bad, n = args
    refused = 0
    for k in range(2 * n):
        try:
            decode_image(bad if k % 2 else good, cv2.IMREAD_COLOR, "x")
        except InputError:
            refused += 1
    return refused


def test_forked_loader_workers_each_read_their_own_libjpeg_warnings():
    """DataLoader workers are forked after the parent decoded JPEGs: each worker reads its own
    warnings (a file shared with the parent would mix the siblings' captures)."""
    import multiprocessing

    good = _jpeg()
    bad = _damaged(good, b"\xff\x99" * 20)
    decode_image(good, cv2.IMREAD_COLOR, "parent")  # the parent's capture file exists before the fork
    with multiprocessing.get_context("fork").Pool(3) as pool:
        assert pool.map(_decode_alternately, [(good, bad, 60)] * 3) == [60, 60, 60]


def test_valid_jpegs_of_every_kind_still_decode(tmp_path, capfd):
    from PIL import Image

    rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(_jpeg(), np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    kinds = {
        "cv2": _jpeg(),
        "cv2 progressive": _jpeg(cv2.IMWRITE_JPEG_PROGRESSIVE, 1),
        "cv2 restart markers": _jpeg(cv2.IMWRITE_JPEG_RST_INTERVAL, 1),
    }
    for name, extra in (("PIL", {}), ("PIL progressive", {"progressive": True}), ("PIL grey", {"grey": True})):
        buf = io.BytesIO()
        img = Image.fromarray(rgb).convert("L") if extra.pop("grey", False) else Image.fromarray(rgb)
        img.save(buf, "JPEG", quality=90, **extra)
        kinds[name] = buf.getvalue()
    assert b"\xff\xd0" in _damaged(kinds["cv2 restart markers"], b"")  # it holds RST markers
    for name, data in kinds.items():
        path = tmp_path / f"{name}.jpg"
        path.write_bytes(data)
        expected = cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        assert np.array_equal(read_rgb(path), expected), name
    print("after", file=sys.stderr)
    assert "Corrupt" not in capfd.readouterr().err


def test_other_output_on_stderr_during_a_decode_is_passed_on(capfd, monkeypatch):
    from gcut3r.io import images

    real = cv2.imdecode

    def chatty(buf, flags):
        os.write(2, b"some library says hello\n")
        return real(buf, flags)

    monkeypatch.setattr(images.cv2, "imdecode", chatty)
    assert images.decode_image(_jpeg(), cv2.IMREAD_COLOR, "x") is not None
    assert "some library says hello" in capfd.readouterr().err


# ---------------------------------------------------------------- 10: --overwrite removes indexed shards only
def test_overwrite_removes_only_the_shards_the_index_names(tmp_path):
    out = tmp_path / "out"
    shards = dict(frames=3, height=32, width=48, samples_per_shard=1, progress=False)
    first = write_synthetic_shards(out, 3, **shards)
    (out / "backup_2025.tar").write_bytes(b"the user's own archive")
    (out / "notes.txt").write_text("mine")
    again = write_synthetic_shards(out, 1, seed=5, overwrite=True, **shards)  # another conversion
    assert (out / "backup_2025.tar").read_bytes() == b"the user's own archive" and (out / "notes.txt").is_file()
    assert sorted(p.name for p in out.glob("*.tar")) == ["backup_2025.tar", again["shards"][0]["file"]]
    assert len(first["shards"]) == 3


def test_overwrite_never_removes_what_a_crafted_index_names_outside_the_folder(tmp_path):
    out = tmp_path / "out"
    shards = dict(frames=3, height=32, width=48, samples_per_shard=1, progress=False)
    write_synthetic_shards(out, 1, **shards)
    victim = tmp_path / "victim.tar"
    victim.write_bytes(b"x")
    index = json.loads((out / "index.json").read_text())
    index["shards"].append({"file": "../victim.tar", "samples": 1})
    (out / "index.json").write_text(json.dumps(index))
    write_synthetic_shards(out, 1, seed=5, overwrite=True, **shards)
    assert victim.is_file()


# ---------------------------------------------------------------- 12: a re-conversion notices edited inputs
def _tree(root: Path) -> Path:
    hypersim(root)
    for scene in ("ai_001_002", "ai_001_003"):  # three independent scenes of one clip each
        shutil.copytree(root / "ai_001_001", root / scene)
    return root


def _conv(root: Path, out: Path, **kw) -> dict:
    return convert("hypersim", root, out, clip_length=6, frame_step=1, samples_per_shard=1, progress=False, **kw)


def test_editing_inputs_in_place_reconverts_the_changed_clips(tmp_path, capsys):
    root = _tree(tmp_path / "root")
    out = tmp_path / "out"
    first = _conv(root, out)
    depth = root / "ai_001_002" / "cam_00" / "000003_depth.npy"
    np.save(depth, np.load(depth) * 2)  # fixed depth, same size, a new mtime
    os.utime(depth, ns=(time.time_ns(), time.time_ns() + 10**9))
    capsys.readouterr()
    again = _conv(root, out)
    assert "1 clip changed since the last conversion (ai_001_002/cam_00/000000)" in capsys.readouterr().err
    fresh = _conv(root, tmp_path / "fresh")
    assert [s["sha256"] for s in again["shards"]] == [s["sha256"] for s in fresh["shards"]]
    changed = [a["sha256"] != b["sha256"] for a, b in zip(first["shards"], again["shards"], strict=True)]
    assert changed == [False, True, False]


def test_an_edit_that_keeps_size_and_mtime_is_found_with_verify(tmp_path, capsys):
    root = _tree(tmp_path / "root")
    out = tmp_path / "out"
    _conv(root, out)
    cam = root / "ai_001_003" / "cam_00" / "000001_cam.npz"
    stat = cam.stat()
    data = dict(np.load(cam))
    data["pose"] = data["pose"].copy()
    data["pose"][0, 3] += 0.5
    np.savez(cam, **data)
    assert cam.stat().st_size == stat.st_size
    os.utime(cam, ns=(stat.st_atime_ns, stat.st_mtime_ns))  # as a copy tool that keeps times would
    capsys.readouterr()
    _conv(root, out)
    assert "changed" not in capsys.readouterr().err  # sizes and mtimes only: not seen
    again = _conv(root, out, verify=True)
    assert "1 clip changed since the last conversion (ai_001_003/cam_00/000000)" in capsys.readouterr().err
    fresh = _conv(root, tmp_path / "fresh")
    assert [s["sha256"] for s in again["shards"]] == [s["sha256"] for s in fresh["shards"]]


def test_editing_poses_read_while_listing_the_clips_reconverts_every_clip(tmp_path, capsys):
    from fake_trees import folder

    root = tmp_path / "capture"
    folder(root)
    out = tmp_path / "out"
    args = ["shards", "convert", "--dataset", "folder", "--root", str(root), "--out", str(out)]
    args += ["--clip-length", "4", "--frame-step", "1", "--samples-per-shard", "1"]
    assert main(args) == 0
    first = json.loads((out / "index.json").read_text())
    poses = np.loadtxt(root / "poses.txt")
    poses[1, 3] += 0.25  # a corrected pose, in place
    np.savetxt(root / "poses.txt", poses)
    capsys.readouterr()
    assert main([*args, "--verify"]) == 0
    err = capsys.readouterr().err
    assert "1 clip changed since the last conversion" in err and "shared inputs changed: poses.txt" in err
    again = json.loads((out / "index.json").read_text())
    fresh = convert(
        "folder", root, tmp_path / "fresh", clip_length=4, frame_step=1, samples_per_shard=1, progress=False
    )
    assert again["shards"][0]["sha256"] == fresh["shards"][0]["sha256"] != first["shards"][0]["sha256"]
    assert main(args) == 0 and "changed" not in capsys.readouterr().err  # nothing changed since
