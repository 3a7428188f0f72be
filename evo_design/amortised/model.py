"""The amortised design model: clip features -> a mixture of Gaussians over the search space.

p(x | c) = sum_k pi_k(c) N(x; mu_k(c), diag sigma_k(c)^2), with x a search-space point
(``evo_design.search.common.SearchSpace``: the normalised design coordinates of a preset, the
symmetric half by default; the evaluated design is x clamped to [-1, 1] and projected onto the
preset's constraints, as in a search). Several components let one motion hold several bodies
(a short light one and a tall strong one may both do a cartwheel); the user samples it
(``evo-design design-for --samples K``). The clip features (``encoding.clip_features``) are
standardised with the training library's mean and spread, kept in the model.

The mean heads start at the base design (zero output weights: mu_k = x0 + small offsets that
break the symmetry between components), the spreads at ``sigma0``, the mixture uniform: an
untrained model proposes bodies near the base body, as a search starts.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from bodies.errors import InputError
from controller.files import read_plain, save_plain

__all__ = ["MODEL_FORMAT", "DesignModel", "ModelSpec", "load_model"]

MODEL_FORMAT = "evo-design design model 1"
LOG_STD_MIN, LOG_STD_MAX = math.log(0.01), math.log(1.0)


@dataclass
class ModelSpec:
    """What a model is, apart from its weights: the shape of the network, the search space it
    proposes in, and the feature statistics it standardises with."""

    n_features: int
    dimension: int                       # search-space coordinates
    components: int = 4                  # mixture components
    hidden: list[int] = field(default_factory=lambda: [128, 128])  # MLP widths
    sigma0: float = 0.3                  # initial spread of every component
    spread0: float = 0.05                # initial offsets of the components' means from x0
    x0: list[float] = field(default_factory=list)        # the base design's coordinates
    feature_mean: list[float] = field(default_factory=list)
    feature_std: list[float] = field(default_factory=list)
    space: dict = field(default_factory=dict)            # SearchSpace fields (preset, symmetric, ...)
    seed: int = 0


class DesignModel(nn.Module):
    """``forward(features)`` -> (log mixture weights (B, K), means (B, K, d), log-stds (B, K, d))."""

    def __init__(self, spec: ModelSpec) -> None:
        super().__init__()
        if spec.components < 1 or spec.dimension < 1 or spec.n_features < 1:
            raise ValueError(f"a design model needs >= 1 component, coordinate and feature: {spec}")
        self.spec = spec
        gen = torch.Generator().manual_seed(spec.seed)
        layers, width = [], spec.n_features
        for h in spec.hidden:
            lin = nn.Linear(width, h)
            nn.init.orthogonal_(lin.weight, gain=math.sqrt(2), generator=gen)
            nn.init.zeros_(lin.bias)
            layers += [lin, nn.Tanh()]
            width = h
        self.body = nn.Sequential(*layers)
        K, d = spec.components, spec.dimension
        self.logits = nn.Linear(width, K)
        self.mean = nn.Linear(width, K * d)
        self.log_std = nn.Linear(width, K * d)
        for head in (self.logits, self.mean, self.log_std):
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)
        x0 = torch.tensor(spec.x0 if spec.x0 else [0.0] * d, dtype=torch.float32)
        offsets = spec.spread0 * torch.randn(K, d, generator=gen)
        with torch.no_grad():
            self.mean.bias.copy_((x0[None, :] + offsets).reshape(-1))
            self.log_std.bias.fill_(math.log(spec.sigma0))
        mean = torch.tensor(spec.feature_mean or [0.0] * spec.n_features, dtype=torch.float32)
        std = torch.tensor(spec.feature_std or [1.0] * spec.n_features, dtype=torch.float32)
        self.register_buffer("feature_mean", mean)
        self.register_buffer("feature_std", torch.clamp(std, min=1e-6))

    def forward(self, features: torch.Tensor):
        h = self.body((features - self.feature_mean) / self.feature_std)
        K, d = self.spec.components, self.spec.dimension
        logw = torch.log_softmax(self.logits(h), dim=-1)
        mu = self.mean(h).reshape(-1, K, d)
        log_std = torch.clamp(self.log_std(h).reshape(-1, K, d), LOG_STD_MIN, LOG_STD_MAX)
        return logw, mu, log_std

    def log_prob(self, features: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """log p(x | features) for rows of features (B, F) and points (B, d)."""
        logw, mu, log_std = self(features)
        z = (x[:, None, :] - mu) / torch.exp(log_std)
        comp = (-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)   # (B, K)
        return torch.logsumexp(logw + comp, dim=-1)

    @torch.no_grad()
    def sample(self, features: np.ndarray, n: int, *, seed: int,
               means_first: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``n`` points for one feature vector and the component each came from: drawn with
        a generator seeded by ``seed``; ``means_first``: the components' means first, most
        probable first (as many as fit in ``n``), then draws."""
        gen = torch.Generator().manual_seed(int(seed))
        f = torch.as_tensor(np.asarray(features, dtype=np.float32))[None, :]
        logw, mu, log_std = (t[0] for t in self(f))
        points, comps = [], []
        if means_first:
            for k in torch.argsort(logw, descending=True)[:n].tolist():
                points.append(mu[k])
                comps.append(k)
        m = n - len(points)
        if m > 0:
            ks = torch.multinomial(torch.exp(logw), m, replacement=True, generator=gen)
            eps = torch.randn(m, self.spec.dimension, generator=gen)
            draws = mu[ks] + torch.exp(log_std[ks]) * eps
            points += list(draws)
            comps += ks.tolist()
        return torch.stack(points).double().numpy(), np.asarray(comps, dtype=np.int64)

    @torch.no_grad()
    def mixture(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(weights (K,), means (K, d), stds (K, d)) for one feature vector."""
        f = torch.as_tensor(np.asarray(features, dtype=np.float32))[None, :]
        logw, mu, log_std = (t[0] for t in self(f))
        return torch.exp(logw).double().numpy(), mu.double().numpy(), torch.exp(log_std).double().numpy()

    # ---- the file ------------------------------------------------------------------------
    def save(self, path: str | Path, *, info: dict) -> None:
        """The model, its spec and ``info`` (what it was trained on and how) to ``path``, as
        tensors and plain data (``controller.files.save_plain``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_plain({"format": MODEL_FORMAT, "spec": asdict(self.spec),
                    "state_dict": self.state_dict(), "info": info}, path)


def load_model(path: str | Path) -> tuple[DesignModel, dict]:
    """(model, info) from a file ``DesignModel.save`` wrote, read as tensors and plain data
    without running code (``controller.files.read_plain``); ``InputError`` naming the file
    when it is missing, not one, or would need more than plain data to load."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no design model there (train one with "
                         "scripts/train_design_model.py, or pass --model FILE)")
    blob = read_plain(path, what="design model", error=InputError, unreadable="not a design model")
    if not isinstance(blob, dict) or blob.get("format") != MODEL_FORMAT:
        raise InputError(f"{path}: not a design model (format "
                         f"{blob.get('format') if isinstance(blob, dict) else type(blob).__name__!r}, "
                         f"expected {MODEL_FORMAT!r})")
    try:
        model = DesignModel(ModelSpec(**blob["spec"]))
        model.load_state_dict(blob["state_dict"])
        info = dict(blob.get("info", {}))
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise InputError(f"{path}: a design model with missing or malformed entries "
                         f"({type(err).__name__}: {err})") from None
    model.eval()
    return model, info
