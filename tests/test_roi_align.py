"""Pixel-exact RoI pooling, mask targets and pasting (segtrack.models.roi_align) on real masks."""

import numpy as np
import pytest
import torch
from torchvision.models.detection.roi_heads import paste_masks_in_image, project_masks_on_boxes
from torchvision.ops import MultiScaleRoIAlign, roi_align

from segtrack.data import read_mots_txt
from segtrack.models import PyramidRoIAlign, mask_loss, paste_masks, project_masks
from segtrack.models.roi_align import pool_rois, separable_roi_align


def _real_masks(kitti_mots_dir, sequence="0019", frames=range(0, 200, 20), class_id=2, scale=0.5):
    """Pedestrian masks of real KITTI MOTS frames, downscaled (nearest) to `scale` so they are small."""
    seq = read_mots_txt(kitti_mots_dir / "instances_txt" / f"{sequence}.txt")
    masks = []
    for f in frames:
        for obj in seq.frames.get(f, []):
            if obj.class_id != class_id:
                continue
            m = obj.decode()
            h, w = m.shape
            small = torch.nn.functional.interpolate(
                torch.from_numpy(m)[None, None].float(), size=(int(h * scale), int(w * scale)), mode="nearest"
            )[0, 0]
            if small.sum() >= 20:
                masks.append(small)
    assert len(masks) >= 10, "expected pedestrians in the chosen frames"
    return masks


def _boxes(masks):
    out = []
    for m in masks:
        ys, xs = torch.where(m > 0)
        out.append([xs.min().item(), ys.min().item(), xs.max().item() + 1.0, ys.max().item() + 1.0])
    return torch.tensor(out)


def _iou(a, b):
    a, b = a > 0.5, b > 0.5
    return ((a & b).flatten(1).sum(1).float() / (a | b).flatten(1).sum(1).clamp(min=1).float()).numpy()


def test_perfect_targets_pasted_back_reproduce_small_real_masks(kitti_mots_dir):
    masks = _real_masks(kitti_mots_dir)
    h, w = masks[0].shape
    gt = torch.stack(masks)  # one frame holding all masks (overlaps do not matter here)
    boxes = _boxes(masks)
    matched = torch.arange(len(masks))
    ours = paste_masks(project_masks(gt, boxes, matched, 28)[:, None], boxes, h, w)[:, 0]
    legacy = paste_masks_in_image(project_masks_on_boxes(gt, boxes, matched, 28)[:, None], boxes, (h, w))[:, 0]
    ours_iou, legacy_iou = _iou(ours, gt), _iou(legacy, gt)
    assert ours_iou.mean() > 0.97 and ours_iou.min() > 0.9
    # the legacy half-pixel offsets cost small objects several IoU points
    assert legacy_iou.mean() < ours_iou.mean() - 0.03


def test_paste_masks_places_a_box_exactly_and_leaves_outside_zero():
    masks = torch.ones(2, 1, 28, 28)
    boxes = torch.tensor([[3.0, 2.0, 9.0, 12.0], [-4.0, 5.0, 4.0, 30.0]])  # second one leaves the image
    out = paste_masks(masks, boxes, 20, 16)
    expected = torch.zeros(2, 20, 16)
    expected[0, 2:12, 3:9] = 1
    expected[1, 5:20, 0:4] = 1
    assert torch.equal(out[:, 0] > 0.5, expected > 0.5)
    empty = paste_masks(torch.ones(0, 1, 28, 28), torch.zeros(0, 4), 20, 16)
    assert empty.shape == (0, 1, 20, 16)


def test_pyramid_roi_align_levels_match_torchvision_and_pool_with_half_pixel_offset():
    torch.manual_seed(0)
    names = ["0", "1", "2", "3"]
    feats = {n: torch.randn(2, 4, 64 // 2**i, 96 // 2**i) for i, n in enumerate(names)}
    boxes = [torch.tensor([[1.0, 2.0, 9.0, 30.0], [10.0, 10.0, 200.0, 150.0]]), torch.tensor([[5.0, 5.0, 60.0, 40.0]])]
    ours = PyramidRoIAlign(names, [4, 8, 16, 32], 7, 2)
    theirs = MultiScaleRoIAlign(names, 7, 2)
    theirs(feats, boxes, [(256, 384), (256, 384)])  # sets up its level mapper
    rois = torch.cat([torch.cat([torch.full((len(b), 1), float(i)), b], 1) for i, b in enumerate(boxes)])
    expected_levels = theirs.map_levels(boxes)
    assert torch.equal(ours.levels(rois), expected_levels)
    pooled = ours(feats, boxes, [(256, 384), (256, 384)])
    for r in range(rois.shape[0]):
        k = int(expected_levels[r])
        ref = roi_align(feats[names[k]], rois[r : r + 1], [7, 7], 1.0 / 2 ** (k + 2), 2, True)
        assert torch.allclose(pooled[r : r + 1], ref)
    scripted = torch.jit.script(ours)
    assert torch.allclose(scripted(feats, boxes, [(256, 384), (256, 384)]), pooled)


def test_mask_loss_is_low_for_the_projected_targets_and_high_for_their_inverse():
    masks = torch.zeros(2, 40, 40)
    masks[0, 5:25, 8:14] = 1
    masks[1, 10:30, 20:38] = 1
    boxes = _boxes(list(masks))
    matched = torch.tensor([0, 1])
    labels = torch.tensor([2, 1])
    targets = project_masks(masks, boxes, matched, 28)
    logits = torch.full((2, 3, 28, 28), -20.0)
    good, bad = logits.clone(), logits.clone()
    clamped = targets.clamp(1e-6, 1 - 1e-6)
    for r, c in enumerate(labels.tolist()):
        good[r, c] = torch.log(clamped[r] / (1 - clamped[r]))  # logits whose sigmoid is the target
        bad[r, c] = -good[r, c]
    low = mask_loss(good, [boxes], [masks], [labels], [matched])
    high = mask_loss(bad, [boxes], [masks], [labels], [matched])
    # the minimum of the cross-entropy is the targets' own entropy (soft at the box edges)
    entropy = torch.nn.functional.binary_cross_entropy(clamped, targets)
    assert targets.min() >= 0 and targets.max() <= 1 and (targets > 0.99).float().mean() > 0.8
    assert abs(low.item() - entropy.item()) < 1e-4 and high.item() > low.item() + 5.0
    none = mask_loss(torch.zeros(0, 3, 28, 28), [torch.zeros(0, 4)], [masks], [labels], [torch.zeros(0, dtype=torch.int64)])
    assert none.item() == 0.0


@pytest.mark.parametrize("output_size,sampling_ratio", [(7, 2), (14, 2), (5, 3)])
def test_separable_roi_align_matches_torchvision_forward_and_backward(output_size, sampling_ratio):
    torch.manual_seed(1)
    feats = torch.randn(3, 5, 12, 20, requires_grad=True)
    # inside, partly and wholly outside the map, tiny, touching the last row/column, an empty frame (2)
    rois = torch.tensor([
        [0, 3.0, 4.0, 30.0, 21.0], [1, -6.0, -3.0, 12.0, 9.0], [0, 70.0, 40.0, 95.0, 60.0],
        [1, 10.0, 10.0, 10.5, 10.4], [0, 60.0, 30.0, 80.0, 48.0], [1, 0.0, 0.0, 80.0, 48.0],
        [0, -40.0, -40.0, -30.0, -30.0],
    ])
    ours = separable_roi_align(feats, rois, output_size, 0.25, sampling_ratio)
    ref = roi_align(feats, rois, [output_size, output_size], 0.25, sampling_ratio, True)
    assert torch.allclose(ours, ref, atol=1e-5)
    grad = torch.randn_like(ref)
    (g_ours,) = torch.autograd.grad(ours, feats, grad)
    (g_ref,) = torch.autograd.grad(ref, feats, grad)
    assert torch.allclose(g_ours, g_ref, atol=1e-5)
    assert separable_roi_align(feats, rois[:0], output_size, 0.25, sampling_ratio).shape == (0, 5, output_size, output_size)


def test_pool_rois_uses_the_separable_form_only_for_small_trainable_cpu_maps(monkeypatch):
    import segtrack.models.roi_align as module

    calls = []
    monkeypatch.setattr(module, "separable_roi_align", lambda *a: calls.append(a) or roi_align(a[0], a[1], [a[2], a[2]], a[3], a[4], True))
    feats = torch.randn(1, 4, 8, 8)
    rois = torch.tensor([[0, 1.0, 1.0, 20.0, 20.0]])
    pool_rois(feats, rois, 7, 0.25, 2)  # no grad: torchvision's kernel
    pool_rois(feats.requires_grad_(), rois, 7, 0.25, 0)  # adaptive sampling: torchvision's kernel
    pool_rois(feats, rois, 7, 0.25, 2, max_elements=10)  # too large: torchvision's kernel
    assert not calls
    pool_rois(feats, rois, 7, 0.25, 2)
    assert len(calls) == 1


@pytest.mark.parametrize("fn", [paste_masks, project_masks, separable_roi_align, pool_rois])
def test_functions_are_scriptable(fn):
    torch.jit.script(fn)


def test_levels_of_tiny_and_huge_boxes_are_clamped():
    pool = PyramidRoIAlign(["0", "1", "2", "3"], [4, 8, 16, 32], 7)
    rois = torch.tensor([[0, 0, 0, 2.0, 2.0], [0, 0, 0, 5000.0, 5000.0]])
    assert pool.levels(rois).tolist() == [0, 3]
    with pytest.raises(ValueError, match="strides"):
        PyramidRoIAlign(["0", "1"], [4, 12], 7)
    assert np.isclose(pool.scales[0], 0.25)
