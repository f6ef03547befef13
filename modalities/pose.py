"""The ``pose`` prior: camera pose relative to the first view of the sequence.

Letter legend: B batch, H x W pixels.

Raw input (``view["priors"]["pose"]``): ``camera_pose`` (B, 4, 4) camera-to-world, OpenCV axes
(x right, y down, z forward), metres, in any world frame that is fixed for the sequence. Ground
truth: the view's ``camera_pose``. Table letter P (column heading "R,t").

**Reference frame.** The model reconstructs in the first view's camera frame, so poses are
expressed relative to the pose given for the *first view of the sequence* (view 0, or the first
view after a ``reset``): P_rel = inv(P_0) P_i. The prior therefore ``needs_first_view``: a sample
that uses a pose prior on a later view must also give one on its first view (the model refuses it
otherwise, training gives view 0 a pose whenever a later view draws one). Outputs of
``gcut3r reconstruct`` are written in the prior's world frame (:meth:`PoseModality.world_from_first`).

**Encoding** X^P (B, C_in, H, W):

* ``rotation="canonical_rays"`` (default, C_in = 6): the paper's translation map t (metric,
  broadcast over the image) plus ``R d_c``, the rays of a canonical pinhole (focal = max(H, W),
  principal point at the image centre) rotated into the first camera's frame. This is how the
  rotation reaches the model when no intrinsics are given (the paper's "R, t without K" rows);
* ``rotation="none"`` (C_in = 3): translation only, the paper's X^P = t taken literally.

For the other modalities this plugin publishes, in ``ctx.shared``, ``pose/relative_c2w``
(B, 4, 4) and ``pose/valid`` (B,) bool (the ``intrinsics`` modality uses them for world rays).

Noise (``--prior-noise`` and training): ``rot_deg`` std of a rotation error about a random axis,
applied in the camera frame (R <- R R_noise); ``trans_cm`` std of the camera-centre error per axis.

Files (``--prior pose=FILE`` or ``--poses FILE``): TUM (``timestamp tx ty tz qx qy qz qw``, matched
to the frames by timestamp within ``max_time_diff`` seconds, or by frame index in the first column
when the frames have no timestamps), 16 numbers per line (4x4 row-major), 12 per line (3x4, KITTI)
or 4x4 blocks of 4 lines; the last three need one pose per input frame (``nan`` rows = no pose).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

from gcut3r.errors import ConfigError, InputError
from gcut3r.geometry import camera_rays, random_rotation, relative_pose, rotate, unit
from gcut3r.geometry.validity import MAX_TRANSLATION, MAX_WORLD_TRANSLATION, first_problem, pose_problems
from gcut3r.guidance.checks import require_tensor
from gcut3r.guidance.errors import PriorError
from gcut3r.guidance.modality import Modality, Prior, PriorContext, PriorTrack, fill_absent
from gcut3r.guidance.registry import register_modality
from gcut3r.io.frames import FrameTable
from gcut3r.io.tables import is_nan_row, match_timestamps, one_per_frame, read_rows, row_width
from gcut3r.io.tum import tum_row_to_c2w
from gcut3r.options import checked_number

RotationEncoding = Literal["canonical_rays", "none"]


#: Largest accepted distance (metres, per axis) of a camera from the first view of its sequence:
#: metric translations enter the encoding as they are, and the tiny and released models' outputs
#: stay finite up to ~1e4 m but are meaningless far beyond the training scenes' scale.
MAX_RELATIVE_TRANSLATION = 1e3


def check_pose(c2w: Tensor, present: Tensor, prefix: str) -> None:
    """c2w (B, 4, 4): the rules of :func:`gcut3r.geometry.validity.pose_problems` (finite, last row
    (0, 0, 0, 1), a rotation, a bounded translation: ``MAX_WORLD_TRANSLATION`` for float64 poses,
    which keep their precision far from the origin, ``MAX_TRANSLATION`` otherwise), for the
    present samples."""
    wide = c2w.dtype == torch.float64
    found = first_problem(pose_problems(c2w, MAX_WORLD_TRANSLATION if wide else MAX_TRANSLATION), present)
    if found is not None:
        reason, samples = found
        hint = "" if wide else " (float64 poses may lie up to 1e8 m from the origin)"
        raise PriorError(
            f"{prefix}: 'camera_pose' {reason}{hint} (samples {samples}); pass camera-to-world rigid transforms "
            "(OpenCV axes, metres)"
        )


def canonical_intrinsics(height: int, width: int, batch: int, device=None) -> Tensor:
    """(B, 3, 3) pinhole with focal max(H, W) and the principal point at the image centre."""
    f = float(max(height, width))
    K = torch.tensor([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]], device=device)
    return K.expand(batch, 3, 3)


#: OpenGL camera axes (x right, y up, z backward) <-> OpenCV's (x right, y down, z forward),
#: right-multiplied onto a camera-to-world pose; its own inverse.
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def convert_pose(m: np.ndarray, convention: str = "c2w", axes: str = "opencv") -> np.ndarray:
    """A pose as a file holds it -> camera-to-world with OpenCV axes: ``convention`` ``w2c``
    inverts it, ``axes`` ``opengl`` flips the camera's y and z axes."""
    m = np.linalg.inv(m) if convention == "w2c" else np.asarray(m, np.float64)
    return m @ GL_TO_CV if axes == "opengl" else m


def _rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Geodesic angle (degrees) between two rotations (3, 3)."""
    c = (np.trace(a.T @ b) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _direction_deg(a: np.ndarray, b: np.ndarray) -> float | None:
    """Angle (degrees) between two translations, None when either is ~0."""
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-6 or nb < 1e-6:
        return None
    return float(np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0))))


def _as_prior(c2w: np.ndarray) -> Prior:
    """(1, 4, 4) float64: the file's digits are kept (the model rounds to its own dtype), so the
    outputs' world frame is as precise as the given poses."""
    return {"camera_pose": torch.tensor(c2w, dtype=torch.float64)[None]}


@register_modality
class PoseModality(Modality):
    """Camera pose relative to the first view.

    Args:
        rotation: How rotation is encoded (``"canonical_rays"`` default, or ``"none"``).
        translation_scale: Multiplies the metric translation before encoding (1 = metres).
        rotation_noise: Training simulation: std of the rotation error in degrees (default 1).
        translation_noise: Training simulation: std of the translation error in metres
            (default 0.02) per axis.
        **kwargs: :class:`gcut3r.guidance.modality.Modality` arguments.
    """

    name = "pose"
    label = "P"
    heading = "R,t"
    inputs = ("camera_pose",)
    gt_keys = ("camera_pose",)
    in_channels = 6
    metric = True
    needs_first_view = True
    noise = {
        "rot_deg": "std in degrees of a rotation error about a random axis, in the camera frame",
        "trans_cm": "std in centimetres of the camera-centre error per axis",
    }
    file_help = "TUM trajectory, or one 4x4 (16 numbers) / 3x4 (12) camera-to-world pose per line or 4-line block"
    file_options = {
        "max_time_diff": "seconds within which a TUM pose is matched to a frame timestamp (0.02)",
        "convention": "c2w (camera-to-world, default) or w2c (world-to-camera, e.g. COLMAP's images.txt)",
        "axes": "opencv (x right, y down, z forward; default) or opengl (y up, z backward, e.g. nerfstudio)",
    }
    check_margin = 15.0  # degrees of relative-pose disagreement
    cli_alias = "poses"

    def __init__(
        self,
        rotation: RotationEncoding = "canonical_rays",
        translation_scale: float = 1.0,
        rotation_noise: float = 1.0,
        translation_noise: float = 0.02,
        **kwargs: Any,
    ) -> None:
        if rotation not in ("canonical_rays", "none"):
            raise ConfigError(f"rotation must be 'canonical_rays' or 'none', got {rotation!r}")
        self.in_channels = 6 if rotation == "canonical_rays" else 3
        super().__init__(**kwargs)
        self.rotation = rotation
        self.translation_scale = translation_scale
        self.rotation_noise = rotation_noise
        self.translation_noise = translation_noise

    # ------------------------------------------------------------------ the model's input
    def validate(self, prior: Mapping[str, Any], ctx: PriorContext) -> None:
        super().validate(prior, ctx)
        c2w = require_tensor(prior["camera_pose"], "camera_pose", ctx.where(self.name), (4, 4), ctx.batch)
        check_pose(c2w, ctx.present[self.name], ctx.where(self.name))

    def prepare(self, prior: Mapping[str, Any] | None, ctx: PriorContext) -> None:
        """Keep the first view's pose per sample (``pose/reference_c2w``) and publish the pose
        relative to it, computed in the prior's dtype (float64 priors, e.g. read from files with
        large world coordinates, lose no precision) and then rounded to float32. The model has
        already refused poses whose first view had none; relative translations beyond
        :data:`MAX_RELATIVE_TRANSLATION` (times ``translation_scale``) are refused here."""
        b = ctx.batch
        device = ctx.sequence_index.device
        first = ctx.sequence_index == 0
        present = ctx.present.get(self.name, torch.zeros(b, dtype=torch.bool, device=device))
        dtype = (
            prior["camera_pose"].dtype
            if prior is not None and prior["camera_pose"].dtype == torch.float64
            else torch.float32
        )
        eye = torch.eye(4, device=device, dtype=dtype).expand(b, 4, 4)
        ref = ctx.sequence.get("pose/reference_c2w", eye).to(dtype)
        if prior is not None and bool(present.any()):
            c2w = fill_absent(prior["camera_pose"].to(dtype), present, torch.eye(4))
            ref = torch.where((first & present)[:, None, None], c2w, ref)
            rel = relative_pose(c2w, ref).float()
            far = present & (rel[:, :3, 3].abs().amax(dim=1) * abs(self.translation_scale) > MAX_RELATIVE_TRANSLATION)
            if bool(far.any()):
                raise PriorError(
                    f"{ctx.where(self.name)}: samples {far.nonzero().flatten().tolist()} are more than "
                    f"{MAX_RELATIVE_TRANSLATION:g} m from the first view; the model's pose encoding is metric and "
                    "saturates beyond that: check the units (metres), or set translation_scale to shrink the scene"
                )
            ctx.shared["pose/relative_c2w"] = rel
            ctx.shared["pose/valid"] = present
        ctx.sequence["pose/reference_c2w"] = ref

    def encode(self, prior: Mapping[str, Any], ctx: PriorContext) -> Tensor:
        h, w = ctx.size
        rel = ctx.shared["pose/relative_c2w"]
        t = (rel[:, :3, 3] * self.translation_scale)[:, :, None, None].expand(-1, 3, h, w)
        if self.rotation == "none":
            return t
        rays = unit(camera_rays(canonical_intrinsics(h, w, ctx.batch, rel.device), h, w))
        return torch.cat([t, rotate(rel, rays).permute(0, 3, 1, 2)], dim=1)

    def encoding_flops(self, height: int, width: int, present: frozenset[str] = frozenset()) -> int:
        """Relative pose (one 4x4 product) and, with canonical rays, K_c^-1 and R per pixel."""
        rays = 2 * 2 * 9 * height * width if self.rotation == "canonical_rays" else 0
        return 2 * 64 + rays

    # ------------------------------------------------------------------ ground truth and noise
    def exact(self, gt: Mapping[str, Tensor]) -> Prior:
        return {"camera_pose": gt["camera_pose"]}

    def training_noise(self) -> dict[str, float]:
        return {"rot_deg": self.rotation_noise, "trans_cm": self.translation_noise * 100}

    def perturb(
        self, prior: Mapping[str, Tensor], levels: Mapping[str, float], generator: torch.Generator | None = None
    ) -> Prior:
        """Rotation R <- R R_noise with R_noise about a random axis by N(0, rot_deg) degrees (the
        camera frame), camera centre + N(0, trans_cm / 100) metres per axis. Draws
        ``randn(B, 3)``, ``randn(B)`` (the rotation) and ``randn(B, 3)``."""
        c2w = prior["camera_pose"].clone().float()
        b = c2w.shape[0]
        noise = random_rotation(b, levels.get("rot_deg", 0.0), generator).to(c2w.device)
        c2w[:, :3, :3] = c2w[:, :3, :3] @ noise
        trans_m = levels.get("trans_cm", 0.0) / 100
        c2w[:, :3, 3] += trans_m * torch.randn(b, 3, generator=generator).to(c2w.device)
        return {**prior, "camera_pose": c2w}

    def world_from_first(self, prior: Prior) -> Tensor | None:
        """The first view's camera-to-world pose: outputs move from its camera into the world."""
        return prior["camera_pose"]

    def interpretations(self, prior: Prior, transform: Any) -> dict[str, tuple[Prior, str]]:
        """The poses as read, inverted (world-to-camera for camera-to-world), with the camera's y
        and z axes flipped (OpenGL for OpenCV), or both; the fixes switch the file options
        (relative to the ones given)."""
        P = prior["camera_pose"][0].double().cpu().numpy()
        flip_c = "switch :convention (c2w <-> w2c; default c2w)"
        flip_a = "switch :axes (opencv <-> opengl; default opencv)"
        out = {}
        for label, convention, axes, fix in (
            ("inverted", "w2c", "opencv", flip_c),
            ("camera y, z flipped", "c2w", "opengl", flip_a),
            ("inverted, camera y, z flipped", "w2c", "opengl", f"{flip_c} and {flip_a}"),
        ):
            out[label] = (_as_prior(convert_pose(P, convention, axes)), fix)
        return out

    def disagreement(self, priors: Sequence[Prior | None], predicted: Sequence[Mapping[str, Any]]) -> float | None:
        """Mean over frames of the angle between the given and the predicted pose relative to
        the first frame: rotation (geodesic) plus translation direction, degrees."""
        if not priors or priors[0] is None:
            return None
        P0 = priors[0]["camera_pose"][0].double().cpu().numpy()
        C0 = np.asarray(predicted[0]["c2w"], np.float64)
        z = np.asarray(predicted[0].get("depth", np.ones(1)), np.float64)
        z = z[np.isfinite(z) & (z > 0)]
        # a translation shorter than 2 % of the scene's depth has no reliable direction
        min_baseline = 0.02 * float(np.median(z)) if len(z) else 0.0
        errors = []
        for p, pred in zip(priors[1:], predicted[1:], strict=True):
            if p is None:
                continue
            rel_p = np.linalg.inv(P0) @ p["camera_pose"][0].double().cpu().numpy()
            rel_c = np.linalg.inv(C0) @ np.asarray(pred["c2w"], np.float64)
            err = _rotation_deg(rel_p[:3, :3], rel_c[:3, :3])
            moved = np.linalg.norm(rel_c[:3, 3]) >= min_baseline
            direction = _direction_deg(rel_p[:3, 3], rel_c[:3, 3]) if moved else None
            errors.append(err + (direction if direction is not None else 0.0))
        return float(np.mean(errors)) if errors else None

    def pose_of(self, prior: Prior) -> Tensor | None:
        """This view's given camera-to-world pose (shown beside the predicted trajectory)."""
        return prior["camera_pose"]

    # ------------------------------------------------------------------ files
    def read_files(self, path: Path | None, options: Mapping[str, str], frames: FrameTable) -> PriorTrack:
        unknown = sorted(set(options) - set(self.file_options))
        if unknown:
            raise InputError(f"pose options {unknown} are unknown; use {sorted(self.file_options)}")
        if path is None:
            raise InputError("the pose prior needs a file (TUM, or one 4x4 / 3x4 pose per line)")
        max_diff = checked_number(
            options.get("max_time_diff", 0.02), "max_time_diff", 0, unit="seconds", error=InputError
        )
        convention, axes = options.get("convention", "c2w"), options.get("axes", "opencv")
        if convention not in ("c2w", "w2c") or axes not in ("opencv", "opengl"):
            raise InputError(
                f"{path}: pose :convention=c2w|w2c and :axes=opencv|opengl, got {convention!r} and {axes!r}"
            )
        track = self._read_poses(path, max_diff, frames)
        if convention == "c2w" and axes == "opencv":
            return track
        items = {
            i: _as_prior(convert_pose(p["camera_pose"][0].numpy(), convention, axes)) for i, p in track.items.items()
        }
        return PriorTrack(source=track.source, items=items)

    def _read_poses(self, path: Path, max_diff: float, frames: FrameTable) -> PriorTrack:
        rows = read_rows(path)
        width = row_width(rows, path)
        if width == 8:
            mats = []
            for n, r in enumerate(rows, start=1):
                try:
                    mats.append(tum_row_to_c2w(r))
                except ValueError as err:
                    raise InputError(f"{path}: row {n}: {err}") from err
            rows_of = match_timestamps([r[0] for r in rows], frames, path, max_diff)
            return PriorTrack(source=str(path), items={i: _as_prior(mats[j]) for i, j in rows_of.items()})
        if width == 4:
            if len(rows) % 4:
                raise InputError(f"{path}: 4x4 blocks need a multiple of 4 rows, got {len(rows)}")
            mats = [np.asarray(rows[i : i + 4], np.float64) for i in range(0, len(rows), 4)]
        elif width in (12, 16):
            mats = []
            for r in rows:
                m = np.eye(4)
                m[: width // 4] = np.asarray(r, np.float64).reshape(width // 4, 4)
                mats.append(m)
        else:
            raise InputError(
                f"{path}: {width} numbers per row; poses need TUM (8: t tx ty tz qx qy qz qw), "
                "4x4 (16 per row or 4-row blocks) or 3x4 (12 per row)"
            )
        rows_of = one_per_frame(mats, frames, path, "poses")
        items = {i: _as_prior(mats[j]) for i, j in rows_of.items() if not is_nan_row(mats[j][:3].ravel().tolist())}
        return PriorTrack(source=str(path), items=items)

    def write_files(self, path: Path, priors: Mapping[int, Prior], frames: FrameTable) -> None:
        """One 4x4 camera-to-world pose (16 numbers, row-major) per input frame, ``nan`` rows
        for frames without one."""
        with open(path, "w") as f:
            f.write("# camera-to-world 4x4 per input frame (row-major, OpenCV axes); nan = none\n")
            for info in frames.frames:
                p = priors.get(info.index)
                values = p["camera_pose"][0].double().flatten().tolist() if p is not None else [float("nan")] * 16
                f.write(" ".join(f"{x:.10g}" for x in values) + "\n")
