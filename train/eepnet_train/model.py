"""The feature extractor (paper 3.2.2-3.2.3, NOTES.md) and the matching layer (paper 3.3).

Two branches with separate weights, one input channel each: a ResNet encoder trained from
scratch, a U-Net decoder with bilinear x2 upsampling down to stride 4 and 64 channels, each
pixel fused with the other branch's global vector (average pool of the last stage), then 1x1
convolutions to 64 and L2 normalisation.

The fusion is written as `conv1x1(local) + linear(global)` broadcast-added, which is exactly
`conv1x1(concat(local, broadcast(global)))` with the weight split in two, but exports to ONNX
without an Expand feeding a convolution (tract 0.23.10 fails on that in `into_optimized`).

Inputs are the core's outputs as stored in the shards: the camera crop (1 x 160 x 512) and the
reflectance map (1 x 64 x 1024), both 0..255; the network divides by 255 itself.

Two families of branch:
- `Branch` (configs `paper`, `small`, `tiny`, `micro`): a ResNet encoder and U-Net decoder from
  scratch, as the paper.
- `AlikeBranch` (configs `alike-t`, `alike-s`, `alike-n`): the encoder of ALIKE (Zhao et al.
  2022; `../shared/pretrained/README.md` has the architecture facts), which can start from
  ALIKE's weights trained on real photographs (`load_alike`). Its four scales are brought to
  stride 4 (average pooling of the two fine ones, bilinear upsampling of the coarse ones) and
  projected by ALIKE's own descriptor head. The fusion with the other branch's global vector is
  a residual on that descriptor (`ResidualFusionHead`, its last layer zero at the start), so an
  untrained head leaves the pretrained descriptor as it is. Each input is first standardised
  over its own pixels (`standardise`): a gain or contrast change of a sensor or exposure, or the
  synthetic camera's lower contrast, does not reach the features.
"""
from __future__ import annotations

import dataclasses
import math

import torch
import torch.nn as nn
import torch.nn.functional as F


@dataclasses.dataclass(frozen=True)
class NetConfig:
    """Depth and width of one branch; `paper` is the paper's (ResNet34, 512-d global)."""

    name: str
    blocks: tuple[int, int, int, int]
    widths: tuple[int, int, int, int]
    stem: int
    head: int
    dec: int = 64
    dim: int = 64
    # CPU shaping (issue 26), defaults as the paper's branch: the stem's kernel (7: 7x7 stride 2
    # and 3x3 max pooling; 4: one 4x4 stride-4 patch convolution, no pooling) and the fusion
    # head's depth (3: local+global, c2, c3; 2: local+global, c3).
    stem_k: int = 7
    head_depth: int = 3
    # False: no 3x3 smoothing convolution at stride 4 (the upsampled path plus the lateral 1x1
    # only), the decoder's costliest layer on a CPU.
    smooth4: bool = True
    # The first `sep_stages` encoder stages of depthwise-separable blocks ([`SepBlock`]): tract
    # runs a 3x3 convolution of few channels through an im2col gather that costs as much as the
    # products; a depthwise 3x3 and a 1x1 need none (issue 26).
    sep_stages: int = 0


CONFIGS = {
    "paper": NetConfig("paper", (3, 4, 6, 3), (64, 128, 256, 512), 64, 256, 64),
    "small": NetConfig("small", (2, 2, 2, 2), (32, 64, 128, 256), 32, 128, 48),
    "tiny": NetConfig("tiny", (1, 1, 1, 1), (24, 48, 96, 192), 24, 96, 32),
    "micro": NetConfig("micro", (1, 1, 1, 1), (16, 32, 64, 128), 16, 64, 24),
    # micro shaped for one CPU core (issue 26): a 4x4 patch stem, no 3x3 convolution at stride 4
    # in the decoder, a two-layer head (0.217 GMAC against micro's 0.329).
    "micro-cpu": NetConfig("micro-cpu", (1, 1, 1, 1), (16, 32, 64, 128), 16, 64, 24, stem_k=4, head_depth=2,
                           smooth4=False),
    # micro-cpu with depthwise-separable encoder blocks (issue 26: no im2col gather in tract);
    # `-h32` also halves the fusion head's hidden width.
    "micro-sep": NetConfig("micro-sep", (1, 1, 1, 1), (16, 32, 64, 128), 16, 64, 24, stem_k=4, head_depth=2,
                           smooth4=False, sep_stages=4),
    "micro-sep-h32": NetConfig("micro-sep-h32", (1, 1, 1, 1), (16, 32, 64, 128), 16, 32, 24, stem_k=4,
                               head_depth=2, smooth4=False, sep_stages=4),
    # ALIKE's widths per scale (c1..c4) and descriptor width; `dim` is the core's C = 64 for all.
    "alike-t": NetConfig("alike-t", (1, 1, 1, 1), (8, 16, 32, 64), 0, 64, 64),
    "alike-s": NetConfig("alike-s", (1, 1, 1, 1), (8, 16, 48, 96), 0, 64, 96),
    "alike-n": NetConfig("alike-n", (1, 1, 1, 1), (16, 32, 64, 128), 0, 64, 128),
}


def is_alike(cfg: NetConfig) -> bool:
    return cfg.name.startswith("alike")


class BasicBlock(nn.Module):
    """ResNet basic block (two 3x3 convolutions with batch norm and a residual)."""

    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.b1 = nn.BatchNorm2d(cout)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.b2 = nn.BatchNorm2d(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x):
        y = F.relu(self.b1(self.c1(x)))
        return self.residual(x, self.b2(self.c2(y)))

    def residual(self, x, y):
        """`relu(y + x)`, `x` through the 1x1 projection when the shape changes."""
        return F.relu(y + (x if self.down is None else self.down(x)))


class SepBlock(BasicBlock):
    """`BasicBlock` with each 3x3 convolution a depthwise 3x3 (`d1`, `d2`) and a pointwise 1x1
    (`c1`, `c2`); the batch norms and the residual are the basic block's."""

    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__(cin, cout, stride)
        self.d1 = nn.Conv2d(cin, cin, 3, stride, 1, groups=cin, bias=False)
        self.c1 = nn.Conv2d(cin, cout, 1, bias=False)
        self.d2 = nn.Conv2d(cout, cout, 3, 1, 1, groups=cout, bias=False)
        self.c2 = nn.Conv2d(cout, cout, 1, bias=False)

    def forward(self, x):
        y = F.relu(self.b1(self.c1(self.d1(x))))
        return self.residual(x, self.b2(self.c2(self.d2(y))))


def conv_bn_relu(cin: int, cout: int, k: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, 1, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class Branch(nn.Module):
    """One modality: encoder (stride 4..32), decoder to stride 4, global vector."""

    def __init__(self, cfg: NetConfig):
        super().__init__()
        w = cfg.widths
        if cfg.stem_k == 4:
            self.stem = nn.Sequential(
                nn.Conv2d(1, cfg.stem, 4, 4, 0, bias=False), nn.BatchNorm2d(cfg.stem), nn.ReLU(inplace=True)
            )
        else:
            self.stem = nn.Sequential(
                nn.Conv2d(1, cfg.stem, cfg.stem_k, 2, cfg.stem_k // 2, bias=False),
                nn.BatchNorm2d(cfg.stem),
                nn.ReLU(inplace=True),
                nn.MaxPool2d(3, 2, 1),
            )
        layers, cin = [], cfg.stem
        for i, (n, cout) in enumerate(zip(cfg.blocks, w)):
            stride = 1 if i == 0 else 2
            block = SepBlock if i < cfg.sep_stages else BasicBlock
            blocks = [block(cin, cout, stride)] + [block(cout, cout, 1) for _ in range(n - 1)]
            layers.append(nn.Sequential(*blocks))
            cin = cout
        self.layers = nn.ModuleList(layers)
        d = cfg.dec
        self.lat = nn.ModuleList([nn.Conv2d(c, d, 1) for c in w])
        self.smooth = nn.ModuleList([conv_bn_relu(d, d) for _ in range(3)])
        if not cfg.smooth4:
            self.smooth[0] = nn.ReLU()

    def forward(self, x):
        feats = []
        x = self.stem(x)
        for layer in self.layers:
            x = layer(x)
            feats.append(x)
        glob = feats[-1].mean(dim=(2, 3))
        y = self.lat[3](feats[3])
        for i in (2, 1, 0):
            # x2 exactly at the shipped shapes (160 x 512 and 64 x 1024 are multiples of 32).
            y = F.interpolate(y, scale_factor=2.0, mode="bilinear", align_corners=False)
            y = self.smooth[i](y + self.lat[i](feats[i]))
        return y, glob


class FusionHead(nn.Module):
    """`relu(conv1x1([local, global]))` as `conv(local) + linear(global)`, then 1x1 convs, L2."""

    def __init__(self, cfg: NetConfig):
        super().__init__()
        self.local = nn.Conv2d(cfg.dec, cfg.head, 1)
        self.glob = nn.Linear(cfg.widths[-1], cfg.head, bias=False)
        self.c2 = nn.Conv2d(cfg.head, cfg.dim, 1) if cfg.head_depth == 3 else None
        self.c3 = nn.Conv2d(cfg.dim if cfg.head_depth == 3 else cfg.head, cfg.dim, 1)

    def forward(self, local, other_global):
        y = F.relu(self.local(local) + self.glob(other_global)[:, :, None, None])
        if self.c2 is not None:
            y = F.relu(self.c2(y))
        y = self.c3(y)
        return y / torch.sqrt((y * y).sum(dim=1, keepdim=True) + 1e-12)


def standardise(x: torch.Tensor) -> torch.Tensor:
    """Per image: `0.45 + 0.25 (x - mean) / std`, ALIKE's input range (0..1 photographs)."""
    m = x.mean(dim=(2, 3), keepdim=True)
    v = ((x - m) * (x - m)).mean(dim=(2, 3), keepdim=True)
    return 0.45 + 0.25 * (x - m) / torch.sqrt(v + 1e-6)


class ConvBlock(nn.Module):
    """ALIKE's `block1`: two 3x3 convolutions with batch norm and ReLU."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, 1, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)

    def forward(self, x):
        return F.relu(self.bn2(self.conv2(F.relu(self.bn1(self.conv1(x))))))


class ResBlock(nn.Module):
    """ALIKE's residual block: two 3x3 conv + BN, a 1x1 `downsample` (with bias) on the skip."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, 1, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = nn.Conv2d(cin, cout, 1)

    def forward(self, x):
        y = self.bn2(self.conv2(F.relu(self.bn1(self.conv1(x)))))
        return F.relu(y + self.downsample(x))


class AlikeBranch(nn.Module):
    """ALIKE's encoder on one channel, its four scales merged at stride 4 (module doc).

    Parameter names follow ALIKE's files (`block1..4`, `conv1..4`, `convhead2`), so
    `load_alike` copies them one to one (the first convolution summed over RGB)."""

    def __init__(self, cfg: NetConfig):
        super().__init__()
        c1, c2, c3, c4 = cfg.widths
        d = cfg.dec
        self.block1 = ConvBlock(1, c1)
        self.block2 = ResBlock(c1, c2)
        self.block3 = ResBlock(c2, c3)
        self.block4 = ResBlock(c3, c4)
        self.conv1 = nn.Conv2d(c1, d // 4, 1, bias=False)
        self.conv2 = nn.Conv2d(c2, d // 4, 1, bias=False)
        self.conv3 = nn.Conv2d(c3, d // 4, 1, bias=False)
        self.conv4 = nn.Conv2d(c4, d // 4, 1, bias=False)
        self.convhead2 = nn.Conv2d(d, d, 1, bias=False)

    def forward(self, x):
        x1 = self.block1(x)
        x2 = self.block2(F.max_pool2d(x1, 2, 2))
        x3 = self.block3(F.max_pool2d(x2, 4, 4))
        x4 = self.block4(F.max_pool2d(x3, 4, 4))
        glob = x4.mean(dim=(2, 3))
        y1 = F.avg_pool2d(F.relu(self.conv1(x1)), 4, 4)
        y2 = F.avg_pool2d(F.relu(self.conv2(x2)), 2, 2)
        y3 = F.interpolate(F.relu(self.conv3(x3)), scale_factor=2.0, mode="bilinear", align_corners=False)
        y4 = F.interpolate(F.relu(self.conv4(x4)), scale_factor=8.0, mode="bilinear", align_corners=False)
        return self.convhead2(torch.cat([y1, y2, y3, y4], dim=1)), glob


class ResidualFusionHead(nn.Module):
    """`d + W3 relu(W2 relu(W1 d + V g))`, then L2 and a 1x1 projection to `dim`.

    `W3` starts at zero, so the untrained head passes the branch's descriptor `d` through."""

    def __init__(self, cfg: NetConfig):
        super().__init__()
        d = cfg.dec
        self.local = nn.Conv2d(d, cfg.head, 1)
        self.glob = nn.Linear(cfg.widths[-1], cfg.head, bias=False)
        self.c2 = nn.Conv2d(cfg.head, cfg.head, 1)
        self.c3 = nn.Conv2d(cfg.head, d, 1)
        nn.init.zeros_(self.c3.weight)
        nn.init.zeros_(self.c3.bias)
        self.out = None if d == cfg.dim else nn.Conv2d(d, cfg.dim, 1, bias=False)

    def forward(self, local, other_global):
        y = self.local(local) + self.glob(other_global)[:, :, None, None]
        y = local + self.c3(F.relu(self.c2(F.relu(y))))
        if self.out is not None:
            y = self.out(y)
        return y / torch.sqrt((y * y).sum(dim=1, keepdim=True) + 1e-12)


def load_alike(branch: AlikeBranch, path: str) -> int:
    """Copies ALIKE's weights (`alike-*.pth`) into `branch`; returns the tensors copied.

    The first convolution's RGB weights are summed to one channel (a grey input `x` as
    `R = G = B = x`); `convhead2`'s last output (the keypoint score) is dropped."""
    sd = torch.load(path, map_location="cpu", weights_only=True)
    own = branch.state_dict()
    n = 0
    for k, v in sd.items():
        if k == "block1.conv1.weight":
            v = v.sum(dim=1, keepdim=True)
        elif k == "convhead2.weight":
            v = v[:-1]
        if k not in own:
            continue
        if own[k].shape != v.shape:
            raise ValueError(f"{path}: {k} has shape {tuple(v.shape)}, the branch {tuple(own[k].shape)}")
        own[k] = v.clone()
        n += 1
    branch.load_state_dict(own)
    return n


class FeatureNet(nn.Module):
    """Camera crop and reflectance map -> dense 64-d descriptor maps at stride 4."""

    STRIDE = 4

    def __init__(self, cfg: NetConfig):
        super().__init__()
        self.cfg = cfg
        alike = is_alike(cfg)
        make_branch = AlikeBranch if alike else Branch
        make_head = ResidualFusionHead if alike else FusionHead
        self.cam = make_branch(cfg)
        self.refl = make_branch(cfg)
        self.cam_head = make_head(cfg)
        self.refl_head = make_head(cfg)

    def forward(self, camera, reflectance):
        if is_alike(self.cfg):
            camera, reflectance = standardise(camera), standardise(reflectance)
        else:
            camera, reflectance = camera * (1.0 / 255.0), reflectance * (1.0 / 255.0)
        c, gc = self.cam(camera)
        r, gr = self.refl(reflectance)
        return self.cam_head(c, gr), self.refl_head(r, gc)


def sample_descriptors(dense: torch.Tensor, px: torch.Tensor, stride: int) -> torch.Tensor:
    """Bilinear, L2-normalised descriptors at input pixels, as the core's `sample_descriptors`.

    `dense` B x C x Hf x Wf, `px` B x N x 2 (u, v) input pixels. Feature position
    `x = (u + 0.5) / s - 0.5` clamped to the map: `grid_sample` with `align_corners=False`,
    `padding_mode="border"` and `g = 2 (u + 0.5) / (s Wf) - 1` is exactly that.
    """
    _, _, hf, wf = dense.shape
    gx = 2.0 * (px[..., 0] + 0.5) / (stride * wf) - 1.0
    gy = 2.0 * (px[..., 1] + 0.5) / (stride * hf) - 1.0
    grid = torch.stack([gx, gy], dim=-1)[:, :, None, :]
    d = F.grid_sample(dense, grid, mode="bilinear", padding_mode="border", align_corners=False)
    d = d[..., 0].transpose(1, 2)
    n2 = (d * d).sum(-1, keepdim=True)
    return torch.where(n2 > 0, d / torch.sqrt(n2.clamp_min(1e-30)), d)


class ViewHead(nn.Module):
    """`v = w . d_r + b`: the logit that a LiDAR edge pixel's point lies in the camera's view.

    Summed over map columns it gives the azimuth window the camera sees
    (`eepnet_core::frontend::window`); the core reads it as `C + 1` floats (`w`, then `b`)."""

    def __init__(self, dim: int = 64):
        super().__init__()
        self.lin = nn.Linear(dim, 1)

    def forward(self, d_r):
        return self.lin(d_r)[..., 0]

    def flat_weights(self) -> torch.Tensor:
        return torch.cat([self.lin.weight.reshape(-1), self.lin.bias]).detach().float()


class MatchingLayer(nn.Module):
    """LightGlue's assignment as `eepnet_core::matching` computes it, one projection per side.

    `m_k = (W_k d_k + b_k) / C^(1/4)`, `S = m_r m_c^T`, `z_k = w_zk . d_k + b_zk`,
    `log P = log_softmax_j S + log_softmax_i S + logsigmoid(z_r) + logsigmoid(z_c)`.
    """

    def __init__(self, dim: int = 64):
        super().__init__()
        self.dim = dim
        self.proj_r = nn.Linear(dim, dim)
        self.proj_c = nn.Linear(dim, dim)
        self.z_r = nn.Linear(dim, 1)
        self.z_c = nn.Linear(dim, 1)

    def log_assignment(self, d_r, d_c):
        """`d_r` B x Nr x C, `d_c` B x Nc x C -> (log P B x Nr x Nc, z_r B x Nr, z_c B x Nc)."""
        s = self.dim ** 0.25
        m_r = self.proj_r(d_r) / s
        m_c = self.proj_c(d_c) / s
        sim = m_r @ m_c.transpose(1, 2)
        z_r = self.z_r(d_r)[..., 0]
        z_c = self.z_c(d_c)[..., 0]
        logp = (
            F.log_softmax(sim, dim=2)
            + F.log_softmax(sim, dim=1)
            + F.logsigmoid(z_r)[:, :, None]
            + F.logsigmoid(z_c)[:, None, :]
        )
        return logp, z_r, z_c

    @torch.no_grad()
    def matches(self, d_r, d_c, threshold: float = 0.0):
        """Mutual argmax of log P (lowest index on ties), score exp(log P) > threshold.

        One sample (`d_r` Nr x C, `d_c` Nc x C) -> list of (i, j, score)."""
        logp, _, _ = self.log_assignment(d_r[None], d_c[None])
        logp = logp[0]
        j_of_i = logp.argmax(dim=1)
        i_of_j = logp.argmax(dim=0)
        out = []
        for i in range(logp.shape[0]):
            j = int(j_of_i[i])
            if int(i_of_j[j]) == i:
                sc = float(torch.exp(logp[i, j]))
                if sc > threshold:
                    out.append((i, j, sc))
        return out

    def flat_weights(self) -> torch.Tensor:
        """The core's layout: `[W_r, b_r, w_zr, b_zr, W_c, b_c, w_zc, b_zc]` (rows `out x in`)."""
        parts = []
        for p, z in ((self.proj_r, self.z_r), (self.proj_c, self.z_c)):
            parts += [p.weight.reshape(-1), p.bias, z.weight.reshape(-1), z.bias]
        return torch.cat(parts).detach().float()

    def load_flat(self, w: torch.Tensor) -> None:
        c = self.dim
        off = 0
        with torch.no_grad():
            for p, z in ((self.proj_r, self.z_r), (self.proj_c, self.z_c)):
                p.weight.copy_(w[off : off + c * c].reshape(c, c)); off += c * c
                p.bias.copy_(w[off : off + c]); off += c
                z.weight.copy_(w[off : off + c].reshape(1, c)); off += c
                z.bias.copy_(w[off : off + 1]); off += 1


def count_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


def gflops_estimate(cfg: NetConfig) -> float:
    """Multiply-adds of one forward pass at the shipped shapes, in GMAC (via a hook count)."""
    net = FeatureNet(cfg).eval()
    total = [0]

    def hook(mod, inp, out):
        if isinstance(mod, nn.Conv2d):
            k = mod.kernel_size[0] * mod.kernel_size[1] * mod.in_channels // mod.groups
            total[0] += out.numel() * k
        elif isinstance(mod, nn.Linear):
            total[0] += out.numel() * mod.in_features

    hs = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    with torch.no_grad():
        net(torch.zeros(1, 1, 160, 512), torch.zeros(1, 1, 64, 1024))
    for h in hs:
        h.remove()
    return total[0] / 1e9
