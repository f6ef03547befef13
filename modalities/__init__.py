"""The built-in prior modalities of G-CUT3R: camera intrinsics (``intrinsics.py``, letter K), camera
pose (``pose.py``, P) and depth (``depth.py``, D).

They register through the ``gcut3r.modalities`` entry-point group in ``pyproject.toml`` and use
only the public contract of :class:`gcut3r.guidance.Modality`, exactly like a third-party plugin
(``README.md`` here: how to add one). ``gcut3r/`` never imports this package.
"""

#: The paper's modalities, in the paper's order (K, P, D); recipes/guidance/paper.yaml names them too.
PAPER = ("intrinsics", "pose", "depth")


def paper_guidance():
    """The paper's ``GuidanceConfig``, equal to ``recipes/guidance/paper.yaml`` (tested): K, P, D
    with the paper's encodings (pose X^P = t, 3 channels), 4-block ViTs, a ZeroConv at each of the
    taps 0-4 (``recipes/README.md`` marks each value "paper" or "choice")."""
    from gcut3r.guidance import GuidanceConfig

    return GuidanceConfig(
        modalities=PAPER,
        modality_args={
            "intrinsics": {"ray_mode": "paper"},
            "pose": {"rotation": "none"},
            "depth": {"scale": "log", "max_depth": 100.0},
        },
    )
