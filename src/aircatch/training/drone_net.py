"""A small one-stage drone detector network ("Tiny YOLO v3 in spirit").

The paper (Sec. 3.1) uses Tiny YOLO v3 to find the drone that carries the ball.  This network
keeps Tiny YOLO v3's shape -- a plain strided conv-BN-LeakyReLU backbone and detection scales at
strides 16 and 32 joined by an upsampling path -- but is far thinner (1.3 M parameters and
about 0.5 GMAC at 320 x 320, against Tiny YOLO v3's 8.7 M and 2.8 GMAC at 416) so that it trains
from scratch on one CPU thread in about an hour.  A third, stride-8 scale (as YOLOv3's third
scale, Redmon and Farhadi 2018, Sec. 2.3: the stride-16 features upsampled and joined to the
stride-8 backbone stage) serves the small and thin boxes: a drone seen edge-on far away is 3-7 px
tall, and a stride-16 cell centre can lie 8 px from it, farther than its softplus distances
(never negative) can reach with IoU >= 0.5.  Its head is anchor-free (FCOS-style): each cell of a
level predicts

    channel 0     objectness logit (its sigmoid is the detection score)
    channels 1-4  distances (l, t, r, b) from the cell centre to the box sides, in units of the
                  level's stride, through softplus:  d_px = stride * softplus(raw)

The ONNX export returns these raw maps, one per stride, shaped (1, 5, H/s, W/s); decoding and NMS
happen in numpy in :mod:`aircatch.perception.drone_detector`, so the same code is unit-tested
without torch.
"""

from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

STRIDES = (8, 16, 32)
NUM_OUTPUTS = 5  # objectness + l, t, r, b


class ConvBN(nn.Sequential):
    """k x k convolution, batch norm, LeakyReLU(0.1) -- the Tiny YOLO v3 unit."""

    def __init__(self, c_in: int, c_out: int, k: int = 3, s: int = 1) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, k, s, k // 2, bias=False),
            nn.BatchNorm2d(c_out),
            nn.LeakyReLU(0.1, inplace=True),
        )


class ResBlock(nn.Module):
    """Bottleneck residual block: 1x1 reduce, 3x3, plus the input."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.a = ConvBN(c, c // 2, 1)
        self.b = ConvBN(c // 2, c, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.b(self.a(x))


def _stage(c_in: int, c_out: int, n_blocks: int) -> nn.Sequential:
    layers: list[nn.Module] = [ConvBN(c_in, c_out, 3, 2)]
    layers += [ResBlock(c_out) for _ in range(n_blocks)]
    return nn.Sequential(*layers)


class DroneNet(nn.Module):
    """Backbone (5 stride-2 stages) + three-scale neck + anchor-free heads at strides 8, 16, 32.

    Parameters
    ----------
    widths : tuple of 5 ints
        Channels of the stages at strides 2, 4, 8, 16, 32.
    blocks : tuple of 5 ints
        Residual blocks after each stage's strided conv.
    neck : int
        Channels of the neck and the stride-16 and stride-32 heads.
    neck8 : int
        Channels of the stride-8 head (thinner: it runs on 4 times as many cells).
    """

    def __init__(self, widths: tuple[int, ...] = (16, 32, 64, 128, 192),
                 blocks: tuple[int, ...] = (0, 1, 1, 2, 2), neck: int = 96,
                 neck8: int = 64) -> None:
        super().__init__()
        if len(widths) != 5 or len(blocks) != 5:
            raise ValueError("widths and blocks need 5 entries (strides 2 to 32)")
        self.config = {"widths": list(widths), "blocks": list(blocks), "neck": neck,
                       "neck8": neck8}
        c = 3
        stages = []
        for w, n in zip(widths, blocks):
            stages.append(_stage(c, w, n))
            c = w
        self.stages = nn.ModuleList(stages)
        # stride 32 path
        self.lat32 = ConvBN(widths[4], neck, 1)
        self.head32 = nn.Sequential(ConvBN(neck, neck, 3), ConvBN(neck, neck, 3))
        # stride 16 path: upsampled stride-32 features joined to the stride-16 stage
        self.up = ConvBN(neck, neck // 2, 1)
        self.head16 = nn.Sequential(ConvBN(widths[3] + neck // 2, neck, 3), ConvBN(neck, neck, 3))
        # stride 8 path: upsampled stride-16 head features joined to the stride-8 stage
        self.up8 = ConvBN(neck, neck8 // 2, 1)
        self.head8 = nn.Sequential(ConvBN(widths[2] + neck8 // 2, neck8, 3),
                                   ConvBN(neck8, neck8, 3))
        self.out8 = nn.Conv2d(neck8, NUM_OUTPUTS, 1)
        self.out16 = nn.Conv2d(neck, NUM_OUTPUTS, 1)
        self.out32 = nn.Conv2d(neck, NUM_OUTPUTS, 1)
        self._init_bias()

    def _init_bias(self, prior: float = 0.01) -> None:
        # Focal-loss style prior: start with a low objectness everywhere (RetinaNet, Sec. 4.1).
        b = -torch.log(torch.tensor((1.0 - prior) / prior))
        for out in (self.out8, self.out16, self.out32):
            nn.init.normal_(out.weight, std=0.01)
            nn.init.zeros_(out.bias)
            with torch.no_grad():
                out.bias[0] = b
                out.bias[1:] = 1.0  # softplus(1) ~ 1.3 strides: a small initial box

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """x: (B, 3, H, W) float RGB in [0, 1], H and W multiples of 32.

        Returns raw maps (B, 5, H/s, W/s) for s in :data:`STRIDES` (8, 16, 32), in that order.
        """
        feats = []
        for st in self.stages:
            x = st(x)
            feats.append(x)
        c8, c16, c32 = feats[2], feats[3], feats[4]
        p32 = self.lat32(c32)
        h32 = self.head32(p32)
        u = F.interpolate(self.up(p32), scale_factor=2.0, mode="nearest")
        h16 = self.head16(torch.cat([c16, u], dim=1))
        u8 = F.interpolate(self.up8(h16), scale_factor=2.0, mode="nearest")
        h8 = self.head8(torch.cat([c8, u8], dim=1))
        return self.out8(h8), self.out16(h16), self.out32(h32)
