"""Random prior subsets: distribution, per-view draws, the first-view pose rule, simulation."""

from __future__ import annotations

from collections import Counter

import pytest
import torch
from prior_views import guided_tiny, training_batch

from gcut3r.guidance.combinations import all_combinations, parse_combination, short_label
from gcut3r.train.priors import PriorSampler, PriorSampling


def test_combinations_and_labels():
    names = ["intrinsics", "pose", "depth"]
    combos = all_combinations(names)
    assert len(combos) == 8 and combos[0] == "none" and combos[-1] == "intrinsics+pose+depth"
    assert [short_label(c) for c in combos] == ["none", "K", "P", "D", "KP", "KD", "PD", "KPD"]
    assert parse_combination("KD", names) == ("intrinsics", "depth") == parse_combination("depth+intrinsics", names)
    with pytest.raises(ValueError, match=r"no modality of the model has the letter\(s\) \['X'\]"):
        parse_combination("KX", names)
    with pytest.raises(ValueError, match=r"names unknown modalities \['lidar'\]"):
        parse_combination("depth+lidar", names)
    assert parse_combination("K+D", names) == ("intrinsics", "depth")  # letters joined by + work too
    with pytest.raises(ValueError, match="run together"):
        parse_combination("kd", names)


def test_default_draw_is_uniform_over_the_eight_combinations():
    model = guided_tiny()
    sampler = PriorSampler(model.guidance.modalities)
    drawn = sampler.draw(8000, 3, torch.Generator().manual_seed(0))
    assert all(row == drawn[0] for row in drawn)  # per sample: the same combination in every view
    counts = Counter(drawn[0])
    assert set(counts) == set(all_combinations(list(model.guidance.modalities)))
    assert all(abs(n / 8000 - 1 / 8) < 0.015 for n in counts.values())


def test_custom_probabilities_and_per_view():
    model = guided_tiny()
    sampler = PriorSampler(model.guidance.modalities, PriorSampling(probabilities={"none": 1, "KPD": 3}, per_view=True))
    drawn = sampler.draw(4000, 4, torch.Generator().manual_seed(1))
    share = sum(k == "intrinsics+pose+depth" for row in drawn for k in row) / (4 * 4000)
    assert abs(share - 0.75) < 0.02
    assert any(drawn[0][b] != drawn[1][b] for b in range(4000))  # per view


def test_later_view_pose_forces_a_first_view_pose():
    model = guided_tiny()
    sampler = PriorSampler(model.guidance.modalities, PriorSampling(per_view=True))
    masks = sampler.masks([["none", "none"], ["pose", "none"]], "cpu")
    assert masks[0]["pose"].tolist() == [True, False] and masks[1]["pose"].tolist() == [True, False]


def test_apply_builds_priors_the_model_accepts():
    model = guided_tiny().eval()
    sampler = PriorSampler(model.guidance.modalities)
    batch = training_batch()
    views, _ = sampler.apply(batch, torch.Generator().manual_seed(3), combos=[["KD", "P"]] * 3)
    assert "camera_pose" in batch[0] and "priors" not in batch[0]  # the input batch is not modified
    assert views[0]["priors"]["depth"]["mask"].tolist() == [True, False]
    assert views[0]["priors"]["pose"]["mask"].tolist() == [False, True]
    with torch.no_grad():
        model.forward_sequence(views)
    again, _ = sampler.apply(batch, torch.Generator().manual_seed(3), combos=[["KD", "P"]] * 3)
    assert torch.equal(again[1]["priors"]["depth"]["depthmap"], views[1]["priors"]["depth"]["depthmap"])


def test_exact_priors_without_simulation():
    model = guided_tiny()
    sampler = PriorSampler(model.guidance.modalities, PriorSampling(simulate=False))
    batch = training_batch()
    views, _ = sampler.apply(batch, torch.Generator(), combos=[["KPD", "KPD"]] * 3)
    assert torch.equal(views[2]["priors"]["depth"]["depthmap"], batch[2]["depthmap"])
    assert torch.equal(views[2]["priors"]["intrinsics"]["camera_intrinsics"], batch[2]["camera_intrinsics"])


def test_missing_frames_drop_priors_after_the_first_view():
    model = guided_tiny()
    sampler = PriorSampler(
        model.guidance.modalities, PriorSampling(probabilities={"KPD": 1}, missing_frames=0.5, simulate=False)
    )
    views, _ = sampler.apply(training_batch(batch=2, views=3), torch.Generator().manual_seed(0))
    assert all(bool(views[0]["priors"][n]["mask"].all()) for n in ("intrinsics", "pose", "depth"))
    later = [bool(m) for v in views[1:] for p in v.get("priors", {}).values() for m in p["mask"]]
    assert later.count(False) > 0


def _mixed_metric_batch(scale: float = 7.0):
    """Two samples of the same scene: sample 0 metric, sample 1 non-metric (its world x ``scale``)."""
    batch = training_batch(batch=2)
    out = []
    for v in batch:
        v = dict(v)
        v["pts3d"] = v["pts3d"].clone()
        v["depthmap"] = v["depthmap"].clone()
        v["camera_pose"] = v["camera_pose"].clone()
        for key in ("pts3d", "depthmap"):
            v[key][1] = v[key][0] * scale
        v["camera_pose"][1] = v["camera_pose"][0]
        v["camera_pose"][1, :3, 3] *= scale
        v["valid_mask"] = v["valid_mask"].clone()
        v["valid_mask"][1] = v["valid_mask"][0]
        v["is_metric"] = torch.tensor([True, False])
        out.append(v)
    return out


def test_non_metric_samples_lose_metric_priors_by_default():
    model = guided_tiny()
    assert {n: m.metric for n, m in model.guidance.modalities.items()} == {
        "intrinsics": False,
        "pose": True,
        "depth": True,
    }
    batch = _mixed_metric_batch()
    views, _ = PriorSampler(model.guidance.modalities).apply(
        batch, torch.Generator().manual_seed(0), combos=[["KPD", "KPD"]] * 3
    )
    for v in views:
        assert v["priors"]["intrinsics"]["mask"].tolist() == [True, True]
        assert v["priors"]["pose"]["mask"].tolist() == [True, False]
        assert v["priors"]["depth"]["mask"].tolist() == [True, False]
    kept, _ = PriorSampler(model.guidance.modalities, PriorSampling(non_metric="keep", simulate=False)).apply(
        batch, torch.Generator().manual_seed(0), combos=[["KPD", "KPD"]] * 3
    )
    assert kept[1]["priors"]["depth"]["mask"].tolist() == [True, True]
    assert torch.equal(kept[1]["priors"]["depth"]["depthmap"][1], batch[1]["depthmap"][1])  # its own units
    with pytest.raises(ValueError, match="non_metric must be"):
        PriorSampler(model.guidance.modalities, PriorSampling(non_metric="rescale"))


def test_normalise_puts_a_non_metric_scene_at_unit_scale():
    """The non-metric sample is the metric one scaled by 7: after 'normalise' its priors equal the
    metric sample's priors divided by that sample's own mean point distance from camera 0."""
    model = guided_tiny()
    batch = _mixed_metric_batch(scale=7.0)
    sampler = PriorSampler(model.guidance.modalities, PriorSampling(non_metric="normalise", simulate=False))
    views, _ = sampler.apply(batch, torch.Generator().manual_seed(0), combos=[["PD", "PD"]] * 3)
    centre = batch[0]["camera_pose"][0, :3, 3]
    dist = [((v["pts3d"][0] - centre).norm(dim=-1) * v["valid_mask"][0]).sum() for v in batch]
    f = float(sum(dist) / sum(v["valid_mask"][0].sum() for v in batch))
    for v, raw in zip(views, batch, strict=True):
        d = v["priors"]["depth"]["depthmap"]
        torch.testing.assert_close(d[1], raw["depthmap"][0] / f, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(d[0], raw["depthmap"][0])  # the metric sample is untouched
        t = v["priors"]["pose"]["camera_pose"][:, :3, 3]
        torch.testing.assert_close(t[1], raw["camera_pose"][0, :3, 3] / f, rtol=1e-5, atol=1e-6)
        assert torch.equal(v["depthmap"], raw["depthmap"])  # the loss's ground truth is unchanged
