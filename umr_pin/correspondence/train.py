"""Stage I training: deform the human template onto the robot cloud (reference UMR section 1.11).

The network (:mod:`.network`) reads an augmented robot cloud and outputs ``template + residual``; the
loss (:mod:`.losses`) is::

    L = w_c L_chamfer(recon, robot) + w_r L_repulsion(recon) + w_e L_edge(residual, geodesic edges)

Slot ``i`` of the result is the robot-side partner of template (human) point ``i``.

Human reconstruction. The reference trains a batch of two clouds (human and robot, ``all_samples``):
the human's own reconstruction is only a regulariser (the decoder must also map the human's latent
back to a near-zero residual) and its output replaces the template as the human slots. Its
``robot2smpl_only`` mode trains the robot alone and keeps the template as the human slots. We default
to the robot alone (``train_human=False``): the human slots then stay exactly on the human surface,
the edge term already regularises the warp, and a step is cheaper (Anny -> G1, 150 steps: normalised
Chamfer 0.00704 with the human against 0.00684 without, the same link shares, 193 against 112 ms CPU a
step). ``train_human=True`` reproduces the reference mode (batch 2).

Determinism. Weights are initialised under ``torch.random.fork_rng`` with ``manual_seed(seed)``, and
augmentation draws from a private ``torch.Generator``, so the caller's global random state is
neither used nor changed. CPU kernels are reproducible bit for bit for a fixed number of threads:
``num_threads`` (default 1) is set for the call and restored after. On this shared 2-core machine one
thread is faster than two as soon as other work runs (measured 0.3 s against 1.8 s a step at load 6:
OpenMP threads spin-wait for a busy core); raise it only on idle cores.

Speed and schedule (measured with ``scripts/bench_correspondence.py``, Anny body -> G1, N = 4096, one
thread): a step costs about 112 ms of CPU (193 ms with ``train_human``), thanks to the exact sparse
max-pool backward (:mod:`.network`), a fused AdamW, the Laplacian edge term and k-d-tree neighbours.
Schedules (same samples, one process; normalised Chamfer / share of hand, forearm, foot slots bound to
the matching G1 links, left side): reference 500 steps at lr 1e-3: 0.00681 / 1.00, 0.91, 0.42 in 55 s
CPU; 150 steps at 2e-3: 0.00665 / 1.00, 0.90, 0.56 in 17 s; 100 at 3e-3: 0.00655 / 1.00, 0.83, 0.60 in
11 s; 60 at 5e-3 is too fast (0.00969, feet 0.11). The defaults stay the reference's;
:meth:`TrainSettings.fast` gives the 150-step schedule (3.3x fewer steps, no measured loss) and is
what :func:`~.build.build_correspondence` uses unless told otherwise (Stage I on G1 at N = 4096 in
25.7 s wall, ``scripts/bench_correspondence.py --only stage1``).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree
from tqdm.auto import tqdm

from umr_pin.errors import ConfigError, InputError, SolverError

from .geodesic import K_NEIGHBOURS, edge_pairs

if TYPE_CHECKING:
    import torch

# torch (and the network and losses, which need it) is imported where training runs, not here:
# TrainSettings is read on every run, also those that load a cached correspondence and never train
# (importing torch costs 1.6-2.3 s of a `umr-pin retarget` call)

log = logging.getLogger(__name__)

#: Reference loss weights and repulsion settings (:mod:`.losses`).
CHAMFER_WEIGHT = 1.0
REPULSION_WEIGHT = 0.002
EDGE_WEIGHT = 0.4
REPULSION_K = 8
REPULSION_RADIUS = 0.035


@dataclass(frozen=True)
class TrainSettings:
    """Stage I training settings (reference pipeline defaults unless noted).

    Attributes:
        num_points: N, points per cloud.
        steps: optimiser steps (one per epoch in the reference: 500).
        lr, lr_min: AdamW learning rate, annealed with a cosine to ``lr_min`` over ``steps``.
        weight_decay: AdamW weight decay.
        chamfer_weight, repulsion_weight, edge_weight: w_c, w_r, w_e.
        repulsion_k, repulsion_radius: K_r and r (canonical units: fractions of the body height).
        geodesic_k: neighbours per point of the geodesic edge graph (used by the caller's graph).
        roll_range: input augmentation, roll about the forward (x) axis ~ U(-roll_range, roll_range) rad.
        noise_sigma: input augmentation, Gaussian noise (canonical units).
        permute: input augmentation, random point order (PointNet is order invariant; kept for parity).
        train_human: also reconstruct the human (batch 2, the reference's ``all_samples``); see module.
        seed: seeds initialisation and augmentation.
        num_threads: torch CPU threads during training (``0`` leaves torch's setting alone).
        sparse_backward: the exact sparse max-pool backward of :mod:`.network` (faster, same gradient).
    """

    num_points: int = 4096
    steps: int = 500
    lr: float = 1e-3
    lr_min: float = 1e-5
    weight_decay: float = 1e-4
    chamfer_weight: float = CHAMFER_WEIGHT
    repulsion_weight: float = REPULSION_WEIGHT
    edge_weight: float = EDGE_WEIGHT
    repulsion_k: int = REPULSION_K
    repulsion_radius: float = REPULSION_RADIUS
    geodesic_k: int = K_NEIGHBOURS
    roll_range: float = 0.05
    noise_sigma: float = 0.002
    permute: bool = True
    train_human: bool = False
    seed: int = 0
    num_threads: int = 1
    sparse_backward: bool = True

    @classmethod
    def fast(cls, **overrides) -> TrainSettings:
        """150 steps at lr 2e-3 (cosine to 1e-5): as good as the reference schedule on Anny -> G1 (module)."""
        return cls(**{"steps": 150, "lr": 2e-3, **overrides})

    def __post_init__(self) -> None:
        if self.steps < 1 or self.num_points < 1:
            raise ConfigError(f"TrainSettings: steps and num_points must be positive, got {self.steps}, "
                              f"{self.num_points}")
        if not (self.lr > 0 and 0 <= self.lr_min <= self.lr):
            raise ConfigError(f"TrainSettings: expected 0 <= lr_min <= lr and lr > 0, got {self.lr_min}, {self.lr}")
        if self.repulsion_k < 1 or self.repulsion_radius <= 0 or self.num_threads < 0:
            raise ConfigError("TrainSettings: repulsion_k >= 1, repulsion_radius > 0, num_threads >= 0 expected")


def _roll_matrices(angles: torch.Tensor) -> torch.Tensor:
    """(B,) angles -> (B, 3, 3) rotations about the x (forward) axis."""
    import torch

    c, s = torch.cos(angles), torch.sin(angles)
    one, zero = torch.ones_like(c), torch.zeros_like(c)
    return torch.stack([torch.stack([one, zero, zero], -1),
                        torch.stack([zero, c, -s], -1),
                        torch.stack([zero, s, c], -1)], -2)


def augment(clouds: torch.Tensor, settings: TrainSettings, gen: torch.Generator) -> torch.Tensor:
    """Augmented network input (B, M, 3): roll about x, Gaussian noise, random point order."""
    import torch

    b, m, _ = clouds.shape
    angles = (torch.rand(b, generator=gen) * 2.0 - 1.0) * settings.roll_range
    out = clouds @ _roll_matrices(angles).transpose(1, 2)
    out = out + settings.noise_sigma * torch.randn(out.shape, generator=gen)
    if settings.permute:
        out = torch.stack([out[i, torch.randperm(m, generator=gen)] for i in range(b)])
    return out


def _edge_list(edges: np.ndarray, n: int) -> torch.Tensor:
    import torch

    e = np.asarray(edges)
    if e.ndim != 2 or not np.issubdtype(e.dtype, np.integer):
        raise InputError(f"edges must be an (N, k) neighbour table or an (E, 2) edge list, got {e.shape}")
    if e.shape[0] == n and e.shape[1] != 2:
        e = edge_pairs(e)
    elif e.shape[1] != 2:
        raise InputError(f"edges must be ({n}, k) or (E, 2), got {e.shape}")
    if e.size and (e.min() < 0 or e.max() >= n):
        raise InputError(f"edges index points outside 0..{n - 1}")
    return torch.from_numpy(e.astype(np.int64))


def _adamw(model: torch.nn.Module, s: TrainSettings) -> torch.optim.AdamW:
    """AdamW, fused when this torch supports it on CPU (2.4+; about 5x faster on 7 M parameters here)."""
    import torch

    try:
        return torch.optim.AdamW(model.parameters(), lr=s.lr, weight_decay=s.weight_decay, fused=True)
    except (RuntimeError, TypeError, ValueError):
        log.debug("fused AdamW unavailable on this torch build; using the foreach implementation")
        return torch.optim.AdamW(model.parameters(), lr=s.lr, weight_decay=s.weight_decay)


def _cloud(points: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0 or not np.isfinite(p).all():
        raise InputError(f"{name} must be a finite, non-empty (N, 3) array, got {p.shape}")
    return p


def train_correspondence(human_points: np.ndarray, robot_points: np.ndarray, edges: np.ndarray,
                         settings: TrainSettings = TrainSettings(),
                         progress: bool = True) -> tuple[np.ndarray, dict]:
    """Train the auto-encoder and return the robot-side point of every template slot.

    Args:
        human_points: (N, 3) canonical human samples; the template, in slot order.
        robot_points: (M, 3) canonical robot samples (the Chamfer target).
        edges: geodesic graph on the human samples: (N, k) neighbour table (:func:`.geodesic.geodesic_knn`)
            or (E, 2) directed edges.
        settings: :class:`TrainSettings`.
        progress: show a tqdm progress bar.

    Returns:
        ``robot_side`` (N, 3) float64 canonical frame: the network's reconstruction of the clean robot
        cloud (eval, no augmentation), slot ``i`` matching ``human_points[i]``; and ``history``, a dict of
        (steps,) float arrays ``loss``, ``chamfer``, ``repulsion``, ``edge`` (robot cloud), ``lr``, plus
        floats ``seconds`` and ``seconds_per_step``, and, when ``train_human``, ``human_side`` (N, 3)
        (the human reconstruction, the reference's human slots).
    """
    import torch

    from . import losses
    from .network import TemplateResidualAE

    s = settings
    template = _cloud(human_points, "human_points")
    robot = _cloud(robot_points, "robot_points")
    n = len(template)
    if n != s.num_points:
        raise InputError(f"human_points holds {n} points but TrainSettings.num_points is {s.num_points}; "
                         "sample the template with num_points points")
    edge_loss = losses.EdgeSmoothness(_edge_list(edges, n).numpy(), n)
    previous_threads = torch.get_num_threads()
    if s.num_threads:
        torch.set_num_threads(s.num_threads)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(s.seed)
            model = TemplateResidualAE(torch.from_numpy(template), sparse_backward=s.sparse_backward)
        gen = torch.Generator().manual_seed(s.seed)
        targets = [torch.from_numpy(robot)] + ([torch.from_numpy(template)] if s.train_human else [])
        trees = [cKDTree(t.numpy().astype(np.float64)) for t in targets]
        inputs = torch.stack(targets) if len({len(t) for t in targets}) == 1 else None
        opt = _adamw(model, s)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=s.steps, eta_min=s.lr_min)
        hist = {key: np.zeros(s.steps) for key in ("loss", "chamfer", "repulsion", "edge", "lr")}
        model.train()
        start = time.perf_counter()
        bar = tqdm(range(s.steps), desc="Stage I correspondence", disable=not progress, leave=False)
        for step in bar:
            if inputs is not None:
                recon, res = model(augment(inputs, s, gen))
                recon_list, res_list = list(recon), list(res)
            else:  # clouds of different sizes: one forward each
                recon_list, res_list = [], []
                for t in targets:
                    r, e = model(augment(t[None], s, gen))
                    recon_list.append(r[0])
                    res_list.append(e[0])
            total = 0.0
            for i, (r, e) in enumerate(zip(recon_list, res_list)):
                lc = losses.chamfer_loss(r, targets[i], trees[i])
                lr_ = losses.repulsion_loss(r, s.repulsion_k, s.repulsion_radius)
                le = edge_loss(e)
                term = s.chamfer_weight * lc + s.repulsion_weight * lr_ + s.edge_weight * le
                total = total + term / len(targets)
                if i == 0:
                    hist["chamfer"][step], hist["repulsion"][step] = lc.item(), lr_.item()
                    hist["edge"][step] = le.item()
            hist["loss"][step] = total.item()
            hist["lr"][step] = opt.param_groups[0]["lr"]
            opt.zero_grad(set_to_none=True)
            total.backward()
            opt.step()
            sched.step()
            if progress and (step % 10 == 0 or step == s.steps - 1):
                bar.set_postfix(chamfer=f"{hist['chamfer'][step]:.2e}")
        seconds = time.perf_counter() - start
        model.eval()
        with torch.no_grad():
            robot_side = model(torch.from_numpy(robot)[None])[0][0].double().numpy()
            human_side = model(torch.from_numpy(template)[None])[0][0].double().numpy() if s.train_human else None
    finally:
        torch.set_num_threads(previous_threads)
    history: dict = {**hist, "seconds": seconds, "seconds_per_step": seconds / s.steps}
    if human_side is not None:
        history["human_side"] = human_side
    log.info("Stage I trained %d steps in %.1f s (%.1f ms/step), final Chamfer %.3e", s.steps, seconds,
             1e3 * seconds / s.steps, hist["chamfer"][-1])
    if not math.isfinite(hist["loss"][-1]):
        raise SolverError("Stage I training diverged (non-finite loss); lower TrainSettings.lr")
    return robot_side, history
