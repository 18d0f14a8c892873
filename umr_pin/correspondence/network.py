"""The template-residual point-cloud auto-encoder of Stage I (reference ``PointNetTemplateResidualAE``).

Shapes (B clouds of N points, canonical frame)::

    x (B, N, 3) --PointNet, per point: 3-64-128-512-1024--> (B, N, 1024) --max over N--> z (B, 1024)
    z --MLP 1024-512-512-3T--> residual (B, T, 3)
    recon = template (T, 3) + residual

* The per-point layers are ``Linear`` (a shared 1x1 convolution) followed by LayerNorm and ReLU,
  except the last (1024) layer, which is linear only, as in the reference.
* Normalisation: the reference uses BatchNorm over a batch of two clouds and exports in eval mode
  (running statistics; UMR section 6 item 16). LayerNorm normalises each point's feature vector on
  its own, so it behaves the same for batch size 1 or 2 and in train or eval mode. It also keeps the
  encoder a per-point function followed by a max, which the exact sparse backward below relies on.
* The decoder's last layer starts at zero (weights and bias), so training starts at recon = template.

Exact sparse max-pool backward. The gradient of ``max_n f(x_n)_c`` flows only into the point that
attains the maximum of channel c, so at most 1024 of the N points receive a gradient. When a gradient
is needed, :meth:`PointNetEncoder.forward` evaluates all N points without autograd, finds each
channel's arg-max point, and re-evaluates only those (unique) points with autograd. The value is the
same max and the gradient is exactly the max-pool (sub)gradient; a whole training step at N = 4096
costs half the CPU time of the dense backward (114 against 226 ms, one thread, measured).
"""

from __future__ import annotations

from itertools import pairwise

import torch
from torch import nn

#: Widths of the per-point layers (reference).
ENCODER_WIDTHS = (3, 64, 128, 512, 1024)
#: Widths of the decoder's hidden layers (reference hidden_dim 512).
DECODER_HIDDEN = (512, 512)


class PointNetEncoder(nn.Module):
    """Per-point MLP ``3 -> 64 -> 128 -> 512 -> 1024`` and a max over points: (B, N, 3) -> (B, 1024)."""

    def __init__(self, widths: tuple[int, ...] = ENCODER_WIDTHS, sparse_backward: bool = True) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(pairwise(widths)):
            layers.append(nn.Linear(a, b))
            if i < len(widths) - 2:
                layers += [nn.LayerNorm(b), nn.ReLU()]
        self.point_mlp = nn.Sequential(*layers)
        self.sparse_backward = sparse_backward

    @property
    def latent_size(self) -> int:
        return self.point_mlp[-1].out_features

    def point_features(self, x: torch.Tensor) -> torch.Tensor:
        """(..., N, 3) -> (..., N, latent) per-point features."""
        return self.point_mlp(x)

    def _last_layer_transposed(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3) -> (latent, N) features of one cloud without autograd, channel-major.

        Channel-major output makes the per-channel max/arg-max a contiguous row reduction (numpy's
        row ``argmax`` is about 40x faster here than torch's arg-max over the point axis).
        """
        with torch.no_grad():
            hidden = self.point_mlp[:-1](x)
            last = self.point_mlp[-1]
            return torch.addmm(last.bias[:, None], last.weight, hidden.T)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) -> (B, latent) global feature (max over points)."""
        needs_grad = torch.is_grad_enabled() and (
            x.requires_grad or any(p.requires_grad for p in self.parameters()))
        if needs_grad and not self.sparse_backward:
            return self.point_features(x).amax(dim=-2)
        out = []
        for b in range(x.shape[0]):
            feats_t = self._last_layer_transposed(x[b])
            if not needs_grad:
                out.append(feats_t.amax(dim=1))
                continue
            arg = torch.from_numpy(feats_t.numpy().argmax(axis=1))  # (latent,) winning point per channel
            winners, which = torch.unique(arg, return_inverse=True)
            feats = self.point_features(x[b, winners])  # (U, latent), with autograd
            out.append(feats[which, torch.arange(len(arg))])
        return torch.stack(out)


class TemplateResidualAE(nn.Module):
    """recon = template + decoder(encoder(x)); the template is a fixed buffer (T, 3)."""

    def __init__(self, template: torch.Tensor, hidden: tuple[int, ...] = DECODER_HIDDEN,
                 sparse_backward: bool = True) -> None:
        super().__init__()
        template = torch.as_tensor(template, dtype=torch.float32)
        if template.ndim != 2 or template.shape[1] != 3:
            raise ValueError(f"template must be (T, 3), got {tuple(template.shape)}")
        self.register_buffer("template", template.clone())
        self.encoder = PointNetEncoder(sparse_backward=sparse_backward)
        widths = (self.encoder.latent_size, *hidden)
        layers: list[nn.Module] = []
        for a, b in pairwise(widths):
            layers += [nn.Linear(a, b), nn.ReLU()]
        last = nn.Linear(widths[-1], 3 * len(template))
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        layers.append(last)
        self.decoder = nn.Sequential(*layers)

    def residual(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) input clouds -> (B, T, 3) offsets from the template."""
        z = self.encoder(x)
        return self.decoder(z).reshape(x.shape[0], -1, 3)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, 3) -> (recon (B, T, 3), residual (B, T, 3))."""
        res = self.residual(x)
        return self.template + res, res
