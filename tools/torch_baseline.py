#!/usr/bin/env python3
"""PyTorch baseline for `vidm bench`.

The VIDM U-Net and VQ autoencoder written from VIDM-SPEC (§2.1, §3, §6.1) as plain functional
PyTorch (not the authors' modules), loading our safetensors state dicts; at dims 2 (an LDM
config) the same U-Net is the single-frame inpainting_big one (T = 1, its last conv at `out.2`). It first checks itself
against the tiny fixture (the authors' code's outputs), then times the rows of a `vidm bench` JSON
(its own results, or `vidm bench --list --json FILE`) at the same shapes and under the same names,
and writes the same JSON format, for `tools/compare_bench.py`. The segmenter rows (`vidm bench
--segmenter`) run torchvision's own DeepLabV3 builders (needs torchvision).

    vidm bench --json vidm.json          # or: vidm bench --segmenter [--seg-arch A,B] [--seg-size 520]
    python tools/torch_baseline.py --cases vidm.json --json torch-cpu.json [--device cuda]
    python tools/compare_bench.py vidm.json torch-cpu.json

Set up with `python3 -m venv ENV && ENV/bin/pip install -r tools/requirements.txt` (outside the repo).
"""

import argparse
import datetime
import gzip
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
import yaml
from safetensors.torch import load, load_file

ROOT = Path(__file__).resolve().parent.parent
FIXTURE = ROOT / "tests/fixtures/vidm-tiny"
LDM_FIXTURE = ROOT / "tests/fixtures/ldm-tiny"


def fixture_tensors(name, fixture=FIXTURE):
    """A fixture safetensors file; the large ones are stored gzip-compressed (NAME.gz)."""
    path = fixture / name
    if path.exists():
        return load_file(str(path))
    with gzip.open(f"{path}.gz") as f:
        return load(f.read())


UNET, UNET_EMA, VQ = "model.diffusion_model", "model_ema.diffusion_model", "first_stage_model"
TOLERANCE = 1e-4  # max |error| relative to the reference's largest magnitude


# ---------------------------------------------------------------------------------------------
# Config (the authors' YAML layout) and parameters.

def load_config(text):
    p = yaml.safe_load(text)["model"]["params"]
    u, fs = p["unet_config"]["params"], p["first_stage_config"]["params"]
    head_channels = u.get("num_head_channels") or -1
    return {
        "unet": {
            "in": u["in_channels"], "out": u["out_channels"], "mc": u["model_channels"],
            "mult": u["channel_mult"], "res_blocks": u["num_res_blocks"],
            "attention": u["attention_resolutions"], "heads": u["num_heads"],
            "head_channels": head_channels if head_channels > 0 else None,
            "dims": u.get("dims", 2), "frames": u["dim_join"]["num"] if "dim_join" in u else 1, "size": u["image_size"],
        },
        "vq": {**fs["ddconfig"], "embed_dim": fs["embed_dim"], "n_embed": fs["n_embed"]},
    }


class Params:
    """Tensors by their state-dict name: from a file (the EMA U-Net when present, as the demo uses
    it) or, with no file, seeded random ones of the requested shape."""

    def __init__(self, state=None, seed=0, device="cpu"):
        self.state, self.device, self.cache = state, device, {}
        self.gen = torch.Generator(device="cpu").manual_seed(seed)
        self.ema = state is not None and any(k.startswith(UNET_EMA) for k in state)

    def __call__(self, name, shape):
        if name not in self.cache:
            self.cache[name] = self._load(name, shape) if self.state is not None else self._random(shape)
        return self.cache[name]

    def _load(self, name, shape):
        key = name
        if self.ema and name.startswith(UNET + "."):
            key = UNET_EMA + name[len(UNET) + 1:].replace(".", "")
        t = self.state[key].float()
        assert t.numel() == math.prod(shape), f"{key}: {tuple(t.shape)} is not {shape}"
        return t.reshape(shape).to(self.device)

    def _random(self, shape):
        t = torch.randn(shape, generator=self.gen)
        t = t / math.sqrt(math.prod(shape[1:])) if len(shape) > 1 else 0.05 * t
        return t.to(self.device)


def random(shape, seed, device):
    return torch.randn(shape, generator=torch.Generator(device="cpu").manual_seed(seed)).to(device)


# ---------------------------------------------------------------------------------------------
# Layers. U-Net activations are (B, C, T, H, W); every conv is per frame, GroupNorm and attention
# span all frames. VQ activations are (N, C, H, W).

def gn(x, P, name, eps, silu):
    c = x.shape[1]
    y = F.group_norm(x, 32, P(name + ".weight", [c]), P(name + ".bias", [c]), eps)
    return F.silu(y) if silu else y


def conv3(x, P, name, cin, cout, k=1):
    """A (1, k, k) Conv3d = a per-frame k x k conv with shared weights (a 2-D U-Net's
    [cout, cin, k, k] weights load as the same numbers)."""
    w = P(name + ".weight", [cout, cin, 1, k, k])
    return F.conv3d(x, w, P(name + ".bias", [cout]), padding=(0, k // 2, k // 2))


def conv2(x, P, name, cin, cout, k=1, stride=1):
    return F.conv2d(x, P(name + ".weight", [cout, cin, k, k]), P(name + ".bias", [cout]), stride=stride, padding=k // 2 if stride == 1 else 0)


def qkv_attention(qkv, heads):
    """QKVAttentionLegacy: rows of qkv are [head0: q, k, v | head1: ...], each d wide."""
    b, c3, l = qkv.shape
    d = c3 // (3 * heads)
    q, k, v = qkv.reshape(b * heads, 3 * d, l).transpose(1, 2).split(d, dim=2)
    return F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, heads * d, l)


def timestep_embedding(t, dim):
    half = dim // 2
    freqs = torch.exp(-math.log(10000) * torch.arange(half, dtype=torch.float32) / half).to(t.device)
    args = t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


# ---------------------------------------------------------------------------------------------
# The U-Net (VIDM-SPEC §3).

def res_block(x, emb, P, name, cin, cout, resample=None):
    h = gn(x, P, name + ".in_layers.0", 1e-5, True)
    if resample == "down":
        h, x = F.avg_pool3d(h, (1, 2, 2)), F.avg_pool3d(x, (1, 2, 2))
    elif resample == "up":
        h, x = F.interpolate(h, scale_factor=(1, 2, 2), mode="nearest"), F.interpolate(x, scale_factor=(1, 2, 2), mode="nearest")
    h = conv3(h, P, name + ".in_layers.2", cin, cout, 3)
    e = F.linear(F.silu(emb), P(name + ".emb_layers.1.weight", [cout, emb.shape[1]]), P(name + ".emb_layers.1.bias", [cout]))
    h = h + e[:, :, None, None, None]
    h = conv3(gn(h, P, name + ".out_layers.0", 1e-5, True), P, name + ".out_layers.3", cout, cout, 3)
    skip = x if cin == cout else conv3(x, P, name + ".skip_connection", cin, cout)
    return skip + h


def attention_block(x, P, name, c, heads):
    xs = x.reshape(x.shape[0], c, -1)
    qkv = F.conv1d(gn(xs, P, name + ".norm", 1e-5, False), P(name + ".qkv.weight", [3 * c, c, 1]), P(name + ".qkv.bias", [3 * c]))
    out = F.conv1d(qkv_attention(qkv, heads), P(name + ".proj_out.weight", [c, c, 1]), P(name + ".proj_out.bias", [c]))
    return (xs + out).reshape(x.shape)


def unet(xc, t, P, u):
    """eps = UNet(xc, t): xc (B, in, T, h, w), t (B,) DDPM timesteps -> (B, out, h, w)."""
    mc, n = u["mc"], UNET
    heads = lambda ch: ch // u["head_channels"] if u["head_channels"] else u["heads"]
    emb = timestep_embedding(t, mc)
    emb = F.linear(emb, P(f"{n}.time_embed.0.weight", [4 * mc, mc]), P(f"{n}.time_embed.0.bias", [4 * mc]))
    emb = F.linear(F.silu(emb), P(f"{n}.time_embed.2.weight", [4 * mc, 4 * mc]), P(f"{n}.time_embed.2.bias", [4 * mc]))
    h = conv3(xc, P, f"{n}.input_blocks.0.0", u["in"], mc, 3)
    skips, chans = [h], [mc]
    ch, ds, block = mc, 1, 1
    for level, mult in enumerate(u["mult"]):
        for _ in range(u["res_blocks"]):
            h = res_block(h, emb, P, f"{n}.input_blocks.{block}.0", ch, mult * mc)
            ch = mult * mc
            if ds in u["attention"]:
                h = attention_block(h, P, f"{n}.input_blocks.{block}.1", ch, heads(ch))
            skips.append(h), chans.append(ch)
            block += 1
        if level != len(u["mult"]) - 1:
            h = res_block(h, emb, P, f"{n}.input_blocks.{block}.0", ch, ch, "down")
            skips.append(h), chans.append(ch)
            block, ds = block + 1, ds * 2
    h = res_block(h, emb, P, f"{n}.middle_block.0", ch, ch)
    h = attention_block(h, P, f"{n}.middle_block.1", ch, heads(ch))
    h = res_block(h, emb, P, f"{n}.middle_block.2", ch, ch)
    block = 0
    for level, mult in reversed(list(enumerate(u["mult"]))):
        for i in range(u["res_blocks"] + 1):
            skip_ch = chans.pop()
            name = f"{n}.output_blocks.{block}"
            h = res_block(torch.cat([h, skips.pop()], 1), emb, P, f"{name}.0", ch + skip_ch, mult * mc)
            ch, sub = mult * mc, 1
            if ds in u["attention"]:
                h = attention_block(h, P, f"{name}.1", ch, heads(ch))
                sub = 2
            if level > 0 and i == u["res_blocks"]:
                h = res_block(h, emb, P, f"{name}.{sub}", ch, ch, "up")
                ds //= 2
            block += 1
    h = gn(h, P, f"{n}.out.0", 1e-5, True)
    if u["dims"] == 2:  # the single-frame LDM U-Net: no frame join, the last conv is out.2
        return conv3(h, P, f"{n}.out.2", mc, u["out"], 3).squeeze(2)
    t_frames = u["frames"]
    g = F.conv3d(h, P(f"{n}.out.2.weight", [mc, mc, t_frames, 1, 1]), P(f"{n}.out.2.bias", [mc])).squeeze(2)
    return F.conv2d(g, P(f"{n}.out.4.weight", [u["out"], mc, 3, 3]), P(f"{n}.out.4.bias", [u["out"]]), padding=1)


# ---------------------------------------------------------------------------------------------
# The VQ-f4 autoencoder (VIDM-SPEC §2.1, §6.1).

def resnet_block(x, P, name, cin, cout):
    h = conv2(gn(x, P, name + ".norm1", 1e-6, True), P, name + ".conv1", cin, cout, 3)
    h = conv2(gn(h, P, name + ".norm2", 1e-6, True), P, name + ".conv2", cout, cout, 3)
    return (x if cin == cout else conv2(x, P, name + ".nin_shortcut", cin, cout)) + h


def vq_encode(x, P, v):
    """encode() = quant_conv(encoder(x)), no quantisation: (N, 3, S, S) -> (N, embed, S/4, S/4)."""
    e, ch = f"{VQ}.encoder", v["ch"]
    h = conv2(x, P, f"{e}.conv_in", v["in_channels"], ch, 3)
    cin = ch
    for i, mult in enumerate(v["ch_mult"]):
        for j in range(v["num_res_blocks"]):
            h = resnet_block(h, P, f"{e}.down.{i}.block.{j}", cin, ch * mult)
            cin = ch * mult
        if i != len(v["ch_mult"]) - 1:
            h = conv2(F.pad(h, (0, 1, 0, 1)), P, f"{e}.down.{i}.downsample.conv", cin, cin, 3, stride=2)
    h = resnet_block(h, P, f"{e}.mid.block_1", cin, cin)
    h = resnet_block(h, P, f"{e}.mid.block_2", cin, cin)
    h = conv2(gn(h, P, f"{e}.norm_out", 1e-6, True), P, f"{e}.conv_out", cin, v["z_channels"], 3)
    return conv2(h, P, f"{VQ}.quant_conv", v["z_channels"], v["embed_dim"])


def quantize(z, codebook):
    """Nearest codebook row per position (first index on ties), straight-through as the reference."""
    b, c, h, w = z.shape
    flat = z.permute(0, 2, 3, 1).reshape(-1, c)
    d = flat.pow(2).sum(1, keepdim=True) + codebook.pow(2).sum(1) - 2 * flat @ codebook.t()
    idx = d.argmin(1)
    e = codebook[idx].reshape(b, h, w, c).permute(0, 3, 1, 2)
    return idx, z + (e - z)


def vq_decode(z, P, v):
    """decode(): quantise, post_quant_conv, decoder: (N, embed, h, w) -> (N, out_ch, 4h, 4w)."""
    d, ch, levels = f"{VQ}.decoder", v["ch"], len(v["ch_mult"])
    _, zq = quantize(z, P(f"{VQ}.quantize.embedding.weight", [v["n_embed"], v["embed_dim"]]))
    h = conv2(zq, P, f"{VQ}.post_quant_conv", v["embed_dim"], v["z_channels"])
    cin = ch * v["ch_mult"][-1]
    h = conv2(h, P, f"{d}.conv_in", v["z_channels"], cin, 3)
    h = resnet_block(h, P, f"{d}.mid.block_1", cin, cin)
    h = resnet_block(h, P, f"{d}.mid.block_2", cin, cin)
    for i in reversed(range(levels)):
        for j in range(v["num_res_blocks"] + 1):
            h = resnet_block(h, P, f"{d}.up.{i}.block.{j}", cin, ch * v["ch_mult"][i])
            cin = ch * v["ch_mult"][i]
        if i != 0:
            h = conv2(F.interpolate(h, scale_factor=2, mode="nearest"), P, f"{d}.up.{i}.upsample.conv", cin, cin, 3)
    return conv2(gn(h, P, f"{d}.norm_out", 1e-6, True), P, f"{d}.conv_out", cin, v["out_ch"], 3)


# ---------------------------------------------------------------------------------------------
# The fixture check.

def check_fixture(device):
    """Max errors against the authors' outputs on the tiny fixture; False when one exceeds TOLERANCE."""
    cfg = load_config((FIXTURE / "config.yaml").read_text())
    P = Params(fixture_tensors("model.safetensors"), device=device)
    ref = {k: v.to(device) for k, v in fixture_tensors("reference.safetensors").items()}
    hand = ref["cond_in.hand_images"][:, -1].permute(0, 3, 1, 2)  # the last frame, NCHW
    with torch.inference_mode():
        stages = [
            ("unet1.eps (one U-Net evaluation)", unet(ref["unet1.xc"], ref["unet1.t"], P, cfg["unet"]), ref["unet1.eps"]),
            ("cond.vq.quant_conv (VQ encode, last frame)", vq_encode(hand, P, cfg["vq"]), ref["cond.vq.quant_conv"]),
            ("decode.image (quantise + VQ decode)", vq_decode(ref["decode.quantize_in"], P, cfg["vq"]), ref["decode.image"]),
        ]
    ldm = load_config((LDM_FIXTURE / "config.yaml").read_text())["unet"]
    P = Params(fixture_tensors("model.safetensors", LDM_FIXTURE), device=device)
    ref = {k: v.to(device) for k, v in fixture_tensors("reference.safetensors", LDM_FIXTURE).items()}
    with torch.inference_mode():
        for image in ["img_a", "img_b"]:
            xc = torch.cat([ref[f"{image}.x_T"], ref[f"{image}.c"]], 1)[:, :, None]
            t = torch.full((1,), 901, dtype=torch.int64, device=device)
            stages.append((f"{image}.eps0 (one LDM U-Net evaluation)", unet(xc, t, P, ldm), ref[f"{image}.eps0"]))
    ok, results = True, []
    for what, got, want in stages:
        err, scale = (got - want).abs().max().item(), want.abs().max().item()
        rel = err / scale
        ok &= rel <= TOLERANCE
        results.append({"stage": what, "max_abs_error": err, "max_abs_reference": scale, "relative": rel})
        print(f"{what}: max abs err {err:.3e}, max |ref| {scale:.3e}, relative {rel:.3e}", file=sys.stderr)
    return ok, results


# ---------------------------------------------------------------------------------------------
# Timing the rows of a `vidm bench` JSON.

def kernel_fn(case, device, seed):
    """A closure running the case's op the way the model code above runs it."""
    op = case["op"]
    if op == "conv":
        x = random(case["x"], seed, device)
        cin, cout, k, s = case["x"][1], case["cout"], case["k"], case["stride"]
        P = Params(seed=seed, device=device)
        d, depthwise = case.get("dilation", 1), case.get("depthwise", False)
        if d > 1 or depthwise or (s > 1 and case["pad_before"] == case["pad_after"]):
            # The segmenter's convs (torchvision's DeepLabV3): symmetric padding, dilated, strided
            # or depthwise (groups = channels).
            groups = cin if depthwise else 1
            w, b = P("w.weight", [cout, cin // groups, k, k]), P("w.bias", [cout])
            x2 = x[:, :, 0]
            return lambda: F.conv2d(x2, w, b, stride=s, padding=case["pad_before"], dilation=d, groups=groups)
        if case["x"][2] > 1:  # U-Net: per-frame Conv3d
            return lambda: conv3(x, P, "w", cin, cout, k)
        x2 = x[:, :, 0]
        if s > 1:  # the VQ downsample: asymmetric pad, stride 2
            return lambda: conv2(F.pad(x2, (case["pad_before"], case["pad_after"]) * 2), P, "w", cin, cout, k, stride=s)
        return lambda: conv2(x2, P, "w", cin, cout, k)
    if op == "group_norm":
        x = random(case["x"], seed, device)
        c = case["x"][1]
        w, b = torch.ones(c, device=device), torch.zeros(c, device=device)
        return lambda: F.silu(F.group_norm(x, case["groups"], w, b, 1e-5)) if case["silu"] else F.group_norm(x, case["groups"], w, b, 1e-5)
    if op == "attention":
        qkv = random([case["batch"], 3 * case["heads"] * case["head_dim"], case["tokens"]], seed, device)
        return lambda: qkv_attention(qkv, case["heads"])
    if op == "quantize":
        z = random([case["batch"], case["channels"], case["side"], case["side"]], seed, device)
        codebook = random([case["codes"], case["channels"]], seed + 1, device)
        return lambda: quantize(z, codebook)
    if op == "concat":
        a = random(case["a"], seed, device)
        b = random([case["a"][0], case["b_channels"], *case["a"][2:]], seed + 1, device)
        return lambda: torch.cat([a, b], 1)
    if op == "avg_pool":  # the ASPP image pooling, the SE squeeze
        x = random(case["x"], seed, device)[:, :, 0]
        return lambda: F.adaptive_avg_pool2d(x, 1)
    if op == "resize_argmax":  # the segmenter's logits to the frame, then the classes
        x = random(case["x"], seed, device)[:, :, 0]
        return lambda: F.interpolate(x, size=tuple(case["out"]), mode="bilinear", align_corners=False).argmax(1)
    if op == "copy_peak":
        x = torch.ones(4 * case["vec4s"], device=device)
        y = torch.empty_like(x)
        return lambda: y.copy_(x)
    raise ValueError(f"unknown op {op}")


def unet_fn(case, device, seed):
    u = load_config(case["model_yaml"])["unet"]
    P = Params(seed=seed, device=device)
    b, s = case["batch"], u["size"]
    xc = random([b, u["in"], u["frames"], s, s], seed, device)
    t = torch.full((b,), 1, dtype=torch.int64, device=device)
    with torch.inference_mode():
        unet(xc, t, P, u)  # materialises the random weights outside the timed runs
    return lambda: unet(xc, t, P, u)


def vq_fn(case, device, seed):
    """A `vq_encode` / `vq_decode` row: the preset's VQ autoencoder (random weights) on one frame."""
    cfg = load_config(case["model_yaml"])
    u, v = cfg["unet"], cfg["vq"]
    P = Params(seed=seed, device=device)
    if case["part"] == "encode":
        x = random([1, v["in_channels"], v["resolution"], v["resolution"]], seed, device)
        fn = lambda: vq_encode(x, P, v)
    else:
        z = random([1, v["embed_dim"], u["size"], u["size"]], seed, device)
        fn = lambda: vq_decode(z, P, v)
    with torch.inference_mode():
        fn()  # materialises the random weights outside the timed runs
    return fn


def deeplab_fn(case, device, seed):
    """A `segmenter` row: torchvision's own DeepLabV3 (random weights) on a uint8 frame, as vidm's
    row runs it: the weights' preset (already at its size, so no resize), the forward, the per-pixel
    argmax read back to the host."""
    from torchvision.models import segmentation
    from torchvision.models.segmentation import DeepLabV3_ResNet50_Weights
    torch.manual_seed(seed)
    build = getattr(segmentation, case["architecture"])
    model = build(weights=None, weights_backbone=None, num_classes=case["classes"], aux_loss=False).eval().to(device)
    h, w = case["frame"]
    frame = torch.randint(0, 256, (3, h, w), dtype=torch.uint8, generator=torch.Generator().manual_seed(seed))
    preset = DeepLabV3_ResNet50_Weights.COCO_WITH_VOC_LABELS_V1.transforms(resize_size=h)
    return lambda: model(preset(frame)[None].to(device))["out"].argmax(1).cpu()


def factor_fn(case, device, seed):
    """A `factor` row: the segmenter's frame, then what a stream does per frame with VIDM: encode
    the new frame, `steps` U-Net evaluations of one row, decode."""
    segment = deeplab_fn(case["segmenter"], device, seed)
    cfg = load_config(case["model_yaml"])
    u, v = cfg["unet"], cfg["vq"]
    P = Params(seed=seed, device=device)
    s = u["size"]
    image = random([1, v["in_channels"], v["resolution"], v["resolution"]], seed, device)
    latent = random([1, v["embed_dim"], s, s], seed, device)
    xc = random([1, u["in"], u["frames"], s, s], seed, device)
    t = torch.full((1,), 1, dtype=torch.int64, device=device)

    def run():
        segment()
        vq_encode(image, P, v)
        for _ in range(case["steps"]):
            unet(xc, t, P, u)
        return vq_decode(latent, P, v)

    with torch.inference_mode():
        vq_decode(vq_encode(image, P, v), P, v), unet(xc, t, P, u)  # materialises the random weights
    return run


def sample(fn, warmup, runs, budget_s, device):
    """Median times (ms) after `warmup` calls; stops early once the next run would pass the budget."""
    cuda = device.startswith("cuda")
    sync = torch.cuda.synchronize if cuda else (lambda: None)
    with torch.inference_mode():
        for _ in range(warmup):
            fn()
        sync()
        walls, events, start = [], [], time.perf_counter()
        while len(walls) < runs:
            t0 = time.perf_counter()
            if cuda:
                a, b = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
                a.record()
                fn()
                b.record()
                sync()
                events.append(a.elapsed_time(b))
            else:
                fn()
            walls.append((time.perf_counter() - t0) * 1e3)
            if time.perf_counter() - start + walls[-1] / 1e3 > budget_s:
                break
    median = lambda v: sorted(v)[len(v) // 2] if len(v) % 2 else sum(sorted(v)[len(v) // 2 - 1:len(v) // 2 + 1]) / 2
    wall = median(walls)
    return (median(events) if events else wall), wall, len(walls)


GEMM_KINDS = ("conv1x1", "conv3x3")


def best(rows, kinds, rate):
    cands = [r for r in rows if r["kind"] in kinds and math.isfinite(r[rate])]
    return max(cands, key=lambda r: r[rate]) if cands else None


def finish_rows(rows):
    """The same ratios as `vidm bench`: to the best conv (GEMM) rate and to the best concat rate."""
    g, s = best(rows, GEMM_KINDS, "gflops"), best(rows, ("concat",), "gbps")
    gemm, stream = (g["gflops"] if g else math.nan), (s["gbps"] if s else math.nan)
    c3 = best(rows, ("conv3x3",), "gflops")  # the segmenter rows' yardstick, as vidm's of_best_conv3x3
    conv3x3 = c3["gflops"] if c3 else math.nan
    for r in rows:
        flop_floor, byte_floor = r["gflop"] / gemm, r["gbytes"] / stream
        r["of_best_gemm"] = r["gflops"] / gemm
        r["of_best_conv3x3"] = r["gflops"] / conv3x3
        r["bound"] = "flops" if flop_floor >= byte_floor else "bytes"
        r["of_floor"] = max(flop_floor, byte_floor) * 1e3 / r["time_ms"]
    return gemm, (g["name"] if g else ""), stream, (s["name"] if s else "")


def load_average():
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return None


def cpu_name():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "CPU"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=Path, help="a `vidm bench` JSON (results or --list output) whose rows to time")
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--device", default="cpu", help="cpu or cuda[:N]")
    ap.add_argument("--threads", type=int, help="torch CPU threads (default: torch's own)")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--budget-s", type=float, default=10.0)
    ap.add_argument("--only", help="time only rows whose name contains this")
    ap.add_argument("--tf32", action="store_true", help="allow TF32 on CUDA (default: true f32, as vidm)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    if args.threads:
        torch.set_num_threads(args.threads)
    cuda = args.device.startswith("cuda")
    if cuda:
        torch.backends.cuda.matmul.allow_tf32 = args.tf32
        torch.backends.cudnn.allow_tf32 = args.tf32
    load_before = load_average()
    ok, fixture = check_fixture(args.device)
    if not ok:
        sys.exit(f"the baseline does not reproduce the fixture within {TOLERANCE} relative")
    if args.cases is None:
        return
    src = json.loads(args.cases.read_text())
    planned = [r for r in src.get("rows", src.get("cases", [])) if not args.only or args.only in r["name"]]

    rows = []
    for i, p in enumerate(planned):
        case = p["case"]
        if p["kind"] == "fma_peak":
            print(f"{p['name']}: skipped (the adapter's register-only FMA peak has no PyTorch op)", file=sys.stderr)
            continue
        make = {"unet": unet_fn, "vq_encode": vq_fn, "vq_decode": vq_fn, "segmenter": deeplab_fn, "factor": factor_fn}.get(p["kind"])
        fn = make(case, args.device, args.seed) if make else kernel_fn(case, args.device, args.seed + i)
        g = best(rows, GEMM_KINDS, "gflops")
        # As vidm: no warm-up for rows expected to take longer than the budget.
        warmup = 0 if g and p["gflop"] / g["gflops"] > args.budget_s else 1
        time_ms, wall_ms, runs = sample(fn, warmup, args.runs, args.budget_s, args.device)
        secs = time_ms / 1e3
        keep = {k: p[k] for k in ("name", "kind", "shape", "case", "gflop", "gbytes")}
        rows.append({**keep, "warmup": warmup, "runs": runs, "time_ms": time_ms, "wall_ms": wall_ms,
                     "gflops": p["gflop"] / secs, "gbps": p["gbytes"] / secs, "dispatches": None, "host_submit_ms": None})
        print(f"{p['name']:<46} {time_ms:11.3f} ms {p['gflop'] / secs:8.2f} GFLOP/s {p['gbytes'] / secs:8.3f} GB/s  ({runs} runs)", file=sys.stderr)
        del fn
    gemm, gemm_row, stream, stream_row = finish_rows(rows)

    threads = torch.get_num_threads()
    if cuda:
        adapter, backend = torch.cuda.get_device_name(args.device), "torch-cuda"
        driver = f"CUDA {torch.version.cuda}, cuDNN {torch.backends.cudnn.version()}, TF32 {'on' if args.tf32 else 'off'}"
        timing = "CUDA events around each call"
    else:
        adapter, backend = cpu_name(), "torch-cpu"
        driver = f"MKL/oneDNN ({torch.backends.cpu.get_cpu_capability()}), {threads} threads"
        timing = "wall clock around each call"
    report = {
        "tool": f"torch {torch.__version__}",
        "adapter": adapter, "backend": backend, "device_type": "Gpu" if cuda else "Cpu", "driver": driver,
        "timing": f"{timing}; median of up to {args.runs} runs after 1 warm-up, {args.budget_s} s per row",
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "short": src.get("short", False), "shapes": src.get("shapes", ""), "cpus": os.cpu_count(),
        "load_before": load_before, "load_after": load_average(),
        "best_gemm_gflops": gemm, "best_gemm_row": gemm_row, "best_stream_gbps": stream, "best_stream_row": stream_row,
        "fixture_check": fixture, "rows": rows,
    }
    text = json.dumps(report, indent=2)
    if args.json:
        args.json.write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
