"""Pretrained starts: torchvision ImageNet ResNet and COCO Mask R-CNN files, torchvision's local
cache (never a download), one-line errors, checkpoints that never read the file again, and a
Table-3 config training one step from an ImageNet-layout file."""

from __future__ import annotations

import urllib.request
import warnings
from pathlib import Path

import pytest
import torch
import torchvision
from torchvision.models.detection import maskrcnn_resnet50_fpn

from segtrack.data import CAR, PEDESTRIAN
from segtrack.models import TINY, ModelConfig, ResNet, build_model
from segtrack.models.pretrained import COCO_ROWS, PretrainedWeightsError, load_pretrained
from segtrack.synth import generate_procedural
from segtrack.training.checkpoint import MODEL_CONFIG_KEY, load_network, read_checkpoint
from segtrack.training.cli import SegTrackCLI
from segtrack.training.module import SegTrackModule

REPO = Path(__file__).resolve().parents[1]


def randomised(state: dict[str, torch.Tensor], seed: int) -> dict[str, torch.Tensor]:
    """Every float tensor perturbed at its own scale (constants such as norm weights of 1 and
    biases of 0 included), so equal-after-loading means copied from this file."""
    gen = torch.Generator().manual_seed(seed)
    out = {}
    for key, value in state.items():
        if value.is_floating_point():
            value = value * (1 + 0.1 * torch.randn(value.shape, generator=gen)) + 0.01 * torch.randn(value.shape, generator=gen)
            if key.endswith("running_var"):
                value = value.abs() + 0.01
        out[key] = value
    return out


def resnet_keys(net: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The network's ResNet tensors under torchvision names (C4: conv5 from the box head)."""
    parts = dict(net.backbone.resnet_parts())
    if "layer4" not in parts:
        parts["layer4"] = net.roi_heads.box_head.res5.layer4
    return {f"{p}.{k}": v for p, m in parts.items() for k, v in m.state_dict().items()}


def assert_resnet_equals_file(net: torch.nn.Module, state: dict[str, torch.Tensor]) -> int:
    own = resnet_keys(net)
    checked = 0
    for key, value in state.items():
        if key.startswith("fc.") or key.endswith("num_batches_tracked"):
            continue
        assert torch.equal(own[key], value), key
        checked += 1
    return checked


# --------------------------------------------------------------------------- ImageNet ResNet files


@pytest.mark.parametrize("layout", ["c4", "fpn"])
def test_imagenet_resnet_file_fills_the_resnet_in_both_layouts(tmp_path: Path, layout: str) -> None:
    state = randomised(torchvision.models.resnet18().state_dict(), seed=1)
    path = tmp_path / "resnet18.pth"
    torch.save({"state_dict": {f"module.{k}": v for k, v in state.items()}}, path)  # DDP-style wrapper
    net = build_model(TINY.replace(base_width=64, norm="frozen_bn", layout=layout))
    before = {k: v.clone() for k, v in net.state_dict().items() if not k.startswith(("backbone.", "roi_heads.box_head."))}
    loaded = load_pretrained(net, path)
    # 20 convs + 20 norms x 4 tensors; fc and num_batches_tracked (FrozenBatchNorm2d has none) stay out
    assert loaded.kind == "resnet" and loaded.total == 100 and loaded.loaded == {"backbone": 100}
    assert loaded.skipped == ["fc.* (ImageNet classifier)"]
    assert assert_resnet_equals_file(net, state) == 100
    # nothing outside the ResNet changed (temporal module, RPN, heads)
    for key, value in before.items():
        assert torch.equal(net.state_dict()[key], value), key


def test_group_norm_network_takes_the_convs_and_affine_norms(tmp_path: Path) -> None:
    state = randomised(torchvision.models.resnet18().state_dict(), seed=2)
    torch.save(state, tmp_path / "r18.pth")
    net = build_model(TINY.replace(base_width=64))  # GroupNorm: no running statistics
    assert load_pretrained(net, tmp_path / "r18.pth").total == 20 + 20 * 2
    assert torch.equal(net.backbone.body["layer2"][1].bn2.weight, state["layer2.1.bn2.weight"])


# --------------------------------------------------------------------------- COCO Mask R-CNN files


@pytest.fixture(scope="module")
def mask_rcnn_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, torch.Tensor]]:
    torch.manual_seed(0)
    model = maskrcnn_resnet50_fpn(weights=None, weights_backbone=None)  # random: nothing downloaded
    state = randomised(model.state_dict(), seed=3)
    path = tmp_path_factory.mktemp("maskrcnn") / "maskrcnn_resnet50_fpn.pth"
    torch.save(state, path)
    return path, state


FPN_MAPPING = {  # torchvision Mask R-CNN prefix -> ours (fpn layout)
    "backbone.fpn.": "backbone.fpn.",
    "rpn.head.": "rpn.head.",
    "roi_heads.box_head.": "roi_heads.box_head.mlp.",
    "roi_heads.mask_head.": "roi_heads.mask_head.convs.",
    "roi_heads.mask_predictor.conv5_mask.": "roi_heads.mask_head.up.",
}


def test_mask_rcnn_state_dict_maps_into_the_fpn_layout(mask_rcnn_file: tuple[Path, dict[str, torch.Tensor]]) -> None:
    path, state = mask_rcnn_file
    assert len(state) == 360
    net = build_model(ModelConfig(backbone_depth=50, layout="fpn", temporal="none"))
    loaded = load_pretrained(net, path)
    # Every tensor of the file lands, except the 53 num_batches_tracked counters (torchvision's
    # untrained model has BatchNorm2d; FrozenBatchNorm2d keeps none), and the 8 class-specific
    # predictor tensors become 6 of ours (3 classes, one class-agnostic box regressor).
    assert loaded.kind == "mask_rcnn" and loaded.skipped == []
    assert loaded.loaded == {
        "backbone": 265, "backbone.fpn": 16, "rpn.head": 6, "roi_heads.box_head.mlp": 4,
        "roi_heads.mask_head.convs": 8, "roi_heads.mask_head.up": 2, "predictors": 6,
    }
    assert loaded.total == 307
    body = {k[len("backbone.body."):]: v for k, v in state.items() if k.startswith("backbone.body.")}
    assert assert_resnet_equals_file(net, body) == 265
    own = net.state_dict()
    mapped = 0
    for key, value in state.items():
        for src, dst in FPN_MAPPING.items():
            if key.startswith(src):
                assert torch.equal(own[dst + key[len(src):]], value), key
                mapped += 1
    assert mapped == 36
    # class rows: background, car, pedestrian <- COCO 0, 3 (car), 1 (person)
    assert (COCO_ROWS[CAR], COCO_ROWS[PEDESTRIAN]) == (3, 1)
    rows = [0, 3, 1]
    for param in ("weight", "bias"):
        assert torch.equal(own[f"roi_heads.box_predictor.cls_score.{param}"], state[f"roi_heads.box_predictor.cls_score.{param}"][rows])
        assert torch.equal(own[f"roi_heads.mask_predictor.{param}"], state[f"roi_heads.mask_predictor.mask_fcn_logits.{param}"][rows])
        coco = state[f"roi_heads.box_predictor.bbox_pred.{param}"]
        torch.testing.assert_close(own[f"roi_heads.box_predictor.bbox_pred.{param}"], (coco[12:16] + coco[4:8]) / 2)


def test_mask_rcnn_released_key_names_load_the_same(mask_rcnn_file: tuple[Path, dict[str, torch.Tensor]], tmp_path: Path) -> None:
    path, state = mask_rcnn_file
    legacy = {}
    for key, value in state.items():  # the names in torchvision's released COCO file
        key = key.replace("rpn.head.conv.0.0.", "rpn.head.conv.")
        for block in ("inner_blocks", "layer_blocks"):
            for i in range(4):
                key = key.replace(f"backbone.fpn.{block}.{i}.0.", f"backbone.fpn.{block}.{i}.")
        for i in range(4):
            key = key.replace(f"roi_heads.mask_head.{i}.0.", f"roi_heads.mask_head.mask_fcn{i + 1}.")
        legacy[key] = value
    assert "rpn.head.conv.weight" in legacy and "roi_heads.mask_head.mask_fcn4.bias" in legacy
    torch.save({"model": legacy}, tmp_path / "released.pth")
    a = build_model(ModelConfig(backbone_depth=50, layout="fpn", temporal="none"))
    b = build_model(ModelConfig(backbone_depth=50, layout="fpn", temporal="none"))
    assert load_pretrained(a, path).total == load_pretrained(b, tmp_path / "released.pth").total == 307
    sa, sb = a.state_dict(), b.state_dict()
    for key in ("rpn.head.conv.0.0.weight", "backbone.fpn.layer_blocks.3.0.bias", "roi_heads.mask_head.convs.3.0.weight"):
        assert torch.equal(sa[key], sb[key]), key


def test_mask_rcnn_into_c4_fills_the_resnet_and_names_what_it_left(mask_rcnn_file: tuple[Path, dict[str, torch.Tensor]]) -> None:
    path, state = mask_rcnn_file
    net = build_model(ModelConfig(backbone_depth=50, temporal="none"))  # Table 3's C4 layout
    rpn_before = net.rpn.head.conv[0][0].weight.clone()
    loaded = load_pretrained(net, path)
    assert loaded.loaded == {"backbone": 265}
    assert len(loaded.skipped) == 1 and "rpn.head" in loaded.skipped[0] and "c4 layout has no FPN" in loaded.skipped[0]
    assert torch.equal(net.roi_heads.box_head.res5.layer4[2].conv3.weight, state["backbone.body.layer4.2.conv3.weight"])
    assert torch.equal(net.rpn.head.conv[0][0].weight, rpn_before)


def test_the_documented_coco_variant_of_cfg9_loads_the_whole_detector(
    mask_rcnn_file: tuple[Path, dict[str, torch.Tensor]], tmp_path: Path
) -> None:
    path, _ = mask_rcnn_file
    config = REPO / "configs" / "kitti_mots" / "table3_cfg9.yaml"
    text = config.read_text()
    # cfg9 ships the FPN layout, into which the whole COCO detector loads
    variant = ["--model.init_args.pretrained_backbone", str(path),
               "--model.init_args.lr", "5.0e-7", "--model.init_args.warmup_steps", "0",
               "--model.init_args.lr_schedule", "constant"]
    documented = " ".join(variant).replace(str(path), "/your/maskrcnn_coco.pth")
    assert documented in " ".join(line.lstrip("# ").rstrip(" \\") for line in text.splitlines()), documented
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cli = SegTrackCLI(args=["--config", str(config), *variant, "--trainer.logger", "false",
                                "--checkpoint_root", str(tmp_path / "ckpt")], run=False)
    assert cli.model.hparams.lr == 5e-7 and cli.model.model_config.layout == "fpn"
    own = cli.model.net.state_dict()
    assert torch.equal(own["rpn.head.cls_logits.weight"], mask_rcnn_file[1]["rpn.head.cls_logits.weight"])
    assert torch.equal(own["roi_heads.mask_head.convs.2.0.weight"], mask_rcnn_file[1]["roi_heads.mask_head.2.0.weight"])


def test_mask_rcnn_heads_of_another_width_name_file_and_key(mask_rcnn_file: tuple[Path, dict[str, torch.Tensor]]) -> None:
    path, _ = mask_rcnn_file
    net = build_model(ModelConfig(backbone_depth=50, layout="fpn", fpn_channels=128, temporal="none"))
    with pytest.raises(PretrainedWeightsError) as info:
        load_pretrained(net, path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and "'backbone.fpn.inner_blocks.0.0.weight'" in message
    assert "[256, 256, 1, 1]" in message and "[128, 256, 1, 1]" in message


# --------------------------------------------------------------------------- errors


def test_errors_are_one_line_naming_the_file_and_the_key(tmp_path: Path) -> None:
    net = build_model(TINY)  # base_width 16
    with pytest.raises(FileNotFoundError) as info:
        load_pretrained(net, tmp_path / "missing.pth")
    assert f"{tmp_path / 'missing.pth'} not found (segtrack never downloads" in str(info.value)

    torch.save({"a.weight": torch.zeros(1)}, tmp_path / "foreign.pth")
    with pytest.raises(PretrainedWeightsError, match=r"foreign.pth: neither a torchvision ResNet .* first keys: a.weight"):
        load_pretrained(net, tmp_path / "foreign.pth")

    torch.save({"conv1.weight": "not a tensor"}, tmp_path / "strings.pth")
    with pytest.raises(PretrainedWeightsError, match=r"strings.pth: 'conv1.weight' is a str, not a tensor"):
        load_pretrained(net, tmp_path / "strings.pth")

    (tmp_path / "garbage.pth").write_bytes(b"not a torch file")
    with pytest.raises(PretrainedWeightsError, match=r"garbage.pth: not a state dict \(torch.load"):
        load_pretrained(net, tmp_path / "garbage.pth")

    torch.save(torchvision.models.resnet18().state_dict(), tmp_path / "wide.pth")  # width 64 into 16
    with pytest.raises(PretrainedWeightsError) as info:
        load_pretrained(net, tmp_path / "wide.pth")
    message = str(info.value)
    assert "\n" not in message and "wide.pth" in message and "'conv1.weight' has shape [64, 3, 7, 7]" in message

    torch.save(torchvision.models.resnet34().state_dict(), tmp_path / "deeper.pth")  # 34 into 18
    with pytest.raises(PretrainedWeightsError, match=r"deeper.pth: 'layer1.2.conv1.weight' has no place in the network's ResNet"):
        load_pretrained(build_model(TINY.replace(base_width=64)), tmp_path / "deeper.pth")
    torch.save(torchvision.models.resnet18().state_dict(), tmp_path / "shallower.pth")  # 18 into 34
    with pytest.raises(PretrainedWeightsError, match=r"shallower.pth: missing 'layer1.2.conv1.weight'"):
        load_pretrained(build_model(TINY.replace(backbone_depth=34, base_width=64)), tmp_path / "shallower.pth")


def test_module_errors_name_the_argument(tmp_path: Path) -> None:
    torch.save({"a.weight": torch.zeros(1)}, tmp_path / "foreign.pth")
    with pytest.raises(PretrainedWeightsError, match=r"^model.init_args.pretrained_backbone: .*foreign.pth: neither"):
        SegTrackModule(network={"base_width": 8, "backbone_depth": 18}, pretrained_backbone=str(tmp_path / "foreign.pth"))
    with pytest.raises(ValueError, match=r"network.backbone_weights: no longer a network field; pass the file as "
                                         r"model.init_args.pretrained_backbone"):
        SegTrackModule(network={"backbone_weights": "x.pth"})


def test_train_py_prints_one_line_for_a_file_that_does_not_fit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("segtrack_train_entry", REPO / "train.py")
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    wide = tmp_path / "resnet18.pth"
    torch.save(torchvision.models.resnet18().state_dict(), wide)  # width 64; the demo's ResNet is narrower
    root = generate_procedural(tmp_path / "proc", sequences=2, frames=2, height=64, width=96)
    code = train.main([
        "fit", "--config", str(REPO / "configs" / "demo.yaml"),
        "--data.init_args.root", str(root), "--data.init_args.generate_procedural", "null",
        "--model.init_args.pretrained_backbone", str(wide),
        "--trainer.logger", "false", "--checkpoint_root", str(tmp_path / "ckpt"),
    ])
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("train.py")]
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"train.py: error: model.init_args.pretrained_backbone: backbone weights {wide}: 'conv1.weight' has shape [64, 3, 7, 7]")


# --------------------------------------------------------------------------- torchvision enum, local cache only


@pytest.fixture
def no_downloads(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """TORCH_HOME at an empty folder, and every download path of torch/torchvision made to fail."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"a download was attempted: {args[:1]}")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", refuse)
    monkeypatch.setattr(torch.hub, "download_url_to_file", refuse)
    monkeypatch.setattr(urllib.request, "urlopen", refuse)
    home = tmp_path / "torch_home"
    home.mkdir()
    monkeypatch.setenv("TORCH_HOME", str(home))
    return home


def test_torchvision_enum_offline_is_one_clear_line(no_downloads: Path) -> None:
    net = build_model(TINY.replace(base_width=64))
    with pytest.raises(FileNotFoundError) as info:
        load_pretrained(net, "torchvision:ResNet18_Weights.IMAGENET1K_V1")
    message = str(info.value)
    cache = no_downloads / "hub" / "checkpoints"
    assert "\n" not in message
    assert message.startswith(f"torchvision:ResNet18_Weights.IMAGENET1K_V1: resnet18-f37072fd.pth is not in "
                              f"torchvision's local cache ({cache}) and segtrack never downloads")
    assert "pass a local file instead (--model.init_args.pretrained_backbone /path/to/resnet18-f37072fd.pth" in message
    assert not cache.exists() or not any(cache.iterdir())
    with pytest.raises(FileNotFoundError, match=r"^model.init_args.pretrained_backbone: torchvision:ResNet18_Weights"):
        SegTrackModule(network={"backbone_depth": 18, "norm": "frozen_bn"},
                       pretrained_backbone="torchvision:ResNet18_Weights.IMAGENET1K_V1")
    with pytest.raises(PretrainedWeightsError, match=r"torchvision:ResNet18_Weights.NOPE: not a torchvision weights enum"):
        load_pretrained(net, "torchvision:ResNet18_Weights.NOPE")


def test_torchvision_enum_reads_the_local_cache(no_downloads: Path) -> None:
    state = randomised(torchvision.models.resnet18().state_dict(), seed=4)
    cache = no_downloads / "hub" / "checkpoints"
    cache.mkdir(parents=True)
    torch.save(state, cache / "resnet18-f37072fd.pth")  # where torchvision keeps IMAGENET1K_V1
    net = build_model(TINY.replace(base_width=64, norm="frozen_bn"))
    loaded = load_pretrained(net, "torchvision:ResNet18_Weights.IMAGENET1K_V1")
    assert loaded.path == str(cache / "resnet18-f37072fd.pth") and loaded.total == 100
    assert assert_resnet_equals_file(net, state) == 100


# --------------------------------------------------------------------------- checkpoints never read the file


def test_checkpoint_rebuilds_without_the_pretrained_file(tmp_path: Path) -> None:
    # A ResNet-18 at width 8 under torchvision names (the demo's network width), randomised.
    file_state = randomised(ResNet(18, base_width=8, norm="group").state_dict(), seed=5)
    pretrained = tmp_path / "resnet18_w8.pth"
    torch.save(file_state, pretrained)
    root = generate_procedural(tmp_path / "proc", sequences=2, frames=4, height=64, width=96)
    args = [
        "fit", "--config", str(REPO / "configs" / "demo.yaml"),
        "--data.init_args.root", str(root), "--data.init_args.window", "2", "--data.init_args.num_workers", "0",
        "--data.init_args.generate_procedural", "null",
        "--model.init_args.network.base_width", "8", "--model.init_args.network.temporal_hidden", "8",
        "--model.init_args.network.mask_head_channels", "8",
        "--model.init_args.tracker_config", str(REPO / "configs" / "tracker" / "default.yaml"),
        "--model.init_args.pretrained_backbone", str(pretrained),
        "--trainer.max_epochs", "1", "--trainer.limit_train_batches", "1", "--trainer.limit_val_batches", "1",
        "--trainer.max_time", "null", "--trainer.logger", "false",
        "--checkpoint_root", str(tmp_path / "ckpt"), "--run_name", "pre",
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cli = SegTrackCLI(args=args)
    trained = {k: v.detach().clone() for k, v in cli.model.net.state_dict().items()}
    # the run started from the file: one Adam step moves each weight by about lr (3e-3) at most
    conv = trained["backbone.body.layer3.1.conv2.weight"]
    assert (conv - file_state["layer3.1.conv2.weight"]).abs().max() < 0.02
    pretrained.unlink()
    ckpt_path = tmp_path / "ckpt" / "pre" / "last.ckpt"
    ckpt = read_checkpoint(ckpt_path)
    assert "backbone_weights" not in ckpt["hyper_parameters"][MODEL_CONFIG_KEY]
    assert ckpt["hyper_parameters"]["pretrained_backbone"] == str(pretrained)  # provenance only
    net, cfg, _meta = load_network(ckpt_path)
    rebuilt = net.state_dict()
    assert rebuilt.keys() == trained.keys()
    for key, value in trained.items():
        assert torch.equal(rebuilt[key], value), key
    # Resuming on a machine without the file: the same command line plus --ckpt_path trains on.
    resume = [a if a != "1" or args[i - 1] != "--trainer.max_epochs" else "3" for i, a in enumerate(args)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        resumed = SegTrackCLI(args=[*resume, "--ckpt_path", str(ckpt_path)])
    assert resumed.trainer.global_step > cli.trainer.global_step > 0


def test_old_checkpoint_configs_naming_a_file_still_rebuild(tmp_path: Path) -> None:
    stored = {**TINY.to_dict(), "backbone_weights": str(tmp_path / "gone.pth")}  # written before the field went
    cfg = ModelConfig.from_dict(stored)
    assert cfg == TINY
    build_model(cfg)  # reads no file


# --------------------------------------------------------------------------- a Table-3 config from an ImageNet file


def test_table3_config_trains_one_step_from_a_resnet50_file(tmp_path: Path) -> None:
    state = randomised(torchvision.models.resnet50().state_dict(), seed=6)
    path = tmp_path / "resnet50.pth"
    torch.save(state, path)
    root = generate_procedural(tmp_path / "proc", sequences=2, frames=4, height=64, width=96)
    args = [
        "--config", str(REPO / "configs" / "kitti_mots" / "table3_cfg9.yaml"),
        "--data.init_args.root", str(root), "--data.init_args.window", "2", "--data.init_args.num_workers", "0",
        "--data.init_args.generate_procedural", "null",
        # the full-width ResNet-50 the file needs; smaller heads, images and RoI counts
        "--model.init_args.network.temporal_hidden", "8", "--model.init_args.network.mask_head_channels", "8",
        "--model.init_args.network.box_batch_size_per_image", "8",
        "--model.init_args.network.rpn_pre_nms_top_n_train", "50", "--model.init_args.network.rpn_post_nms_top_n_train", "10",
        "--model.init_args.network.rpn_pre_nms_top_n_test", "20", "--model.init_args.network.rpn_post_nms_top_n_test", "5",
        "--model.init_args.network.detections_per_img", "5",
        "--model.init_args.network.anchor_sizes", "[8, 16, 32, 64, 128]",
        "--model.init_args.tracker_config", str(REPO / "configs" / "tracker" / "default.yaml"),
        "--model.init_args.pretrained_backbone", str(path),
        "--trainer.accelerator", "cpu", "--trainer.devices", "1", "--trainer.fast_dev_run", "1",
        "--checkpoint_root", str(tmp_path / "ckpt"), "--log_root", str(tmp_path / "logs"),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cli = SegTrackCLI(args=args, run=False)
    net = cli.model.net
    assert cli.model.model_config.pono_stages == [1, 2, 3, 4] and cli.model.model_config.backbone_depth == 50
    assert assert_resnet_equals_file(net, state) == 265  # 53 convs + 53 frozen norms x 4 (before the step)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    assert cli.trainer.global_step == 1
    metrics = cli.trainer.callback_metrics
    assert bool(metrics["train/loss"].isfinite())
    # the step moved the trained weights; frozen norms stay the file's
    layer3 = net.backbone.resnet_parts()["layer3"]
    assert not torch.equal(layer3[0].conv1.weight, state["layer3.0.conv1.weight"])
    assert torch.equal(layer3[0].bn1.running_var, state["layer3.0.bn1.running_var"])
