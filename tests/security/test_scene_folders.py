"""Reconstruction folders and scene indexes are untrusted input: the names read from them are
plain file names, every path built from them stays inside its folder, and the verbs that read
them (``export-scene``, ``view``) never write over the folder they read."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from gcut3r.errors import InputError
from gcut3r.inference.scene_formats import SceneCamera, write_colmap_binary, write_colmap_text
from gcut3r.io.scene_folder import SceneFolder, clear_scenes, find_scenes, write_scene_index
from tests.inference.conftest import write_capture
from tests.viewer.conftest import write_folder
from workflows.cli import main

TRAVERSAL = "../../../victim/photo.png"
BAD_NAMES = ["../../outside/x", "a/b", "..", ".", "a\\b", "/etc/passwd", "", "x\ny", "x\x00", "\u202ex", 5]


@pytest.fixture(scope="module")
def recon(tmp_path_factory, guided_ckpt) -> dict:
    """A real reconstruction of a 3-frame capture (the tiny guided model)."""
    root = tmp_path_factory.mktemp("recon")
    cap = write_capture(root / "cap", views=3, seed=4, height=48, width=64)
    out = root / "out"
    args = ["reconstruct", cap["root"] / "images", "--ckpt", guided_ckpt, "--out", out, "--size", "224"]
    assert main([str(a) for a in [*args, "--no-progress"]]) == 0
    return {"out": out, "images": cap["root"] / "images"}


def _rc(args, capsys) -> tuple[int, str]:
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr().err


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, symlinks=True)
    return dst


def _edit(folder: Path, edit) -> None:
    meta = json.loads((folder / "cameras.json").read_text())
    edit(meta)
    (folder / "cameras.json").write_text(json.dumps(meta))


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_line(err: str) -> bool:
    return err.count("\n") == 1 and "Traceback" not in err


def _video(path: Path, images: Path) -> Path:
    frames = [cv2.imread(str(p)) for p in sorted(images.glob("*.png"))]
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    for f in frames:
        writer.write(f)
    writer.release()
    return path


@pytest.mark.parametrize("input_kind", ["folder", "video"])
def test_export_scene_refuses_traversal_names_and_leaves_the_victim_alone(recon, tmp_path, capsys, input_kind):
    """The issue's attack: a shared folder whose capture lies inside it and whose frame files
    climb out of ``--to/images``: it used to copy the attacker's bytes over ``victim/photo.png``."""
    victim = tmp_path / "victim" / "photo.png"
    victim.parent.mkdir()
    victim.write_bytes(b"precious")
    shared = _copy(recon["out"], tmp_path / "shared" / "recon")
    (shared / "victim").mkdir()
    (shared / "victim" / "photo.png").write_bytes(b"attacker")
    if input_kind == "folder":
        source = shared / "a" / "b" / "c"
        source.mkdir(parents=True)  # source / TRAVERSAL = shared/victim/photo.png
    else:
        source = _video(tmp_path / "shared" / "walk.avi", recon["images"])

    def poison(meta):
        meta["input"] = str(source)
        for f in meta["frames"]:
            f["file"] = TRAVERSAL

    _edit(shared, poison)
    exp = tmp_path / "work" / "exp"  # exp/images/../../../victim/photo.png = the victim
    rc, err = _rc(["export-scene", shared, "--to", exp], capsys)
    assert rc == 2 and _one_line(err), err
    assert "cameras.json" in err and "frames[0].file" in err and repr(TRAVERSAL) in err
    assert victim.read_bytes() == b"precious"
    assert not exp.exists()  # refused before anything was written


def test_export_scene_refuses_a_recorded_capture_inside_the_reconstruction(recon, tmp_path, capsys):
    shared = _copy(recon["out"], tmp_path / "shared")
    for sub in (shared / "images", shared):  # its own frames, or the folder itself

        def inside(meta, sub=sub):
            meta["input"] = str(sub)
            for f in meta["frames"]:
                f["file"] = f"{f['name']}.jpg"

        _edit(shared, inside)
        before = _tree(shared)
        rc, err = _rc(["export-scene", shared, "--to", tmp_path / "exp"], capsys)
        assert rc == 2 and _one_line(err) and "inside the reconstruction" in err, err
        assert _tree(shared) == before and not (tmp_path / "exp").exists()


def test_a_newline_in_a_frame_file_is_refused_not_written_into_images_txt(recon, tmp_path, capsys):
    cap = _copy(recon["images"], tmp_path / "cap")
    evil = "0000.png\n2 1 0 0 0 0 0 0 1 injected.png"
    shutil.copyfile(cap / "0000.png", cap / evil)  # a legal file name on Linux
    shared = _copy(recon["out"], tmp_path / "shared")
    _edit(shared, lambda meta: meta["frames"][0].update(file=evil))
    exp = tmp_path / "exp"
    rc, err = _rc(["export-scene", shared, "--to", exp, "--images", cap, "--formats", "colmap-txt"], capsys)
    assert rc == 2 and _one_line(err) and "frames[0].file" in err and repr(evil) in err, err
    assert not (exp / "sparse" / "0" / "images.txt").exists()
    # the writers refuse such a name too, whoever calls them
    cam = SceneCamera(evil, 64, 48, np.array([[50.0, 0, 32], [0, 50, 24], [0, 0, 1]]), np.eye(4))
    for write in (write_colmap_text, write_colmap_binary):
        with pytest.raises(InputError, match="not a plain file name"):
            write(tmp_path / write.__name__, [cam], np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
        assert not (tmp_path / write.__name__ / "images.txt").exists()


def test_export_scene_never_writes_into_the_reconstruction_it_reads(recon, tmp_path, capsys):
    shared = _copy(recon["out"], tmp_path / "holder" / "recon")
    before = _tree(tmp_path / "holder")
    for to in (shared, tmp_path / "holder"):  # the reconstruction, or a folder holding it
        rc, err = _rc(["export-scene", shared, "--to", to, "--images", recon["images"], "--overwrite"], capsys)
        assert rc == 2 and _one_line(err) and "the reconstruction" in err, err
        assert _tree(tmp_path / "holder") == before
    # a new folder inside it is what reconstruct --scene-format writes (OUT/scene/)
    assert _rc(["export-scene", shared, "--to", shared / "scene", "--images", recon["images"]], capsys)[0] == 0
    assert sorted(p.name for p in (shared / "scene" / "images").iterdir()) == ["0000.png", "0001.png", "0002.png"]
    assert {k: v for k, v in _tree(shared).items() if not k.startswith("scene/")} == {
        k[len("recon/") :]: v for k, v in before.items()
    }


@pytest.mark.parametrize("bad", BAD_NAMES, ids=repr)
def test_the_viewers_reader_refuses_names_that_are_not_plain_file_names(tmp_path, bad):
    info = write_folder(tmp_path / "recon", views=2)
    _edit(info["root"], lambda meta: meta["frames"][1].update(name=bad))
    with pytest.raises(InputError, match=r"cameras\.json frames\[1\]\.name") as e:
        find_scenes(info["root"])
    assert repr(bad) in str(e.value) and "\n" not in str(e.value)


def test_view_does_not_read_outside_the_folder(tmp_path, capsys):
    """A traversal name used to read ``pointmaps/../../outside/x.npz`` (and its ``.jpg``)."""
    info = write_folder(tmp_path / "recon", views=2)
    (tmp_path / "outside" / "pointmaps").mkdir(parents=True)
    for sub in ("images", "pointmaps", "confidence"):
        for p in (info["root"] / sub).glob("0000.*"):
            shutil.copyfile(p, tmp_path / "outside" / f"x{p.suffix}")
    _edit(info["root"], lambda meta: meta["frames"][0].update(name="../../outside/x"))
    rc, err = _rc(["view", info["root"], "--export-html", tmp_path / "page.html"], capsys)
    assert rc == 2 and _one_line(err) and "'../../outside/x'" in err, err
    assert not (tmp_path / "page.html").exists()


def test_symlinks_out_of_the_folder_are_refused(tmp_path):
    info = write_folder(tmp_path / "recon", views=2)
    elsewhere = tmp_path / "secret.npz"
    shutil.move(info["root"] / "pointmaps" / "0001.npz", elsewhere)
    (info["root"] / "pointmaps" / "0001.npz").symlink_to(elsewhere)
    folder = SceneFolder(info["root"])
    folder.points(0)  # the others read as before
    with pytest.raises(InputError, match=r"outside .*recon"):
        folder.points(1)
    # a scene folder that is a link to a reconstruction elsewhere
    demo = tmp_path / "demo"
    write_folder(demo / "scenes" / "none", views=2)
    (demo / "scenes" / "all").symlink_to(info["root"], target_is_directory=True)
    with pytest.raises(InputError, match=r"outside"):
        find_scenes(demo)


@pytest.mark.parametrize("labels", [["../x"], [".."], ["a/b"], "none", [3], ["x\n"]], ids=repr)
def test_scene_index_names_are_plain_folder_names(tmp_path, labels):
    demo = tmp_path / "demo"
    write_folder(demo / "scenes" / "none", views=2)
    (demo / "scenes" / "index.json").write_text(json.dumps({"title": "t", "scenes": labels}))
    with pytest.raises(InputError, match=r"index\.json") as e:
        find_scenes(demo)
    assert "\n" not in str(e.value)
    if isinstance(labels, list):  # the writer refuses such labels too
        with pytest.raises(InputError, match="not a plain file name"):
            write_scene_index(tmp_path / "w", labels)


def test_clear_scenes_never_removes_what_a_crafted_index_names(tmp_path):
    """``eval --save-scenes --overwrite`` clears the earlier scenes the index lists: ``..`` used to
    remove the whole output folder when it held a cameras.json."""
    out = tmp_path / "ev"
    write_folder(out, views=2)  # out/cameras.json
    write_folder(out / "scenes" / "none", views=2)
    (out / "scenes" / "index.json").write_text(json.dumps({"title": "", "scenes": ["..", "none"]}))
    before = _tree(out)
    with pytest.raises(InputError, match=r"scenes\[0\]"):
        clear_scenes(out)
    assert _tree(out) == before
    # a listed scene that is a link: the link goes, its target stays
    target = write_folder(tmp_path / "kept", views=2)["root"]
    (out / "scenes" / "linked").symlink_to(target, target_is_directory=True)
    write_scene_index(out, ["none", "linked"])
    clear_scenes(out)
    assert not (out / "scenes" / "none").exists() and not (out / "scenes" / "linked").exists()
    assert (target / "cameras.json").is_file()


def test_export_html_never_writes_into_the_scene_folder(tmp_path, capsys):
    info = write_folder(tmp_path / "recon", views=2)
    before = _tree(info["root"])
    for page in (info["root"] / "cameras.json", info["root"] / "images" / "0000.jpg", info["root"] / "new.html"):
        rc, err = _rc(["view", info["root"], "--export-html", page, "--overwrite"], capsys)
        assert rc == 2 and _one_line(err) and "inside the input" in err, err
    assert _tree(info["root"]) == before
    SceneFolder(info["root"]).points(0)


def test_export_html_checks_its_folder_before_building_the_scene(tmp_path, capsys, monkeypatch):
    import gcut3r.viewer.app as app

    built = []
    real = app.export_html
    monkeypatch.setattr(app, "export_html", lambda *a, **k: built.append(1) or real(*a, **k))
    info = write_folder(tmp_path / "recon", views=2)
    (tmp_path / "file.txt").write_text("mine")
    rc, err = _rc(["view", info["root"], "--export-html", tmp_path / "file.txt" / "x.html"], capsys)
    assert rc == 2 and _one_line(err) and "is a file" in err and not built, err
    assert (tmp_path / "file.txt").read_text() == "mine"
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        rc, err = _rc(["view", info["root"], "--export-html", locked / "sub" / "x.html"], capsys)
        assert rc == 2 and _one_line(err) and "not writable" in err and not built, err
    # a missing folder is created, as export and reconstruct create theirs
    monkeypatch.chdir(tmp_path)
    rc, err = _rc(["view", info["root"], "--export-html", "nodir/x.html"], capsys)
    assert rc == 0 and built == [1] and (tmp_path / "nodir" / "x.html").stat().st_size > 100_000, err


def _set(path: list, value):
    def edit(meta):
        target = meta
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return edit


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (["frames", 1, "c2w"], [[1, 0, 0], [0, 1, 0]], r"frames\[1\]\.c2w = .* not a finite 4x4"),
        (["frames", 1, "c2w"], [[float("nan")] * 4] * 4, r"frames\[1\]\.c2w"),
        (["frames", 0, "K"], "K", r"frames\[0\]\.K = 'K'"),
        (["frames", 0, "width"], 10**7, r"more than 100,000,000"),
        (["frames", 0, "height"], -3, r"frames\[0\]\.height = -3"),
        (["frames"], {"0": {}}, r"no list of frame objects"),
        (["points_from"], "__import__('os')", r"points_from = "),
        (["world_frame"], "![x](http://attacker.example/pixel.png)", r"world_frame = "),
    ],
    ids=lambda x: str(x)[:20],
)
def test_the_numbers_and_texts_of_cameras_json_are_checked(tmp_path, path, value, message):
    info = write_folder(tmp_path / "recon", views=2)
    _edit(info["root"], _set(path, value))
    with pytest.raises(InputError, match=message):
        SceneFolder(info["root"])


def test_a_pointmap_whose_header_disagrees_is_refused_before_it_is_decompressed(tmp_path):
    """A point map that claims another size (a zip of zeros can claim gigabytes) is refused from
    its header, naming the file."""
    info = write_folder(tmp_path / "recon", views=2)
    np.savez_compressed(
        info["root"] / "pointmaps" / "0001.npz",
        cross=np.zeros((4800, 6400, 3), np.float16),  # 100 x the frame, 184 MB, ~180 kB on disk
        cross_conf=np.ones((48, 64), np.float32),
        self=np.zeros((48, 64, 3), np.float16),
    )
    folder = SceneFolder(info["root"])
    with pytest.raises(InputError, match=r"0001\.npz: cross is float16 \(4800, 6400, 3\)"):
        folder.points(1)
    np.save(info["root"] / "confidence" / "0000.npy", np.zeros((2, 2), np.float32))
    with pytest.raises(InputError, match=r"0000\.npy: the array is float32 \(2, 2\)"):
        folder.points(0, "depth")


def test_scene_labels_are_shown_as_they_are_so_they_are_plain(tmp_path):
    demo = tmp_path / "demo"
    write_folder(demo / "scenes" / "<img src=x onerror=alert(1)>", views=2)
    with pytest.raises(InputError, match=r"is not a scene label"):
        find_scenes(demo)


def test_export_scene_copies_only_image_files_of_the_capture_and_a_cloud_inside(recon, tmp_path, capsys):
    """A crafted folder cannot make the export copy a non-image file of the recorded capture folder
    (``~/.ssh`` with ``id_rsa``), nor a ``points.ply`` that links out of the reconstruction."""
    secrets = tmp_path / "home" / ".ssh"
    secrets.mkdir(parents=True)
    (secrets / "id_rsa").write_text("PRIVATE KEY")
    shared = _copy(recon["out"], tmp_path / "shared")

    def steal(meta):
        meta["input"] = str(secrets)
        meta["frames"][0]["file"] = "id_rsa"

    _edit(shared, steal)
    rc, err = _rc(["export-scene", shared, "--to", tmp_path / "exp"], capsys)
    assert rc == 2 and _one_line(err) and "frames[0].file = 'id_rsa' is not an image" in err, err
    assert not (tmp_path / "exp").exists()
    shared = _copy(recon["out"], tmp_path / "shared2")
    (shared / "points.ply").unlink()
    (shared / "points.ply").symlink_to(secrets / "id_rsa")
    rc, err = _rc(["export-scene", shared, "--to", tmp_path / "exp2", "--formats", "nerfstudio"], capsys)
    assert rc == 2 and _one_line(err) and "leads outside" in err, err
    assert not (tmp_path / "exp2").exists()


@pytest.mark.parametrize("text", ["{not json", "[]", '{"scenes": "none"}'])
def test_a_damaged_scene_index_is_one_line(tmp_path, text):
    demo = tmp_path / "demo"
    write_folder(demo / "scenes" / "none", views=2)
    (demo / "scenes" / "index.json").write_text(text)
    for call in (find_scenes, clear_scenes):
        with pytest.raises(InputError, match=r"index\.json"):
            call(demo)
    assert (demo / "scenes" / "none" / "cameras.json").is_file()


def test_an_oversized_cameras_json_is_refused_unread(tmp_path):
    from gcut3r.io.scene_folder import MAX_JSON_BYTES

    info = write_folder(tmp_path / "recon", views=2)
    with open(info["root"] / "cameras.json", "r+b") as f:
        f.truncate(MAX_JSON_BYTES + 1)  # sparse: nothing is written
    with pytest.raises(InputError, match=r"cameras\.json is larger than 256 MiB"):
        SceneFolder(info["root"])


def test_a_link_in_the_export_folder_is_not_written_through(recon, tmp_path, capsys):
    """``--overwrite`` into a folder someone prepared: ``images/0002.png`` linking to another file
    is refused, not written through."""
    victim = tmp_path / "victim.png"
    victim.write_bytes(b"precious")
    exp = tmp_path / "exp"
    (exp / "images").mkdir(parents=True)
    (exp / "images" / "0002.png").symlink_to(victim)  # the last frame: checked before the first copy
    rc, err = _rc(["export-scene", recon["out"], "--to", exp, "--images", recon["images"], "--overwrite"], capsys)
    assert rc == 2 and _one_line(err) and "leads outside" in err, err
    assert victim.read_bytes() == b"precious" and sorted(p.name for p in (exp / "images").iterdir()) == ["0002.png"]


def test_a_scene_label_is_shown_as_literal_text_in_the_viewer():
    from gcut3r.viewer.app import markdown_text

    label = "<img src=x onerror=alert(1)>**bold**[link](http://evil.example)\nrow"
    shown = markdown_text(label)
    assert "<" not in shown and ">" not in shown and "\n" not in shown
    # every Markdown character is escaped, so nothing renders as emphasis or a link
    assert "\\*\\*bold\\*\\*" in shown and "\\[link\\]\\(http://evil\\.example\\)" in shown
    assert markdown_text("demo_all-priors") == "demo\\_all\\-priors"
