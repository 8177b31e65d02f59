import torch

from tools.train import AGNOSTIC
from tools.train.losses import batch_triplet_loss, pose_loss, triplet_loss


def huber(x, d=0.01):
    x = abs(x)
    return 0.5 * x * x / d if x < d else x - 0.5 * d


def test_pose_loss_matches_hand_computation():
    pred = torch.zeros(2, 13, 19)
    corners = torch.zeros(2, 16)
    dims = torch.zeros(2, 3)
    corners[0, 0] = 0.1  # large error → linear part: 0.1 − 0.005
    corners[0, 5] = 0.004  # small error → quadratic: 0.5·0.004²/0.01
    dims[0, 1] = 0.02
    pred[1, 3, 2] = -0.5  # category 3's head of sample 1 (counts)
    pred[1, 7, 2] = 9.0  # another category's head (must not count)
    pred[1, AGNOSTIC, 17] = 0.006
    cat = torch.tensor([0, 3])
    per0 = 2 * (huber(0.1) + huber(0.004) + huber(0.02))  # specific + agnostic heads
    per1 = huber(0.5) + huber(0.006)
    got = pose_loss(pred, corners, dims, cat).item()
    assert abs(got - (per0 + per1) / 2) < 1e-6


def test_pose_loss_alpha_and_unknown_category():
    pred = torch.zeros(1, 13, 19)
    pred[0, 0, 16] = 0.2  # dims error on head 0 only
    pred[0, AGNOSTIC, 16] = 0.2
    z = torch.zeros(1, 16), torch.zeros(1, 3)
    known = pose_loss(pred, *z, torch.tensor([0]), alpha=0.5).item()
    assert abs(known - 2 * 0.5 * huber(0.2)) < 1e-6
    unknown = pose_loss(pred, *z, torch.tensor([-1]), alpha=1.0).item()
    assert abs(unknown - huber(0.2)) < 1e-6


def test_triplet_loss_matches_hand_computation():
    a = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    p = torch.tensor([[3.0, 4.0], [1.0, 0.0]])  # s+ = 5, 1
    n = torch.tensor([[0.0, 2.0], [0.0, 3.0]])  # s− = 2, 3
    # max(0, 5 − 2 + 1) = 4, max(0, 1 − 3 + 1) = 0 → mean 2
    assert abs(triplet_loss(a, p, n).item() - 2.0) < 1e-6
    assert abs(triplet_loss(a, p, n, margin=3.0).item() - (6 + 1) / 2) < 1e-6


def test_batch_triplet_loss_counts_only_allowed_pairs():
    a = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    p = torch.tensor([[1.0, 0.0], [0.0, 2.0]])  # s+ = 1, 2
    d = torch.tensor([[0.0, 1.5], [3.0, 0.0], [0.0, 0.5]])  # s− = 1.5, 3, 0.5 for both
    same = torch.tensor([[True, True, False], [False, True, True]])
    # anchor 0: max(0, 1 − 1.5 + 1) = 0.5, max(0, 1 − 3 + 1) = 0
    # anchor 1: max(0, 2 − 3 + 1) = 0, max(0, 2 − 0.5 + 1) = 2.5 → (0.5 + 2.5) / 4
    assert abs(batch_triplet_loss(a, p, d, same.float()).item() - 0.75) < 1e-6
    assert batch_triplet_loss(a, p, d, torch.zeros(2, 3)).item() == 0.0


def test_batch_hard_takes_each_anchors_worst_negative():
    a = torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    p = torch.tensor([[1.0, 0.0], [0.0, 2.0], [1.0, 0.0]])  # s+ = 1, 2, 1
    d = torch.tensor([[0.0, 1.5], [3.0, 0.0], [0.0, 0.5]])  # s− = 1.5, 3, 0.5
    allowed = torch.tensor([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    # anchor 0: worst of 0.5, 0 → 0.5; anchor 1: worst of 0, 2.5 → 2.5; anchor 2 has no
    # negative and does not count: (0.5 + 2.5) / 2
    got = batch_triplet_loss(a, p, d, allowed, hardest=True).item()
    assert abs(got - 1.5) < 1e-6
    assert batch_triplet_loss(a, p, d, torch.zeros(3, 3), hardest=True).item() == 0.0


def test_category_batches_keep_every_sample_once_and_few_categories_a_batch():
    import numpy as np

    from tools.train.train import _batch_order

    cat = np.repeat(np.arange(10), 40)  # 10 categories × 40 crops
    rng = np.random.default_rng(0)
    order = _batch_order(cat, 20, 2, rng)
    assert sorted(order.tolist()) == list(range(400))
    per_batch = [len(set(cat[order[i : i + 20]].tolist())) for i in range(0, 400, 20)]
    assert max(per_batch) == 2  # runs of 10 of one category, two a batch
    assert sorted(_batch_order(cat, 20, 0, rng).tolist()) == list(range(400))
    assert np.mean([len(set(cat[o].tolist())) for o in np.split(_batch_order(cat, 20, 0, rng), 20)]) > 5
