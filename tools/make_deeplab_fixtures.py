#!/usr/bin/env python3
"""References for vidm's DeepLabV3 segmenter, made by torchvision itself (tests/integration/deeplab.rs reads them).

    pip install torch torchvision safetensors        # PyPI's torch is the CUDA build; it runs on CPU
    python tools/make_deeplab_fixtures.py             # writes tests/fixtures/deeplab/ (committed)
    python tools/make_deeplab_fixtures.py --full DIR [--size 520]
        # the three full-size architectures into DIR (not committed), then
        # VIDM_DEEPLAB_FULL=DIR cargo test --release --test integration -- deeplab:: --ignored
    python tools/make_deeplab_fixtures.py --time DIR [--size 520] [--runs 3]
        # torchvision's time per frame on the CPU for each architecture in DIR, beside which
        # `vidm segment --weights DIR/ARCH.pth --frames F --size 520` reports its own

Weights are random, but every activation is kept in a useful range: each BatchNorm's running
statistics are set to the batch statistics of its own input on a calibration batch (one eval-mode
pass with pre-hooks, in network order, so every layer sees already-calibrated inputs), its affine
parameters are drawn around (1, 0), and the last conv's bias is shifted by minus each class's mean
logit so the argmax is a real mix of classes.

The committed models are reduced in width and depth but built from torchvision's own classes, so
their state dicts have exactly the real key layout and only shapes differ:
  resnet50-reduced   torchvision Bottleneck stages from ResNet._make_layer (replace_stride_with_
                     dilation=[False, True, True]), widths 8/16/24/32 (x4), blocks 2/1/3/2, 21 classes
                     (VOC), aux classifier kept (the loader must ignore it)
  resnet101-reduced  widths 8/8/16/16, blocks 1/2/4/2 (layer3 longer than the others), 2 classes
  mobilenet-reduced  MobileNetV3-Large, dilated, width_mult 0.25 (block 1 then has stride 2 with
                     equal in/out channels: no residual, a trap for a shape-only reading), 5 classes
The head is torchvision's ASPP (rates 12/24/36, not in the state dict) with 16 or 24 channels instead
of 256. Each model runs torchvision's SemanticSegmentation preset (the weights' own transforms) on
frame.png (an odd 61x83 synthetic frame, uint8 as torchvision.io reads it) at a small --size, and
its `input` (normalised, [1,3,H,W]) and `logits` (after the model's own upsample, [1,K,H,W]) go to
<name>.safetensors. preprocess.safetensors holds the preset's output for several frames and sizes
(down- and up-scaling, landscape and portrait, a shorter side already at the size). Variants of one
state dict test the loader: wrapped under 'state_dict' / 'model' with DataParallel's 'module.'
prefix; a whole pickled module, another model's state dict, a mis-shaped tensor and an extra ASPP
branch must be refused.
"""

import argparse
import gzip
import io
import json
import pathlib
import shutil
import time

import numpy as np
import torch
import torchvision
from safetensors.torch import save_file
from torch import nn
from torchvision.io import decode_png, encode_png
from torchvision.models import mobilenetv3, resnet
from torchvision.models.segmentation import deeplabv3 as dl
from torchvision.models.segmentation import DeepLabV3_ResNet50_Weights

OUT = pathlib.Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "deeplab"


def preset(size):
    """The weights' own transforms (SemanticSegmentation) with another resize size."""
    return DeepLabV3_ResNet50_Weights.COCO_WITH_VOC_LABELS_V1.transforms(resize_size=size)


def synthetic_frame(height, width, seed):
    """Gradients, hard edges, a disc and noise, uint8 [3,H,W]."""
    rng = np.random.RandomState(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    disc = ((x - width * 0.6) ** 2 + (y - height * 0.4) ** 2) < (min(width, height) * 0.25) ** 2
    planes = [
        255 * x / (width - 1),
        255 * (0.5 + 0.5 * np.sin(x / 3.0 + y / 5.0)),
        np.where(disc, 240.0, np.where((x // 7 + y // 5) % 2 == 0, 200.0, 30.0)),
    ]
    img = np.stack(planes) + rng.normal(0, 14, (3, height, width))
    return torch.from_numpy(np.clip(img, 0, 255).astype(np.uint8))


def write_png(path, chw):
    path.write_bytes(bytes(encode_png(chw).numpy()))


def read_png(path):
    """As torchvision.io.read_image would: uint8 [3,H,W]."""
    return decode_png(torch.frombuffer(bytearray(path.read_bytes()), dtype=torch.uint8))


class ReducedResNet(resnet.ResNet):
    """torchvision's ResNet with narrower, shorter stages. ResNet.__init__ hard-codes the widths
    64..512, so this sets the attributes it would and builds the stem and stages the same way,
    each stage with ResNet's own _make_layer (which places strides and dilations)."""

    def __init__(self, layers, widths, stem):
        nn.Module.__init__(self)
        self._norm_layer = nn.BatchNorm2d
        self.inplanes, self.dilation, self.groups, self.base_width = stem, 1, 1, 64
        self.conv1 = nn.Conv2d(3, stem, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(resnet.Bottleneck, widths[0], layers[0])
        self.layer2 = self._make_layer(resnet.Bottleneck, widths[1], layers[1], stride=2, dilate=False)
        self.layer3 = self._make_layer(resnet.Bottleneck, widths[2], layers[2], stride=2, dilate=True)
        self.layer4 = self._make_layer(resnet.Bottleneck, widths[3], layers[3], stride=2, dilate=True)


def reduced_head(in_channels, num_classes, width):
    """DeepLabHead's exact module layout with `width` channels instead of 256."""
    return nn.Sequential(
        dl.ASPP(in_channels, [12, 24, 36], width),
        nn.Conv2d(width, width, 3, padding=1, bias=False),
        nn.BatchNorm2d(width),
        nn.ReLU(),
        nn.Conv2d(width, num_classes, 1),
    )


def reduced_resnet(layers, widths, stem, num_classes, head, aux):
    model = dl._deeplabv3_resnet(ReducedResNet(layers, widths, stem), num_classes, aux)
    model.classifier = reduced_head(widths[3] * 4, num_classes, head)
    if aux:
        model.aux_classifier = dl.FCNHead(widths[2] * 4, num_classes)
    return model


def reduced_mobilenet(width_mult, num_classes, head, aux):
    setting, last_channel = mobilenetv3._mobilenet_v3_conf("mobilenet_v3_large", width_mult=width_mult, dilated=True)
    model = dl._deeplabv3_mobilenetv3(mobilenetv3.MobileNetV3(setting, last_channel), num_classes, aux)
    model.classifier = reduced_head(model.classifier[0].convs[0][0].in_channels, num_classes, head)
    if aux:
        model.aux_classifier = dl.FCNHead(model.aux_classifier[0].in_channels, num_classes)
    return model


def full_model(arch):
    build = {
        "resnet50": torchvision.models.segmentation.deeplabv3_resnet50,
        "resnet101": torchvision.models.segmentation.deeplabv3_resnet101,
        "mobilenet_v3_large": torchvision.models.segmentation.deeplabv3_mobilenet_v3_large,
    }[arch]
    return build(weights=None, weights_backbone=None, num_classes=21, aux_loss=True)


@torch.no_grad()
def calibrate(model, batch, seed):
    """BatchNorm statistics from the batch itself; random affine; last bias centred per class."""
    gen = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, nn.Conv2d) and m.bias is not None and m.out_channels > 1 and m.kernel_size == (1, 1):
            # SE's 1x1 convs: a bias spread so Hardsigmoid gates vary instead of sitting at 0.5.
            m.bias.copy_(0.5 * torch.randn(m.out_channels, generator=gen))
    norms = [m for m in model.modules() if isinstance(m, nn.BatchNorm2d)]
    for bn in norms:
        bn.weight.copy_(0.6 + 0.8 * torch.rand(bn.num_features, generator=gen))
        bn.bias.copy_(0.1 + 0.3 * torch.randn(bn.num_features, generator=gen))

    def set_statistics(bn, inputs):
        x = inputs[0].double()
        bn.running_mean.copy_(x.mean((0, 2, 3)))
        bn.running_var.copy_(x.var((0, 2, 3), unbiased=False).clamp_min(1e-3))

    hooks = [bn.register_forward_pre_hook(set_statistics) for bn in norms]
    model.eval()
    model(batch)
    for hook in hooks:
        hook.remove()
    last = model.classifier[4]
    last.bias.zero_()
    logits = model(batch)["out"]
    last.bias.copy_(-logits.mean((0, 2, 3)))


def argmax_mix(logits):
    counts = torch.bincount(logits.argmax(1).flatten(), minlength=logits.shape[1])
    return (counts.float() / counts.sum()).tolist()


def run_model(name, model, frame, size, seed, out):
    """Calibrates on the frame and three other frames, writes NAME.pth and NAME.safetensors."""
    pre = preset(size)
    x = pre(frame)[None]
    others = [pre(synthetic_frame(frame.shape[1], frame.shape[2], seed + k))[None] for k in (1, 2, 3)]
    calibrate(model, torch.cat([x] + others), seed)
    with torch.no_grad():
        start = time.perf_counter()
        logits = model(x)["out"]
        seconds = time.perf_counter() - start
    torch.save(model.state_dict(), out / f"{name}.pth")
    save_file({"input": x.contiguous(), "logits": logits.contiguous()}, str(out / f"{name}.safetensors"))
    mix = argmax_mix(logits)
    print(f"{name}: input {list(x.shape)}, logits {list(logits.shape)}, max|logit| {logits.abs().max():.3f}, "
          f"argmax mix {[round(m, 3) for m in mix]}, forward {seconds:.3f} s")
    return {"size": size, "input": list(x.shape), "logits": list(logits.shape), "forward_s": seconds}


def preprocess_cases(out):
    """The preset on several frames and sizes; every value a test compares exactly."""
    frames = {
        "landscape": synthetic_frame(61, 83, 10),
        "portrait": synthetic_frame(83, 61, 11),
        "large": synthetic_frame(211, 157, 12),
    }
    cases = [("landscape", 37), ("landscape", 61), ("landscape", 97), ("portrait", 45), ("large", 29), ("large", 120)]
    tensors = {}
    for frame_name, img in frames.items():
        write_png(out / f"pre-{frame_name}.png", img)
        assert torch.equal(read_png(out / f"pre-{frame_name}.png"), img)
    for frame_name, size in cases:
        tensors[f"{frame_name}_{size}"] = preset(size)(frames[frame_name]).contiguous()
    save_file(tensors, str(out / "preprocess.safetensors"))


def loader_variants(out, name):
    """The same weights wrapped as training scripts save them, and files the loader must refuse."""
    state = torch.load(out / f"{name}.pth", weights_only=True)
    torch.save({"epoch": 3, "state_dict": state}, out / f"{name}-wrapped-state-dict.pth")
    torch.save({"model": {f"module.{k}": v for k, v in state.items()}, "optimizer": {}}, out / f"{name}-wrapped-module.pth")
    tiny = reduced_resnet([1, 1, 1, 1], [4, 4, 4, 4], 4, 2, 8, False)
    torch.save(tiny, out / "whole-module.pth")
    misshaped = dict(tiny.state_dict())
    misshaped["classifier.1.weight"] = torch.zeros(8, 7, 3, 3)
    torch.save(misshaped, out / "misshaped.pth")
    extra = dict(tiny.state_dict())
    extra["classifier.0.convs.5.0.weight"] = torch.zeros(8, 16, 3, 3)
    torch.save(extra, out / "extra-tensor.pth")
    torch.save(nn.Sequential(nn.Conv2d(3, 4, 3), nn.BatchNorm2d(4)).state_dict(), out / "other-model.pth")


def reduced(out):
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    torch.manual_seed(0)
    frame = synthetic_frame(61, 83, 0)
    write_png(out / "frame.png", frame)
    frame = read_png(out / "frame.png")
    manifest = {"torch": torch.__version__, "torchvision": torchvision.__version__, "models": {}}
    models = [
        ("resnet50-reduced", reduced_resnet([2, 1, 3, 2], [8, 16, 24, 32], 16, 21, 24, True), 121),
        ("resnet101-reduced", reduced_resnet([1, 2, 4, 2], [8, 8, 16, 16], 8, 2, 16, False), 233),
        ("mobilenet-reduced", reduced_mobilenet(0.25, 5, 16, True), 201),
    ]
    for seed, (name, model, size) in enumerate(models):
        manifest["models"][name] = run_model(name, model, frame, size, 100 + seed, out)
    preprocess_cases(out)
    loader_variants(out, "resnet101-reduced")
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    for path in sorted(out.iterdir()):
        if path.suffix == ".safetensors" and path.stat().st_size > 200_000:
            path.with_name(path.name + ".gz").write_bytes(gzip.compress(path.read_bytes(), 9, mtime=0))
            path.unlink()
    total = sum(p.stat().st_size for p in out.iterdir())
    print(f"{out}: {total / 1e6:.2f} MB")


def full(out, size):
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    frame = synthetic_frame(61, 83, 0)
    write_png(out / "frame.png", frame)
    frame = read_png(out / "frame.png")
    manifest = {"torch": torch.__version__, "torchvision": torchvision.__version__, "threads": torch.get_num_threads(), "models": {}}
    for seed, arch in enumerate(["resnet50", "resnet101", "mobilenet_v3_large"]):
        manifest["models"][arch] = run_model(arch, full_model(arch), frame, size, 200 + seed, out)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")


@torch.no_grad()
def time_models(folder, size, runs):
    """Seconds per frame of torchvision's forward (after one warm-up) at the preset's size."""
    x = preset(size)(read_png(folder / "frame.png"))[None]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, input {list(x.shape)}")
    for arch in ["resnet50", "resnet101", "mobilenet_v3_large"]:
        path = folder / f"{arch}.pth"
        if not path.exists():
            continue
        model = full_model(arch)
        model.load_state_dict(torch.load(path, weights_only=True))
        model.eval()
        model(x)
        start = time.perf_counter()
        for _ in range(runs):
            model(x)
        print(f"{arch}: {(time.perf_counter() - start) / runs:.3f} s per frame")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--full", type=pathlib.Path, help="write the full-size architectures here instead")
    parser.add_argument("--size", type=int, default=520, help="--full, --time: the preset's resize size")
    parser.add_argument("--time", type=pathlib.Path, help="time torchvision on the --full models in this folder")
    parser.add_argument("--runs", type=int, default=3, help="--time: forwards timed per model")
    args = parser.parse_args()
    if args.time:
        time_models(args.time, args.size, args.runs)
    elif args.full:
        full(args.full, args.size)
    else:
        reduced(OUT)


if __name__ == "__main__":
    main()
