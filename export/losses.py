"""Part-HOE training losses, as the reference computes them (paper eqs. 2-7; docs/training.md, section Losses).

Per batch, with p_hat = softmax of the orientation logits [B,72], y = circular Gaussian label [B,72],
c = confidence [B,1], H = heatmaps [B,23,64,48]:

- L_2d   = joint-heatmap MSE with target weights: each joint's map (pred and target) times its weight, MSE
           as a mean over B*64*48, summed over joints / 23. No 0.5 factor (HRNet and MEBOW have one).
- hints  = a Bernoulli(0.5) mask per sample; hinted samples get c_b = c, the others c_b = 1.
- p'     = c_b * p_hat + (1 - c_b) * y (DeVries & Taylor's "learning confidence": a sample can ask for a
           hint, at the price of the penalty below).
- L_hoe  = MSE(p', y), mean over B*72.
- L_conf = mean over all samples of -log c, with c clamped to [1e-12, 1 - 1e-12].
- lambda follows the budget rule (budget 0.4): before the loss is formed, lambda /= 1.01 if L_conf < 0.4,
           else lambda /= 0.99; it starts at 1e-5. Its state is saved in checkpoints (the reference forgets it).
- L      = L_hoe + L_2d + lambda * L_conf (the code's sign; the paper's eq. 7 prints a minus, which would
           reward low confidence and cannot be what was trained).

Option ``hoe_loss="ce"`` replaces L_hoe by DeVries & Taylor's original hinted loss, the cross-entropy
-sum_k y_k log p'_k (mean over the batch) against the same soft label. It is not the reference. Through a
72-way softmax the MSE's gradient on the logits is about p_k * (p_k - y_k) / 72, thousands of times smaller
than the cross-entropy's p_k - y_k. With PyTorch's default init that made the reference loss look hopeless
from scratch. With the sin-cos position start (export.model.init_for_scratch_training), the reference MSE
learns the synthetic proof set, and better than the cross-entropy does after the same steps (measured:
bench/README.md, section Training). The cross-entropy stays an option, with ``heatmap_weight`` about 1000 to
keep L_2d on its scale.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from runtime.contract import NUM_BINS

HOE_SIGMA = 4.0  # bins (20 degrees)
CONF_CLAMP = 1e-12
LAMBDA_START = 1e-5
LAMBDA_BUDGET = 0.4


def gaussian_kernel(sigma: float = HOE_SIGMA) -> np.ndarray:
    """scipy.signal.windows.gaussian(6*int(sigma)+1, sigma): exp(-n^2 / (2 sigma^2)), peak 1, centred."""
    half = 3 * int(sigma)
    n = np.arange(-half, half + 1, dtype=np.float64)
    return np.exp(-0.5 * (n / sigma) ** 2)


def orientation_label(label_bin: int, num_bins: int = NUM_BINS, sigma: float = HOE_SIGMA) -> np.ndarray:
    """The reference's circular Gaussian label: the kernel wrapped mod num_bins around the bin, sum 1.

    For sigma 4 (25 taps): peak ~0.09991, +-1 bin ~0.09683, +-12 bins ~0.00111, 0 beyond +-12.
    """
    kernel = gaussian_kernel(sigma)
    half = len(kernel) // 2
    out = np.zeros(num_bins, dtype=np.float64)
    idx = (int(label_bin) + np.arange(-half, half + 1)) % num_bins
    np.add.at(out, idx, kernel)  # add.at: a kernel wider than the circle would overlap itself
    return (out / out.sum()).astype(np.float32)


def joints_mse_loss(pred: torch.Tensor, target: torch.Tensor, target_weight: torch.Tensor) -> torch.Tensor:
    """JointsMSELoss(use_target_weight=True) without HRNet's 0.5: mean_j [ mean_{B,H,W} ((pred-target)*w_j)^2 ].

    pred, target [B, J, H, W]; target_weight [B, J] or [B, J, 1]. Every joint has B*H*W terms, so the mean
    of the per-joint means equals the mean over all elements.
    """
    w = target_weight.reshape(target_weight.shape[0], target_weight.shape[1], 1, 1).to(torch.float32)
    diff = (pred.to(torch.float32) - target.to(torch.float32)) * w
    return diff.pow(2).mean()


def sample_hint_mask(batch: int, device=None, generator: torch.Generator | None = None) -> torch.Tensor:
    """[B, 1] float mask, 1 = this sample gets the hint. The reference draws b ~ Bernoulli(u), u ~ U(0,1),
    which is Bernoulli(0.5) marginally; this draws Bernoulli(0.5) directly."""
    probs = torch.full((batch, 1), 0.5, device=device)
    return torch.bernoulli(probs, generator=generator)


def hinted_prediction(p_hat: torch.Tensor, label: torch.Tensor, conf: torch.Tensor,
                      hint_mask: torch.Tensor) -> torch.Tensor:
    """p' = c_b * p_hat + (1 - c_b) * y with c_b = c on hinted samples and 1 elsewhere. conf [B,1], clamped."""
    c = conf.to(torch.float32).reshape(-1, 1).clamp(CONF_CLAMP, 1.0 - CONF_CLAMP)
    m = hint_mask.to(torch.float32).reshape(-1, 1)
    c_b = c * m + (1.0 - m)
    return p_hat * c_b + label * (1.0 - c_b)


def hoe_mse_loss(p_prime: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Elementwise MSE, mean over B*72 (the reference's HoeMSELoss with its unused arguments dropped)."""
    return (p_prime - label).pow(2).mean()


def hoe_ce_loss(p_prime: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """-sum_k y_k log p'_k, mean over the batch (p' clamped at 1e-12 where the label is 0 anyway)."""
    return -(label * torch.log(p_prime.clamp_min(1e-12))).sum(dim=1).mean()


HOE_LOSSES = ("mse", "ce")


def confidence_penalty(conf: torch.Tensor) -> torch.Tensor:
    """mean over all samples of -log c, c clamped to [1e-12, 1 - 1e-12]."""
    c = conf.to(torch.float32).clamp(CONF_CLAMP, 1.0 - CONF_CLAMP)
    return -torch.log(c).mean()


@dataclass
class LambdaBudget:
    """The budget rule for the confidence-penalty weight; ``state_dict`` goes into checkpoints.

    Raising lambda when the penalty is over budget pushes confidence up; lowering it when under budget lets
    the model ask for hints. The net effect keeps mean(-log c) near the budget.
    """

    value: float = LAMBDA_START
    budget: float = LAMBDA_BUDGET
    down: float = 1.01  # lambda /= down when L_conf < budget
    up: float = 0.99  # lambda /= up when L_conf >= budget

    def update(self, l_conf: float) -> float:
        """Apply the rule for this batch's penalty and return the new lambda (used for this batch's loss)."""
        self.value = self.value / (self.down if float(l_conf) < self.budget else self.up)
        return self.value

    def state_dict(self) -> dict:
        return {"value": self.value, "budget": self.budget, "down": self.down, "up": self.up}

    def load_state_dict(self, state: dict) -> None:
        self.value = float(state["value"])
        self.budget = float(state["budget"])
        self.down = float(state["down"])
        self.up = float(state["up"])


@dataclass
class LossTerms:
    """One batch's loss and its parts (floats are detached copies for logging)."""

    total: torch.Tensor
    l_hoe: float
    l_2d: float
    l_conf: float
    lam: float


def part_hoe_loss(heatmaps: torch.Tensor | None, orientation_logits: torch.Tensor, conf: torch.Tensor,
                  target_heatmaps: torch.Tensor | None, target_weight: torch.Tensor | None,
                  label: torch.Tensor, lam: LambdaBudget, hint_mask: torch.Tensor,
                  hoe_loss: str = "mse", heatmap_weight: float = 1.0) -> LossTerms:
    """L = L_hoe + w * L_2d + lambda * L_conf for one batch; updates ``lam`` first (the reference's order).
    ``hoe_loss``: "mse" (the reference) or "ce" (see the module docstring). ``heatmap_weight`` w is 1 in the
    reference; the logged ``l_2d`` is the unweighted term.

    The softmax is taken in float32 so the loss is the same under autocast. Without heatmaps (a model built
    with_heatmaps=False) L_2d is 0.
    """
    if hoe_loss not in HOE_LOSSES:
        raise ValueError(f"hoe_loss must be one of {HOE_LOSSES}, got {hoe_loss!r}")
    p_hat = torch.softmax(orientation_logits.to(torch.float32), dim=1)
    l_conf = confidence_penalty(conf)
    lam_value = lam.update(float(l_conf.detach()))
    p_prime = hinted_prediction(p_hat, label.to(torch.float32), conf, hint_mask)
    y = label.to(torch.float32)
    l_hoe = hoe_mse_loss(p_prime, y) if hoe_loss == "mse" else hoe_ce_loss(p_prime, y)
    if heatmaps is not None and target_heatmaps is not None:
        l_2d = joints_mse_loss(heatmaps, target_heatmaps, target_weight)
    else:
        l_2d = torch.zeros((), device=l_hoe.device)
    total = l_hoe + heatmap_weight * l_2d + lam_value * l_conf
    return LossTerms(total=total, l_hoe=float(l_hoe.detach()), l_2d=float(l_2d.detach()),
                     l_conf=float(l_conf.detach()), lam=lam_value)

