"""The network end to end on tiny windows: training losses and gradients, inference outputs, bad input."""

import pytest
import torch

from segtrack.models import LOSS_KEYS, TINY, build_model

T, H, W = 2, 64, 96


def window_targets(num_frames=T, shift=4):
    """Two cars (ids 1001, 1002) and a pedestrian moving right; an ignore region on the top rows."""
    targets = []
    for t in range(num_frames):
        dx = t * shift
        boxes = torch.tensor(
            [[4.0 + dx, 20.0, 34.0 + dx, 44.0], [40.0 + dx, 24.0, 70.0 + dx, 50.0], [76.0, 8.0, 88.0, 60.0]]
        )
        masks = torch.zeros(3, H, W, dtype=torch.uint8)
        for k, b in enumerate(boxes.long().tolist()):
            masks[k, b[1] : b[3], b[0] : b[2]] = 1
        ignore = torch.zeros(H, W, dtype=torch.uint8)
        ignore[:6] = 1
        targets.append(
            {
                "boxes": boxes,
                "labels": torch.tensor([1, 1, 2]),
                "masks": masks,
                "track_ids": torch.tensor([1001, 1002, 2001]),
                "ignore_mask": ignore,
            }
        )
    return targets


@pytest.mark.parametrize(
    "overrides",
    [
        dict(temporal="bilstm", association_source="mask", pono_stages=[1, 2, 3]),
        dict(temporal="conv3d", temporal_layers=2, association_source="roi"),
        dict(temporal="lstm", temporal_layers=2, layout="fpn", pono_stages=[2], pono_mode="concat"),
        dict(temporal="bilstm", layout="fpn", association_source="mask", mask_image_detail=True),
        dict(temporal="bilstm", layout="fpn", association_source="mask", mask_image_detail=True, mask_resolution=56),
    ],
    ids=["c4-bilstm-mask-pono", "c4-conv3d-roi", "fpn-lstm2-concat", "fpn-bilstm-mask-detail", "fpn-mask-56"],
)
def test_training_step_returns_every_loss_and_gradients_reach_all_stages(overrides):
    torch.manual_seed(0)
    # a margin far above the random-init embedding distances: every valid triplet gives a loss > 0
    model = build_model(TINY.replace(triplet_margin=50.0, **overrides)).train()
    images = torch.rand(T, 3, H, W)
    losses, detections = model(images, window_targets())
    assert detections == []
    assert sorted(losses) == sorted(LOSS_KEYS)
    assert all(torch.isfinite(v) and v.dim() == 0 for v in losses.values())
    assert losses["loss_association"].item() > 0  # two cars of distinct ids: valid triplets exist
    sum(losses.values()).backward()

    def grad_norm(module):
        return sum(p.grad.abs().sum().item() for p in module.parameters() if p.grad is not None)

    assert grad_norm(model.backbone.resnet_parts()["conv1"]) > 0
    assert grad_norm(model.temporal) > 0
    assert grad_norm(model.roi_heads.association_head) > 0
    assert grad_norm(model.roi_heads.mask_head) > 0 and grad_norm(model.rpn.head) > 0
    if model.roi_heads.mask_detail is not None:
        assert grad_norm(model.roi_heads.mask_detail) > 0
    if model.roi_heads.mask_refine is not None:
        assert grad_norm(model.roi_heads.mask_refine) > 0


def test_mask_detail_head_starts_as_identity_and_reads_only_the_pixels_inside_its_boxes():
    from segtrack.models import MaskDetailHead

    torch.manual_seed(3)
    head = MaskDetailHead(4)
    features = torch.rand(2, 4, 28, 28)  # non-negative, as after the mask head's ReLU
    image = torch.rand(2, 3, 40, 60)
    boxes = [torch.tensor([[5.0, 4.0, 20.0, 30.0]]), torch.tensor([[30.0, 10.0, 50.0, 25.0]])]
    assert torch.equal(head(features, image, boxes), features)
    torch.nn.init.normal_(head.conv_b.weight, std=0.1)
    out = head(features, image, boxes)
    outside = image.clone()
    outside[0, :, 32:, :] = 0.0  # below frame 0's box (rows 4..30, plus the bilinear margin)
    outside[1, :, :, :28] = 0.0  # left of frame 1's box
    assert torch.allclose(head(features, outside, boxes), out)
    inside = image.clone()
    inside[0, :, 10:20, 8:16] = 1.0 - inside[0, :, 10:20, 8:16]
    changed = head(features, inside, boxes)
    assert not torch.allclose(changed[0], out[0]) and torch.allclose(changed[1], out[1])
    # However negative the refinement gets, the mask head below keeps its gradient (no ReLU after
    # the residual sum: a demo run once lost every mask to that).
    torch.nn.init.zeros_(head.conv_b.weight)
    torch.nn.init.constant_(head.conv_b.bias, -100.0)
    features.requires_grad_(True)
    refined = head(features, image, boxes)
    (grad,) = torch.autograd.grad(refined.sum(), features)
    assert refined.max() < 0 and torch.allclose(grad, torch.ones_like(grad))


def test_mask_rois_per_image_caps_what_the_mask_head_sees():
    seen = []

    def count(module, inputs, output):
        seen.append(inputs[0].shape[0])

    for cap, expect_at_most in ((0, None), (2, 2 * T)):
        torch.manual_seed(0)
        model = build_model(TINY.replace(layout="fpn", mask_rois_per_image=cap)).train()
        handle = model.roi_heads.mask_head.register_forward_hook(count)
        losses, _ = model(torch.rand(T, 3, H, W), window_targets())
        handle.remove()
        assert torch.isfinite(losses["loss_mask"])
        if expect_at_most is None:
            uncapped = seen[-1]
        else:
            assert seen[-1] == expect_at_most < uncapped  # 2 per frame, fewer than all positives
    with pytest.raises(ValueError, match="mask_rois_per_image"):
        TINY.replace(mask_rois_per_image=-1)


def test_mask_refine_head_starts_as_upsampling_and_doubles_the_mask_side():
    from segtrack.models import MaskRefineHead

    torch.manual_seed(4)
    head = MaskRefineHead(3)
    logits = torch.randn(2, 3, 28, 28)
    image = torch.rand(2, 3, 40, 60)
    boxes = [torch.tensor([[5.0, 4.0, 20.0, 30.0]]), torch.tensor([[30.0, 10.0, 50.0, 25.0]])]
    out = head(logits, image, boxes)
    assert out.shape == (2, 3, 56, 56)
    upsampled = torch.nn.functional.interpolate(logits, size=[56, 56], mode="bilinear", align_corners=False)
    assert torch.equal(out, upsampled)  # zero-initialised correction
    torch.nn.init.normal_(head.correct.conv_b.weight, std=0.1)
    inside = image.clone()
    inside[0, :, 10:20, 8:16] = 1.0 - inside[0, :, 10:20, 8:16]
    changed, before = head(logits, inside, boxes), head(logits, image, boxes)
    assert not torch.allclose(changed[0], before[0]) and torch.allclose(changed[1], before[1])


def test_mask_resolution_56_gives_56x56_masks_and_bad_values_are_refused():
    torch.manual_seed(0)
    model = build_model(TINY.replace(layout="fpn", mask_resolution=56, detections_per_img=5)).eval()
    logit_sizes, refined_sizes = [], []
    model.roi_heads.mask_predictor.register_forward_hook(lambda m, i, o: logit_sizes.append(o.shape[-1]) and None)
    model.roi_heads.mask_refine.register_forward_hook(lambda m, i, o: refined_sizes.append(o.shape[-1]) and None)
    with torch.no_grad():
        _, dets = model(torch.rand(T, 3, H, W))
    assert set(logit_sizes) == {28} and set(refined_sizes) == {56}
    assert dets[0]["masks"].shape[-2:] == (H, W)  # pasted to the frame
    with pytest.raises(ValueError, match="mask_resolution"):
        TINY.replace(mask_resolution=112)


def test_balanced_subset_spreads_the_mask_rois_over_the_objects():
    from segtrack.models.roi_heads import balanced_subset

    # 20 proposals on a large object, 3 and 1 on small ones, 8 on a medium one
    groups = torch.tensor([0] * 20 + [1] * 3 + [2] * 1 + [3] * 8)
    torch.manual_seed(0)
    for k, expected in ((4, [1, 1, 1, 1]), (7, [2, 2, 1, 2]), (12, [4, 3, 1, 4]), (32, [20, 3, 1, 8])):
        picked = balanced_subset(groups, k)
        assert picked.numel() == k == len(set(picked.tolist()))  # k distinct elements
        assert torch.bincount(groups[picked], minlength=4).tolist() == expected  # round-robin
    # an unfinished round goes to random groups: 8 = 7 + one of the groups with members left
    counts = {tuple(torch.bincount(groups[balanced_subset(groups, 8)], minlength=4).tolist()) for _ in range(30)}
    assert counts == {(3, 2, 1, 2), (2, 3, 1, 2), (2, 2, 1, 3)}
    # random within a group: the large object's picks vary from call to call
    draws = {tuple(sorted(balanced_subset(groups, 4).tolist())) for _ in range(20)}
    assert len(draws) > 1
    scripted = torch.jit.script(balanced_subset)  # network code stays scriptable
    assert torch.bincount(groups[scripted(groups, 7)], minlength=4).tolist() == [2, 2, 1, 2]


def test_eval_returns_documented_shapes_at_input_size():
    torch.manual_seed(1)
    model = build_model(TINY).eval()
    images = torch.rand(3, 3, 50, 70)  # not a multiple of 32: padded inside, mapped back
    with torch.no_grad():
        losses, detections = model(images)
    assert losses == {} and len(detections) == 3
    for det in detections:
        n = det["boxes"].shape[0]
        assert 0 < n <= TINY.detections_per_img
        assert det["boxes"].shape == (n, 4) and det["labels"].dtype == torch.int64
        assert det["scores"].shape == (n,) and det["embeddings"].shape == (n, 128)
        assert det["masks"].shape == (n, 1, 50, 70)
        assert 0.0 <= float(det["masks"].min()) and float(det["masks"].max()) <= 1.0
        assert set(det["labels"].tolist()) <= {1, 2}
        assert float(det["boxes"][:, 2].max()) <= 70 and float(det["boxes"][:, 3].max()) <= 50


def test_resize_option_maps_detections_back_to_input_size():
    torch.manual_seed(2)
    model = build_model(TINY.replace(min_size=32, max_size=48)).eval()
    with torch.no_grad():
        _, detections = model(torch.rand(1, 3, 64, 96))
    assert detections[0]["masks"].shape[-2:] == (64, 96)
    assert float(detections[0]["boxes"][:, 2].max()) > 48  # boxes scaled back up to 96 wide
    model.train()
    losses, _ = model(torch.rand(T, 3, H, W), window_targets())
    assert all(torch.isfinite(v) for v in losses.values())


def test_empty_targets_train_background_only():
    torch.manual_seed(3)
    model = build_model(TINY).train()
    empty = {
        "boxes": torch.zeros(0, 4),
        "labels": torch.zeros(0, dtype=torch.int64),
        "masks": torch.zeros(0, H, W, dtype=torch.uint8),
        "track_ids": torch.zeros(0, dtype=torch.int64),
        "ignore_mask": torch.zeros(H, W, dtype=torch.uint8),
    }
    losses, _ = model(torch.rand(T, 3, H, W), [empty, dict(empty)])
    assert sorted(losses) == sorted(LOSS_KEYS)
    for key in ("loss_rpn_box_reg", "loss_box_reg", "loss_mask", "loss_association"):
        assert losses[key].item() == 0.0, key
    assert losses["loss_objectness"].item() > 0 and losses["loss_classifier"].item() > 0
    sum(losses.values()).backward()  # zero losses stay connected to the graph
    # one empty frame next to an annotated one works as well
    losses, _ = model(torch.rand(T, 3, H, W), [empty, window_targets(1)[0]])
    assert losses["loss_mask"].item() > 0


def test_ignore_region_removes_roi_negatives():
    torch.manual_seed(4)
    model = build_model(TINY).train()
    heads = model.roi_heads
    target = window_targets(1)[0]
    target["ignore_mask"] = torch.zeros(H, W, dtype=torch.uint8)
    target["ignore_mask"][:, 48:] = 1  # right half ignored
    proposals = [torch.tensor([[50.0, 2.0, 90.0, 18.0], [2.0, 2.0, 30.0, 16.0]]).repeat(20, 1)]
    boxes, _, labels, _ = heads.sample_rois([p.clone() for p in proposals], [target])
    inside = (boxes[0][:, 0] >= 48) & (labels[0] == 0)
    assert not inside.any()  # no background RoI sampled in the ignored half
    assert ((boxes[0][:, 0] < 48) & (labels[0] == 0)).any()  # background elsewhere is still learnt


def _bad(targets, frame, **changes):
    out = [dict(t) for t in targets]
    out[frame].update(changes)
    return out


def test_malformed_inputs_raise_clear_errors():
    model = build_model(TINY).train()
    images = torch.rand(T, 3, H, W)
    good = window_targets()
    with pytest.raises(ValueError, match=r"\[T, 3, H, W\]"):
        model(images[0], good)
    with pytest.raises(ValueError, match=r"\[T, 3, H, W\]"):
        model(torch.rand(T, 1, H, W), good)
    with pytest.raises(ValueError, match="float"):
        model((images * 255).to(torch.uint8), good)
    with pytest.raises(ValueError, match="targets are required"):
        model(images)
    with pytest.raises(ValueError, match="1 target dicts for a window of 2"):
        model(images, good[:1])
    with pytest.raises(ValueError, match=r"targets\[1\]\['masks'\] are 32x96 but the frames are 64x96"):
        model(images, _bad(good, 1, masks=good[1]["masks"][:, :32]))
    with pytest.raises(ValueError, match=r"ignore_mask'\] must be \[64, 96\]"):
        model(images, _bad(good, 0, ignore_mask=torch.zeros(60, 96, dtype=torch.uint8)))
    outside = good[0]["boxes"].clone()
    outside[1, 2] = 120.0
    with pytest.raises(ValueError, match=r"targets\[0\]\['boxes'\]\[1\].*x2 <= 96"):
        model(images, _bad(good, 0, boxes=outside))
    with pytest.raises(ValueError, match="labels'\\] must lie in 1..2"):
        model(images, _bad(good, 0, labels=torch.tensor([1, 10, 2])))
    with pytest.raises(ValueError, match="lacks 'track_ids'"):
        model(images, [{k: v for k, v in t.items() if k != "track_ids"} for t in good])
    with pytest.raises(ValueError, match="Int64"):
        model(images, _bad(good, 0, labels=torch.tensor([1, 1, 2], dtype=torch.int32)))
    model.eval()
    with pytest.raises(ValueError, match="keep=3 must lie in 0..T=2"):
        model.stream(images, [], 3)
    with pytest.raises(ValueError, match="expects 0 or 2"):
        model.stream(images, [torch.zeros(1)], 1)


def test_no_detections_gives_empty_tensors_of_the_documented_shapes():
    model = build_model(TINY.replace(box_score_thresh=1.0, norm="frozen_bn", pono_stages=[4])).eval()
    with torch.no_grad():
        _, detections = model(torch.rand(T, 3, H, W))
    for det in detections:
        assert det["boxes"].shape == (0, 4) and det["labels"].shape == (0,) and det["scores"].shape == (0,)
        assert det["masks"].shape == (0, 1, H, W) and det["embeddings"].shape == (0, 128)


def test_fix_workload_gives_exact_roi_and_detection_counts():
    """The benchmark's fixed-work mode must not depend on the (untrained) weights."""
    for seed in (0, 1):
        torch.manual_seed(seed)
        model = build_model(TINY.replace(norm="frozen_bn", temporal="conv3d")).eval()
        model.fix_workload(num_rois=7, num_detections=11)
        with torch.no_grad():
            image_list, _ = model.transform(torch.rand(T, 3, H, W))
            features, _ = model._temporal(model.backbone(image_list.tensors), [], T)
            proposals, _ = model.rpn(image_list, features)
            _, detections = model(torch.rand(T, 3, H, W))
        assert [p.shape[0] for p in proposals] == [7] * T
        assert [d["boxes"].shape[0] for d in detections] == [11] * T
