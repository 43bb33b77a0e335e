"""Unit behaviour of the training layer: loss weights, schedules, tracker overrides, validation
plumbing (collector, resizing, metric names), data module errors (pretrained loading: test_pretrained.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from segtrack.training.datamodule import MotsDataModule
from segtrack.training.module import SegTrackModule
from segtrack.training.schedules import lr_factor_fn
from segtrack.pipeline import DetectionCollector, flatten_metrics, frame_detections

TINY_NET = {"backbone_depth": 18, "base_width": 8, "norm": "group", "temporal": "none", "mask_head_channels": 8}


def test_loss_weights_are_applied_and_logged_raw_and_weighted(monkeypatch: pytest.MonkeyPatch) -> None:
    module = SegTrackModule(network=TINY_NET, loss_weights={"loss_mask": 2.0, "loss_association": 0.0})
    raw = {"loss_objectness": torch.tensor(0.5), "loss_mask": torch.tensor(1.5), "loss_association": torch.tensor(3.0)}
    monkeypatch.setattr(module, "_window_losses", lambda batch: raw)
    logged: dict[str, float] = {}
    monkeypatch.setattr(module, "log", lambda name, value, **kw: logged.__setitem__(name, float(value)))
    total = module.training_step([None], 0)
    assert float(total) == pytest.approx(0.5 + 3.0 + 0.0)
    assert logged["train/loss_mask"] == 1.5 and logged["train/weighted/loss_mask"] == 3.0
    assert logged["train/weighted/loss_association"] == 0.0 and logged["train/loss"] == pytest.approx(3.5)


def test_nan_in_training_step_raises_before_backward(monkeypatch: pytest.MonkeyPatch) -> None:
    from segtrack.training.callbacks import NonFiniteLossError

    module = SegTrackModule(network=TINY_NET)
    monkeypatch.setattr(module, "_window_losses", lambda batch: {"loss_box_reg": torch.tensor(float("inf"))})
    with pytest.raises(NonFiniteLossError, match=r"non-finite loss 'loss_box_reg' \(inf\) at step 0"):
        module.training_step([None], 0)


def test_bad_module_arguments_name_the_argument() -> None:
    with pytest.raises(ValueError, match=r"loss_weights: unknown loss 'loss_maks'"):
        SegTrackModule(network=TINY_NET, loss_weights={"loss_maks": 1.0})
    with pytest.raises(ValueError, match=r"loss_weights.loss_mask: expected a finite weight >= 0"):
        SegTrackModule(network=TINY_NET, loss_weights={"loss_mask": float("nan")})
    with pytest.raises(ValueError, match=r"optimizer: expected one of"):
        SegTrackModule(network=TINY_NET, optimizer="rmsprop")
    with pytest.raises(ValueError, match=r"model.init_args.network: unknown keys \['backbone_dept'\]"):
        SegTrackModule(network={"backbone_dept": 18})
    with pytest.raises(FileNotFoundError, match=r"tracker_config: .*nope.yaml not found"):
        SegTrackModule(network=TINY_NET, tracker_config="nope.yaml")
    with pytest.raises(FileNotFoundError, match=r"pretrained_backbone: .*missing.pth not found"):
        SegTrackModule(network=TINY_NET, pretrained_backbone="missing.pth")


def test_tracker_overrides_merge_per_class() -> None:
    module = SegTrackModule(network=TINY_NET, tracker_overrides={"classes": {"pedestrian": {"keep_alive": 9}}})
    ped, car = module.tracker_cfg.class_config(2), module.tracker_cfg.class_config(1)
    assert (ped.keep_alive, ped.score_threshold) == (9, 0.94)  # the rest keeps Track R-CNN's values
    assert (car.keep_alive, car.score_threshold) == (4, 0.85)
    assert module.hparams["tracker"]["classes"]["pedestrian"]["keep_alive"] == 9
    assert module.hparams["model_config"]["base_width"] == 8
    with pytest.raises(ValueError, match=r"^model.init_args.tracker_overrides: classes.car.keep_alive: must be >= 0"):
        SegTrackModule(network=TINY_NET, tracker_overrides={"classes": {"car": {"keep_alive": -1}}})


def test_lr_schedules() -> None:
    step = lr_factor_fn("step", 0, [10, 20], 0.1, 0.0, 100)
    assert [step(s) for s in (0, 9, 10, 19, 20)] == pytest.approx([1, 1, 0.1, 0.1, 0.01])
    cosine = lr_factor_fn("cosine", 0, [], 0.1, 0.01, 101)
    assert cosine(0) == pytest.approx(1.0) and cosine(50) == pytest.approx(0.505) and cosine(100) == pytest.approx(0.01)
    warm = lr_factor_fn("constant", 10, [], 0.1, 0.0, 100)
    assert [warm(0), warm(5), warm(10), warm(50)] == pytest.approx([0.1, 0.55, 1.0, 1.0])


def test_collector_keeps_the_first_prediction_of_a_frame() -> None:
    c = DetectionCollector(keep_images=1)
    c.add("a", 3, "first", np.zeros((2, 2, 3), np.uint8))
    c.add("a", 3, "second", np.ones((2, 2, 3), np.uint8))
    c.add("a", 4, "other", np.ones((2, 2, 3), np.uint8))
    other = DetectionCollector(keep_images=1)
    other.add("b", 0, "b0")
    other.add("a", 3, "ignored")
    c.merge(other)
    assert c.frames == {"a": {3: "first", 4: "other"}, "b": {0: "b0"}}
    assert list(c.images) == [("a", 3)] and len(c) == 3


def test_frame_detections_scales_masks_and_boxes() -> None:
    masks = torch.zeros((1, 1, 4, 6))
    masks[0, 0, :2, :3] = 1.0
    det = {"boxes": torch.tensor([[0, 0, 3, 2]], dtype=torch.float32), "masks": masks, "labels": torch.tensor([1]),
           "scores": torch.tensor([0.9]), "embeddings": torch.zeros(1, 8)}
    out = frame_detections(det, (8, 12), (4, 6), 0.5, 8)
    assert out.masks.shape == (1, 8, 12)
    assert np.array_equal(out.boxes, np.array([[0, 0, 6, 4]], np.float32))
    assert out.masks[0].sum() == 4 * 6  # the top-left quarter, at twice the size
    same = frame_detections(det, (4, 6), (4, 6), 0.5, 8)  # at the input size: nothing is resized
    assert np.array_equal(same.boxes, det["boxes"].numpy()) and np.array_equal(same.masks, masks[:, 0].numpy() > 0.5)


def test_flatten_metrics_names() -> None:
    report = {"car": {"sMOTSA": 80.0, "MOTSA": 85.0, "MOTSP": 90.0, "IDS": 2, "HOTA": 70.0},
              "pedestrian": {"sMOTSA": 60.0, "IDS": 1}, "sequences": {}}
    flat = flatten_metrics(report)
    assert flat["val/sMOTSA_car"] == 80.0 and flat["val/IDS_pedestrian"] == 1.0
    assert flat["val/sMOTSA_mean"] == 70.0 and "val/HOTA_pedestrian" not in flat


def test_datamodule_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"data.init_args.window: expected an integer >= 1"):
        MotsDataModule(root=str(tmp_path), window=0)
    dm = MotsDataModule(root=str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match=r"dataset root .*missing does not exist \(set data.init_args.generate"):
        dm.setup("fit")
    with pytest.raises(ValueError, match=r"generate_replay: missing \['seqmap'\]"):
        MotsDataModule(root=str(tmp_path), generate_replay={"annotations_dir": "x"})


def test_compact_detections_round_trip_and_score_filter() -> None:
    from segtrack.tracking import FrameDetections
    from segtrack.pipeline import CompactDetections

    rng = np.random.default_rng(0)
    masks = rng.random((3, 5, 7)) > 0.5
    dets = FrameDetections(
        boxes=rng.random((3, 4)).astype(np.float32) * 4, labels=np.array([1, 2, 1]),
        scores=np.array([0.9, 0.2, 0.6], np.float32), masks=masks, embeddings=rng.random((3, 8)).astype(np.float32),
    )
    back = CompactDetections.from_frame(dets, min_score=0.5).expand()
    assert back.labels.tolist() == [1, 1]
    assert np.array_equal(back.masks, masks[[0, 2]]) and np.array_equal(back.embeddings, dets.embeddings[[0, 2]])
    empty = CompactDetections.from_frame(dets, min_score=0.95).expand()
    assert empty.masks.shape == (0, 5, 7)


def test_mask_panels_are_logged_as_images_with_the_track_colour() -> None:
    from types import SimpleNamespace

    from segtrack.inference.writers import track_color
    from segtrack.tracking import TrackedObject
    from segtrack.training.callbacks import MaskPanelLogger

    logged: list[tuple[str, np.ndarray, int]] = []
    experiment = SimpleNamespace(add_image=lambda tag, img, global_step, dataformats: logged.append((tag, img, global_step)))
    trainer = SimpleNamespace(sanity_checking=False, is_global_zero=True, global_step=7,
                              loggers=[SimpleNamespace(experiment=experiment)])
    mask = np.zeros((20, 30), bool)
    mask[5:15, 5:20] = True
    obj = TrackedObject(track_id=3, class_id=1, score=0.9, mask=mask, box=np.array([5, 5, 20, 15], np.float32))
    module = SimpleNamespace(val_panels=[("0001_000004", np.zeros((20, 30, 3), np.uint8), [obj])])
    MaskPanelLogger().on_validation_end(trainer, module)
    assert [(tag, step) for tag, _, step in logged] == [("val/panel_0001_000004", 7)]
    image = logged[0][1]
    assert image.shape == (20, 30, 3)
    inside = image[10, 12].astype(int)  # inside the mask: blended towards the track's colour
    assert np.argmax(inside) == int(np.argmax(track_color(3))) and inside.max() > 50
    assert image[19, 29].tolist() == [0, 0, 0]  # far outside the mask and its label: untouched


def test_train_py_missing_pretrained_file_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Regression: jsonargparse wraps the model's FileNotFoundError in "Does not validate against
    # any of the Union subtypes", so train.py printed a 70-line traceback and exited 1.
    import importlib.util

    from segtrack.synth import generate_procedural

    repo = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("segtrack_train_entry", repo / "train.py")
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    root = generate_procedural(tmp_path / "proc", sequences=2, frames=2, height=64, width=96)
    missing = tmp_path / "resnet.pth"
    code = train.main([
        "fit", "--config", str(repo / "configs" / "demo.yaml"),
        "--data.init_args.root", str(root), "--data.init_args.generate_procedural", "null",
        "--model.init_args.pretrained_backbone", str(missing),
        "--trainer.logger", "false", "--checkpoint_root", str(tmp_path / "ckpt"),
    ])
    assert code == 2
    err = capsys.readouterr().err
    assert f"train.py: error: model.init_args.pretrained_backbone: {missing} not found" in err
    assert "Traceback" not in err
    assert not (tmp_path / "ckpt").exists() or not any((tmp_path / "ckpt").rglob("*.ckpt"))


def test_channels_last_training_computes_the_same_losses_and_gradients() -> None:
    from test_model_train import window_targets

    net = {"backbone_depth": 18, "base_width": 8, "norm": "group", "layout": "fpn", "temporal": "bilstm",
           "fpn_channels": 16, "mask_head_channels": 8, "mask_image_detail": True}
    plain = SegTrackModule(network=net)
    fast = SegTrackModule(network=net, channels_last=True)
    fast.load_state_dict(plain.state_dict())
    fast.setup("fit")
    weights = [p for p in fast.net.parameters() if p.dim() == 4 and p.shape[1] > 1 and p.shape[2] > 1]
    assert weights and all(p.is_contiguous(memory_format=torch.channels_last) for p in weights)
    assert not fast.net.backbone.resnet_parts()["conv1"].weight.is_contiguous()
    torch.manual_seed(0)
    images = torch.rand(2, 3, 64, 96)
    results = []
    for module in (plain, fast):
        module.train()
        torch.manual_seed(1)  # the RPN / RoI samplers draw the same samples
        losses = module._window_losses([(images, window_targets(), {})])
        sum(losses.values()).backward()
        results.append((losses, {n: p.grad.clone() for n, p in module.net.named_parameters() if p.grad is not None}))
    (losses_a, grads_a), (losses_b, grads_b) = results
    for name in losses_a:
        assert losses_b[name].item() == pytest.approx(losses_a[name].item(), rel=1e-4, abs=1e-5), name
    assert grads_a.keys() == grads_b.keys()
    for name, grad in grads_a.items():  # float rounding differs between the layouts' kernels
        assert (grads_b[name] - grad).norm() <= 1e-3 * grad.norm() + 1e-6, name


def test_cpu_training_uses_fused_adam_and_resume_gives_moments_their_parameters_layout() -> None:
    import copy
    from types import SimpleNamespace

    module = SegTrackModule(network=TINY_NET, optimizer="adam", lr=0.1)
    module._trainer = SimpleNamespace(estimated_stepping_batches=10, precision="32-true", max_time=None)
    opt = module.configure_optimizers()["optimizer"]
    assert opt.defaults["fused"] is True
    module._trainer.precision = "16-mixed"  # fp16 AMP: fused optimisers unscale themselves, no clipping
    assert not module.configure_optimizers()["optimizer"].defaults["fused"]
    # a moment saved contiguous, restored for a channels-last parameter (or the other way round):
    # the fused kernel would pair elements by memory order, so on_train_start re-lays it out
    param = torch.nn.Parameter(torch.randn(4, 3, 2, 5).contiguous(memory_format=torch.channels_last))
    twin = torch.nn.Parameter(param.detach().contiguous())
    adam, reference = torch.optim.Adam([param], lr=0.1, fused=True), torch.optim.Adam([twin], lr=0.1, fused=True)
    grad = torch.randn(4, 3, 2, 5)
    for p, o in ((param, adam), (twin, reference)):
        p.grad = torch.empty_like(p).copy_(grad)  # autograd gives a gradient its parameter's layout
        o.step()
    adam.load_state_dict(copy.deepcopy(reference.state_dict()))  # as from a file: no shared tensors
    assert adam.state[param]["exp_avg"].stride() != param.stride()
    module._trainer = SimpleNamespace(optimizers=[adam])
    module.on_train_start()
    assert adam.state[param]["exp_avg"].stride() == param.stride()
    for p, o in ((param, adam), (twin, reference)):
        p.grad = torch.empty_like(p).copy_(grad)  # autograd gives a gradient its parameter's layout
        o.step()
    assert torch.allclose(param, twin, atol=1e-6)
