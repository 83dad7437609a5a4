"""The paper's losses (section 3.4, NOTES.md): L = L_P + L_sigma.

`L_P = -mean log P_ij` over ground-truth pairs; `L_sigma` = binary cross-entropy of each side's
matchability `sigmoid(z)` against "has a ground-truth pair". Padded entries are masked out.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .model import MatchingLayer

NEG = -1e4


def masked_log_assignment(layer: MatchingLayer, d_r, d_c, mask_r, mask_c):
    """`MatchingLayer.log_assignment` with padded rows and columns excluded from the softmaxes."""
    s = layer.dim ** 0.25
    sim = (layer.proj_r(d_r) / s) @ (layer.proj_c(d_c) / s).transpose(1, 2)
    valid = mask_r[:, :, None] & mask_c[:, None, :]
    sim = sim.masked_fill(~valid, NEG)
    z_r = layer.z_r(d_r)[..., 0]
    z_c = layer.z_c(d_c)[..., 0]
    logp = (
        F.log_softmax(sim, dim=2)
        + F.log_softmax(sim, dim=1)
        + F.logsigmoid(z_r)[:, :, None]
        + F.logsigmoid(z_c)[:, None, :]
    )
    return logp, z_r, z_c


def view_loss(view_logits, batch) -> torch.Tensor:
    """BCE of the view head against "the point lies in the crop" over the view set."""
    m = batch["mask_v"]
    bce = F.binary_cross_entropy_with_logits(view_logits, batch["view"], reduction="none")
    return bce[m].mean() if m.any() else view_logits.sum() * 0


@torch.no_grad()
def true_partner_ranks(layer: MatchingLayer, d_r, d_c, batch) -> torch.Tensor:
    """Rank (0 = best) of each labelled LiDAR edge's true camera partner among the sample's
    camera edges by the matching layer's score `S` (the leading indicator of the issue)."""
    mask_r, mask_c, labels = batch["mask_r"], batch["mask_c"], batch["labels"]
    s = layer.dim ** 0.25
    sim = (layer.proj_r(d_r) / s) @ (layer.proj_c(d_c) / s).transpose(1, 2)
    sim = sim.masked_fill(~mask_c[:, None, :], -1e9)
    pos = (labels >= 0) & mask_r
    b_idx, r_idx = torch.nonzero(pos, as_tuple=True)
    true = sim[b_idx, r_idx, labels[pos]]
    return (sim[b_idx, r_idx] > true[:, None]).sum(dim=1)


def losses(layer: MatchingLayer, d_r, d_c, batch) -> dict[str, torch.Tensor]:
    """Loss terms and match statistics of one batch."""
    mask_r, mask_c, labels = batch["mask_r"], batch["mask_c"], batch["labels"]
    logp, z_r, z_c = masked_log_assignment(layer, d_r, d_c, mask_r, mask_c)
    pos = labels >= 0
    b_idx, r_idx = torch.nonzero(pos, as_tuple=True)
    c_idx = labels[pos]
    l_p = -logp[b_idx, r_idx, c_idx].mean() if len(b_idx) else logp.sum() * 0
    t_r = pos.float()
    t_c = torch.zeros_like(mask_c, dtype=torch.float32)
    t_c[b_idx, c_idx] = 1.0
    bce_r = F.binary_cross_entropy_with_logits(z_r, t_r, reduction="none")[mask_r].mean()
    bce_c = F.binary_cross_entropy_with_logits(z_c, t_c, reduction="none")[mask_c].mean()
    with torch.no_grad():
        lp = logp.masked_fill(~(mask_r[:, :, None] & mask_c[:, None, :]), -1e9)
        j_of_i = lp.argmax(2)
        i_of_j = lp.argmax(1)
        ar = torch.arange(lp.shape[1])[None].expand_as(j_of_i)
        mutual = (torch.gather(i_of_j, 1, j_of_i) == ar) & mask_r
        correct = mutual & (j_of_i == labels)
        n_mut = mutual.sum().clamp_min(1)
    return {
        "loss": l_p + bce_r + bce_c,
        "l_p": l_p.detach(),
        "l_sigma": (bce_r + bce_c).detach(),
        "precision": correct.sum() / n_mut,
        "recall": correct.sum() / pos.sum().clamp_min(1),
        "matches": mutual.sum(dim=1).float().mean(),
        "true_matches": correct.sum(dim=1).float().mean(),
    }
