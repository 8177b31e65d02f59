"""The paper's losses: Huber on corners and dimensions (pose) and the triplet loss.

Huber with δ = 0.01 is taken as smooth-L1 with beta = δ (0.5·x²/δ for |x| < δ,
else |x| − δ/2), i.e. the Huber loss divided by δ: the same minimiser, with
gradients of unit size for large errors.
"""

import torch
import torch.nn.functional as F

from . import AGNOSTIC

DELTA = 0.01


def pose_loss(pred, corners, dims, cat, alpha=1.0, delta=DELTA):
    """Mean over the batch of Σ corners Huber + α·Σ dims Huber, for the GT
    category's head (when the category is known, cat ≥ 0) plus the agnostic head.

    pred [B, 13, 19]; corners [B, 16] (u/S, v/S); dims [B, 3]; cat [B] int.
    """
    target = torch.cat([corners, dims], 1)

    def head_loss(p):
        e = F.smooth_l1_loss(p, target, beta=delta, reduction="none")
        return e[:, :16].sum(1) + alpha * e[:, 16:].sum(1)

    loss = head_loss(pred[:, AGNOSTIC])
    known = cat >= 0
    spec = pred[torch.arange(len(cat)), cat.clamp(min=0)]
    loss = loss + torch.where(known, head_loss(spec), torch.zeros_like(loss))
    return loss.mean()


def triplet_loss(anchor, positive, negative, margin=1.0):
    """Mean of max(0, ‖a − p‖ − ‖a − n‖ + margin), Euclidean distances."""
    sp = (anchor - positive).norm(dim=1)
    sn = (anchor - negative).norm(dim=1)
    return torch.clamp(sp - sn + margin, min=0).mean()


def batch_triplet_loss(anchor, positive, depth, allowed, margin=1.0, hardest=False):
    """The triplet loss against every depth descriptor of the batch that may serve as a
    negative (``allowed[i, j]``: depth j shows another model of anchor i's category), the
    mean over those pairs. One fixed negative per crop is seen again every epoch; the
    batch adds other models, and other poses, at no extra network cost.

    ``hardest``: only each anchor's worst negative counts (batch-hard mining, Hermans et al.
    2017), the mean over the anchors that have one: the mean over all pairs is dominated by
    the many easy ones, while retrieval within a category fails on the nearest wrong model.

    anchor, positive [B, D]; depth [M, D]; allowed [B, M] 0/1.
    """
    sp = (anchor - positive).norm(dim=1, keepdim=True)
    sn = torch.cdist(anchor, depth)
    h = torch.clamp(sp - sn + margin, min=0) * allowed
    if hardest:
        has = (allowed.sum(dim=1) > 0).float()
        return (h.max(dim=1).values * has).sum() / has.sum().clamp(min=1)
    return h.sum() / allowed.sum().clamp(min=1)
