"""The two networks: a configurable ResNet-style backbone, the pose network
(descriptor layer + one 19-output head per category + an agnostic head) and the
depth descriptor network.

Width and depth are configurable because the depth network must embed
≥ 300 images/s on a 2-core CPU (see bench_onnx.py and docs/training.md).
"""

from dataclasses import asdict, dataclass

import torch
from torch import nn

from . import HEAD_OUTPUTS, NUM_HEADS

# Residual blocks per stage for the supported depths (BasicBlock ResNets).
_STAGES = {10: (1, 1, 1, 1), 18: (2, 2, 2, 2), 34: (3, 4, 6, 3)}


@dataclass
class NetConfig:
    input_size: int = 64
    width: int = 16  # channels of the first stage; stages use ×1, ×2, ×4, ×8
    depth: int = 18
    descriptor_dim: int = 128

    def to_dict(self):
        return asdict(self)


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x):
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + (x if self.down is None else self.down(x)))


class Backbone(nn.Module):
    """ResNet stem + 4 stages + global average pool → [N, 8·width].

    For inputs of 64 px or less the stem is a 3×3/2 conv without max-pool
    (ResNet's /4 stem would leave 2×2 maps at the end); larger inputs get the
    usual 7×7/2 conv + max-pool.
    """

    def __init__(self, in_channels, cfg: NetConfig):
        super().__init__()
        if cfg.depth not in _STAGES:
            raise ValueError(f"unsupported depth {cfg.depth}; choose one of {sorted(_STAGES)}")
        w = cfg.width
        if cfg.input_size <= 64:
            stem = [
                nn.Conv2d(in_channels, w, 3, 2, 1, bias=False),
                nn.BatchNorm2d(w),
                nn.ReLU(inplace=True),
            ]
        else:
            stem = [
                nn.Conv2d(in_channels, w, 7, 2, 3, bias=False),
                nn.BatchNorm2d(w),
                nn.ReLU(inplace=True),
                nn.MaxPool2d(3, 2, 1),
            ]
        layers = list(stem)
        cin = w
        for i, n in enumerate(_STAGES[cfg.depth]):
            cout = w * (2**i)
            for j in range(n):
                layers.append(BasicBlock(cin, cout, 2 if (j == 0 and i > 0) else 1))
                cin = cout
        self.features = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.out_channels = cin

    def forward(self, x):
        return torch.flatten(self.pool(self.features(x)), 1)


class PoseNet(nn.Module):
    """RGB crop → (pose [N, 13, 19], descriptor [N, D]).

    The descriptor is the output of the FC layer after the pooled backbone (the
    paper's penultimate layer); the heads read it through a ReLU. Head k < 12
    belongs to CATEGORIES[k], head 12 is category-agnostic; each gives 16 corner
    coordinates (u/S, v/S in corner order) then 3 box dimensions.
    """

    def __init__(self, cfg: NetConfig):
        super().__init__()
        self.cfg = cfg
        self.backbone = Backbone(3, cfg)
        self.descriptor = nn.Linear(self.backbone.out_channels, cfg.descriptor_dim)
        self.heads = nn.Linear(cfg.descriptor_dim, NUM_HEADS * HEAD_OUTPUTS)

    def forward(self, x):
        d = self.descriptor(self.backbone(x))
        pose = self.heads(torch.relu(d)).view(-1, NUM_HEADS, HEAD_OUTPUTS)
        return pose, d


class DepthNet(nn.Module):
    """1-channel encoded depth image → descriptor [N, D]."""

    def __init__(self, cfg: NetConfig):
        super().__init__()
        self.cfg = cfg
        self.backbone = Backbone(1, cfg)
        self.descriptor = nn.Linear(self.backbone.out_channels, cfg.descriptor_dim)

    def forward(self, x):
        return self.descriptor(self.backbone(x))
