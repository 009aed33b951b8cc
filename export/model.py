"""The Part-HOE network (IROS 2024), numerically identical to the official implementation.

A ViTPose-S backbone reads a 256x192 RGB person crop as a 16x12 grid of 16-pixel patches, and one decoder
with three branches reads its last feature map:

    crop [B,3,256,192]
      -> patch_embed.proj  Conv 16x16, stride 16, padding 2         tokens [B,192,384]
      -> + pos_embed[:,1:] + pos_embed[:,:1]  (no cls token: slot 0 is added to every token)
      -> 12 pre-norm blocks (LayerNorm eps 1e-6, exact GELU) -> last_norm = T [B,192,384]
    decoder:
      orientation  mean of T over tokens -> fc_norm (LayerNorm eps 1e-5) -> Linear 72 -> softmax
      confidence   T as [B,384,16,12] -> 2x (Conv k4 s2 p1, BN, ReLU) -> global mean -> Linear 1 -> sigmoid
      heatmaps     T as [B,384,16,12] -> 2x (ConvTranspose k4 s2 p1, BN, ReLU) -> Conv 1x1 -> 23 joints [B,23,64,48]

Module and parameter names reproduce the official state dict key for key (181 entries; docs/model.md,
section State dict), so the released ``parthoe_s.pth`` loads with ``load_state_dict(strict=True)`` (see
export/checkpoint.py). The forward returns ``(heatmaps, orientation_probs, confidence)`` in the official
order. The crop size, bin count and joint count are the ONNX contract's (runtime/contract/model_file.py); the layer by
layer description with the reasons for each detail is docs/model.md.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from runtime.contract import INPUT_HW, NUM_BINS, NUM_JOINTS

PATCH = 16

# Named configurations. "vits" is the official Part-HOE (ViT-Small); "tiny" keeps the same architecture and
# input contract but is small enough to train on a CPU in minutes (used by the synthetic proof and the demo).
CONFIGS: dict[str, dict] = {
    "vits": dict(embed_dim=384, depth=12, num_heads=12, deconv_channels=256, conf_channels=128),
    "tiny": dict(embed_dim=128, depth=4, num_heads=4, deconv_channels=64, conf_channels=64),
}


class DropPath(nn.Module):
    """Stochastic depth: drops the whole residual branch of a sample with probability ``p`` while training."""

    def __init__(self, p: float):
        super().__init__()
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        keep = 1.0 - self.p
        mask = x.new_empty((x.shape[0],) + (1,) * (x.ndim - 1)).bernoulli_(keep)
        return x * mask / keep


class PatchEmbed(nn.Module):
    """16x16 patches with padding 2 (the ViTPose ratio-1 setting): a 256x192 crop gives a 16x12 grid."""

    def __init__(self, embed_dim: int, in_chans: int = 3):
        super().__init__()
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=PATCH, stride=PATCH, padding=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.proj(x)  # [B, C, 16, 12]
        return x.flatten(2).transpose(1, 2)  # [B, 192, C], row-major tokens


class Attention(nn.Module):
    def __init__(self, dim: int, num_heads: int):
        super().__init__()
        self.num_heads = num_heads
        self.scale = (dim // num_heads) ** -0.5
        self.qkv = nn.Linear(dim, dim * 3, bias=True)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # The same arithmetic as timm's reshape(b, n, 3, h, d).permute(2, 0, 3, 1, 4) and qkv[0..2], written
        # as a channel split so the ONNX graph has Split + per-tensor Transposes instead of a 5D Transpose and
        # three Gathers: OpenVINO then fuses the attention better (measured: docs/history/latency.md).
        # Outputs are bit-identical.
        b, n, c = x.shape
        h = self.num_heads
        q, k, v = self.qkv(x).chunk(3, dim=-1)  # qkv channels are [q | k | v], each head-major
        q = q.reshape(b, n, h, c // h).transpose(1, 2)  # [b, h, n, d]
        k_t = k.reshape(b, n, h, c // h).permute(0, 2, 3, 1)  # [b, h, d, n]
        v = v.reshape(b, n, h, c // h).transpose(1, 2)
        attn = ((q * self.scale) @ k_t).softmax(dim=-1)
        return self.proj((attn @ v).transpose(1, 2).reshape(b, n, c))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()  # exact (erf) GELU, as the official model
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    """Pre-norm transformer block, no layer scale."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float, drop_path: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.drop_path = DropPath(drop_path) if drop_path > 0 else nn.Identity()
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.drop_path(self.attn(self.norm1(x)))
        return x + self.drop_path(self.mlp(self.norm2(x)))


class PartHOEDecoder(nn.Module):
    """The three heads on the backbone's last feature map. Attribute order fixes the state-dict order."""

    def __init__(self, embed_dim: int, deconv_channels: int = 256, conf_channels: int = 128,
                 num_joints: int = NUM_JOINTS, num_bins: int = NUM_BINS):
        super().__init__()
        d, k = deconv_channels, conf_channels
        self.conv_for_heatmap1 = nn.ConvTranspose2d(embed_dim, d, 4, stride=2, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(d)
        self.conv_for_heatmap2 = nn.ConvTranspose2d(d, d, 4, stride=2, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(d)
        self.conv_for_conf1 = nn.Conv2d(embed_dim, k, 4, stride=2, padding=1, bias=False)
        self.conf_bn1 = nn.BatchNorm2d(k)
        self.conv_for_conf2 = nn.Conv2d(k, k, 4, stride=2, padding=1, bias=False)
        self.conf_bn2 = nn.BatchNorm2d(k)
        self.conf_head = nn.Linear(k, 1)
        self.kpts_final = nn.Conv2d(d, num_joints, 1)
        self.fc_norm = nn.LayerNorm(embed_dim)  # eps 1e-5, unlike the backbone
        self.hoe_head = nn.Linear(embed_dim, num_bins)

    def orientation_logits(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.hoe_head(self.fc_norm(tokens.mean(dim=1)))

    def confidence(self, fmap: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.conf_bn1(self.conv_for_conf1(fmap)))
        x = F.relu(self.conf_bn2(self.conv_for_conf2(x)))
        return torch.sigmoid(self.conf_head(x.mean(dim=(2, 3))))

    def heatmaps(self, fmap: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.bn1(self.conv_for_heatmap1(fmap)))
        x = F.relu(self.bn2(self.conv_for_heatmap2(x)))
        return self.kpts_final(x)


class PartHOE(nn.Module):
    """Part-HOE: ViT backbone + orientation / confidence / joint-heatmap decoder (see the module docstring)."""

    def __init__(self, embed_dim: int = 384, depth: int = 12, num_heads: int = 12, mlp_ratio: float = 4.0,
                 drop_path_rate: float = 0.1, deconv_channels: int = 256, conf_channels: int = 128,
                 num_joints: int = NUM_JOINTS, num_bins: int = NUM_BINS):
        super().__init__()
        self.grid_hw = (INPUT_HW[0] // PATCH, INPUT_HW[1] // PATCH)  # (16, 12)
        n_tokens = self.grid_hw[0] * self.grid_hw[1]
        self.pos_embed = nn.Parameter(torch.zeros(1, n_tokens + 1, embed_dim))
        self.patch_embed = PatchEmbed(embed_dim)
        rates = torch.linspace(0, drop_path_rate, depth).tolist()
        self.blocks = nn.ModuleList(Block(embed_dim, num_heads, mlp_ratio, r) for r in rates)
        self.last_norm = nn.LayerNorm(embed_dim, eps=1e-6)
        self.decoder = PartHOEDecoder(embed_dim, deconv_channels, conf_channels, num_joints, num_bins)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        # Freezing as in the reference training (off unless freeze_like_reference() is called).
        self.frozen_stages = -1
        self.freeze_ffn = False

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Backbone: crops [B,3,256,192] -> normalised tokens T [B,192,C]."""
        if tuple(x.shape[-2:]) != INPUT_HW:
            raise ValueError(f"Part-HOE takes {INPUT_HW[0]}x{INPUT_HW[1]} crops, got {tuple(x.shape[-2:])}")
        x = self.patch_embed(x)
        x = x + self.pos_embed[:, 1:] + self.pos_embed[:, :1]
        for blk in self.blocks:
            x = blk(x)
        return self.last_norm(x)

    def feature_map(self, tokens: torch.Tensor) -> torch.Tensor:
        b, n, c = tokens.shape
        return tokens.transpose(1, 2).reshape(b, c, *self.grid_hw)

    def forward_logits(self, x: torch.Tensor):
        """(heatmaps, orientation logits, confidence): for training, where the softmax is taken in the loss."""
        t = self.features(x)
        fmap = self.feature_map(t)
        return self.decoder.heatmaps(fmap), self.decoder.orientation_logits(t), self.decoder.confidence(fmap)

    def forward(self, x: torch.Tensor):
        """The official outputs: (heatmaps [B,23,64,48], orientation probabilities [B,72], confidence [B,1])."""
        heatmaps, logits, conf = self.forward_logits(x)
        return heatmaps, logits.softmax(dim=1), conf

    def forward_orientation(self, x: torch.Tensor):
        """(orientation probabilities, confidence) without computing the heatmap branch."""
        t = self.features(x)
        return self.decoder.orientation_logits(t).softmax(dim=1), self.decoder.confidence(self.feature_map(t))

    # --- reference freezing (docs/training.md, section Freezing) ---------------------------------------------
    def train(self, mode: bool = True):
        super().train(mode)
        self._apply_freeze()
        return self

    def _apply_freeze(self) -> None:
        """The reference's ``_freeze_stages``: re-applied on every .train() call, as the official code does."""
        if self.frozen_stages >= 0:
            self.patch_embed.eval()
            for p in self.patch_embed.parameters():
                p.requires_grad = False
            self.pos_embed.requires_grad = False
        # the official loop covers blocks 1..frozen_stages (block 0 is skipped)
        for i in range(1, self.frozen_stages + 1):
            blk = self.blocks[i]
            blk.eval()
            for p in blk.parameters():
                p.requires_grad = False
        if self.freeze_ffn:
            for blk in self.blocks:
                for m in (blk.norm2, blk.mlp):
                    m.eval()
                    for p in m.parameters():
                        p.requires_grad = False


def sincos_position_embedding(dim: int, grid_hw: tuple[int, int], temperature: float = 10000.0) -> torch.Tensor:
    """Fixed 2D sine-cosine position codes [H*W, dim] (row-major tokens): a quarter of the channels each for
    sin(x w), cos(x w), sin(y w), cos(y w) with w_k = temperature^(-k / (dim/4)), as in MAE / MoCo v3."""
    if dim % 4:
        raise ValueError(f"embed_dim must be divisible by 4 for 2D sin-cos codes, got {dim}")
    gh, gw = grid_hw
    ys, xs = torch.meshgrid(torch.arange(gh, dtype=torch.float64), torch.arange(gw, dtype=torch.float64),
                            indexing="ij")
    quarter = dim // 4
    omega = temperature ** (-torch.arange(quarter, dtype=torch.float64) / quarter)
    x = xs.reshape(-1, 1) * omega
    y = ys.reshape(-1, 1) * omega
    return torch.cat([x.sin(), x.cos(), y.sin(), y.cos()], dim=1).to(torch.float32)


@torch.no_grad()
def init_for_scratch_training(model: PartHOE) -> PartHOE:
    """Re-initialise a model that is trained from random weights (no pretrain), as ViTs trained from scratch
    are (timm / MAE): Linear weights N(0, 0.02) (trunc_normal_, as timm), zero biases, LayerNorms 1 / 0, and
    pos_embed set to 2D sin-cos codes (slot 0, added to every token, zero), which training then adjusts.

    Why: with PyTorch's default init the position signal (trunc-normal 0.02) is about 30x weaker than the
    patch features, and a small ViT trained for CPU-minutes then learns front from back but not image-left
    from image-right facing, which needs to know where a cue sits (docs/training.md, section Training from
    random init; the measured effect: bench/README.md, section Training). Loading any checkpoint overwrites
    all of this.
    """
    for m in model.modules():
        if isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=0.02)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LayerNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
    model.pos_embed.zero_()
    model.pos_embed[0, 1:] = sincos_position_embedding(model.pos_embed.shape[-1], model.grid_hw)
    return model


def part_hoe(config: str = "vits", **overrides) -> PartHOE:
    """Build a named configuration (see CONFIGS); keyword overrides win."""
    if config not in CONFIGS:
        raise ValueError(f"unknown config {config!r}; choose one of {sorted(CONFIGS)}")
    return PartHOE(**{**CONFIGS[config], **overrides})


def freeze_like_reference(model: PartHOE, frozen_stages: int = 9, freeze_ffn: bool = True) -> PartHOE:
    """Freeze as the official training does: patch_embed, pos_embed, blocks 1-9 entirely and norm2+mlp of
    every block. Trainable then: norm1+attn of blocks 0, 10, 11, last_norm and the whole decoder."""
    if not 0 <= frozen_stages < len(model.blocks):
        raise ValueError(f"frozen_stages must be in [0, {len(model.blocks) - 1}] for a {len(model.blocks)}-block "
                         f"model, got {frozen_stages} (the reference's 9 is for the 12-block ViT-S)")
    model.frozen_stages = frozen_stages
    model.freeze_ffn = freeze_ffn
    model.train(model.training)
    return model
