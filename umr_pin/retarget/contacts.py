"""Per-frame contact maps from the source (reference section 2.5), in robot-scaled metres.

Ground contact, over the K selected points with scaled source heights z_i and the frame's lowest
scaled source vertex z_min (a surface-based ground estimate; the reference takes the lowest slot):

    h_rel,i = z_i - z_min,     h_tgt,i = max(z_i - z_f, 0) + z_f, snapped to z_f when below ``snap``
    active: h_tgt,i - z_f <= tau (at most ``max_ground``, lowest h_rel first, ties by index)
    strength s_i = clip((tau - h_rel,i) / tau, strength_floor, 1)

Anchors (no-slip), at most ``max_ground``, lowest h_rel first, positions kept by
:class:`umr_pin.retarget.ground.AnchorTracker`: the points that are *planted*,

    (h_tgt,i = z_f  or  h_rel,i <= anchor_height)  and  h_tgt,i - z_f <= tau  and  v_i <= anchor_speed

with v_i the horizontal speed of the scaled source point (m/s, from the previous solved frame; not
tested on a pass's first frame).  An anchor holds the point at its horizontal position and at its
target height h_tgt,i when it entered (z_f for the snapped points), never above the robot point's
own height then (:class:`~umr_pin.retarget.ground.AnchorTracker`).  The reference anchors every
point whose target snapped to the floor (``anchor_height < 0``, ``anchor_speed = inf``).  Why the
change: BVH-driven bodies stand a few cm above the floor (cmu_131_01: the median frame's lowest
point is 3.6 cm up), so no point ever snapped and nothing held the stance feet; and a swing foot
that skims the floor (the built-in demo) was anchored while it moved at 1.4 m/s.

Self-contact, over selected pairs (a, b) on different, non-adjacent segments
(:data:`~umr_pin.sources.segments.ADJACENT`), with source distances d_ab:

    * global: every pair with d_ab <= tau, closest first, at most ``self_topk``, weight 1;
    * per segment pair: the closest pair of every non-adjacent segment pair whatever its distance,
      weights falling linearly with the distance rank from 1 (closest) to ``self_rank_min``;
    * union, a duplicate keeps the larger weight.

The squared-distance matrix of the K points (K ~ 456) is one float32 BLAS product per frame, read
at the allowed entries only (~80k of ~200k on G1), which are listed once, grouped by segment pair,
so the per-segment-pair minima are one ``reduceat`` (0.55 ms per frame on G1; 0.74 ms with the
matrix formed in four passes, 1.4 ms with masked block minima over the whole matrix; a 2-D
``reduceat`` over the sorted matrix instead of the gather: 1.0 ms).  Whether a pair is one- or
two-sided is decided by :class:`~umr_pin.retarget.self_contact.SelfContactPairs`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from umr_pin.retarget.settings import ContactSettings
from umr_pin.sources.segments import adjacency_matrix


@dataclass(frozen=True)
class GroundMap:
    """Ground contact and anchor sets of one frame (indices into the selected points).

    Attributes:
        index: (G,) contact points, lowest h_rel first.
        heights: (G,) target heights, metres.
        strength: (G,) strengths in [strength_floor, 1].
        anchor_index: (A,) anchored (planted) points, lowest first.
        anchor_strength: (A,) their strengths.
        anchor_heights: (A,) their target heights h_tgt (m; z_f for the points snapped to the floor).
        low_index: the points that pass the anchors' height tests, slow or not, lowest first (the
            candidates of :mod:`umr_pin.retarget.pivot`).
    """

    index: np.ndarray
    heights: np.ndarray
    strength: np.ndarray
    anchor_index: np.ndarray
    anchor_strength: np.ndarray
    anchor_heights: np.ndarray
    low_index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def ground_map(z: np.ndarray, z_min: float, settings: ContactSettings | None = None,
               z_floor: float = 0.0, speed: np.ndarray | None = None) -> GroundMap:
    """Ground contact and anchor sets from the scaled source heights ``z`` (K,) of one frame.

    ``speed`` (K,): horizontal speed of the scaled source points (m/s); ``None`` skips that test.
    """
    settings = settings or ContactSettings()
    z = np.asarray(z, dtype=float)
    h_rel = z - float(z_min)
    h = np.maximum(z - z_floor, 0.0)
    h[h < settings.snap] = 0.0
    s_all = np.clip((settings.tau - h_rel) / settings.tau, settings.strength_floor, 1.0)
    order = np.lexsort((np.arange(len(z)), h_rel))  # lowest first, ties by index
    contact = order[h[order] <= settings.tau][: settings.max_ground]
    if settings.anchors:
        low = ((h == 0.0) | (h_rel <= settings.anchor_height)) & (h <= settings.tau)
        planted = low & (np.asarray(speed, dtype=float) <= settings.anchor_speed) if speed is not None else low
        anchor = order[planted[order]][: settings.max_ground]
        low_index = order[low[order]][: settings.max_ground]
    else:
        anchor = low_index = np.zeros(0, np.int64)
    return GroundMap(contact, h[contact] + z_floor, s_all[contact], anchor, s_all[anchor], h[anchor] + z_floor,
                     low_index)


@dataclass(frozen=True)
class SelfContactMap:
    """Self-contact pairs of one frame (indices into the selected points).

    Attributes:
        pairs: (P, 2) int, a < b in segment order.
        distances: (P,) source distances, metres.
        weights: (P,) pair weights in (0, 1].
        directions: (P, 3) unit s_a - s_b (zeros where coincident).
    """

    pairs: np.ndarray
    distances: np.ndarray
    weights: np.ndarray
    directions: np.ndarray

    def __len__(self) -> int:
        return len(self.pairs)


class SelfContactMapper:
    """Builds :class:`SelfContactMap` for the selected points' segment labels (precomputes the masks).

    Args:
        segments: (K,) labels of the selected points (-1: unsegmented, no pairs).
        settings: :class:`ContactSettings`.
    """

    def __init__(self, segments: np.ndarray, settings: ContactSettings | None = None) -> None:
        settings = settings or ContactSettings()
        seg = np.asarray(segments, dtype=np.int64)
        self.settings = settings
        self.k = len(seg)
        self.enabled = settings.self_contact and bool((seg >= 0).all()) and self.k > 1
        if not self.enabled:
            return
        A = adjacency_matrix()
        # the allowed entries (i, j) of the K x K distance matrix: label_i < label_j, not adjacent;
        # listed grouped by segment pair (a, b), row-major inside a group, so that the first entry of
        # a group attaining its minimum is the lowest row, then the lowest column
        order = np.argsort(seg, kind="stable")
        s = seg[order]
        labels, starts = np.unique(s, return_index=True)
        ends = np.append(starts[1:], len(s))
        rows, cols, group_starts = [], [], []
        n = 0
        for a in range(len(labels)):
            for b in range(a + 1, len(labels)):
                if A[labels[a], labels[b]]:
                    continue
                ra, rb = order[starts[a]:ends[a]], order[starts[b]:ends[b]]
                group_starts.append(n)
                rows.append(np.repeat(ra, len(rb)))
                cols.append(np.tile(rb, len(ra)))
                n += len(ra) * len(rb)
        if not rows:
            self.enabled = False
            return
        self._rows = np.concatenate(rows)
        self._cols = np.concatenate(cols)
        self._flat = self._rows * self.k + self._cols
        self._group_starts = np.asarray(group_starts, dtype=np.int64)
        self._group_sizes = np.diff(np.append(self._group_starts, n))

    def empty(self) -> SelfContactMap:
        return SelfContactMap(np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0), np.zeros((0, 3)))

    def __call__(self, points: np.ndarray) -> SelfContactMap:
        """Pairs for the selected source points (K, 3) of one frame (robot-scaled metres)."""
        if not self.enabled:
            return self.empty()
        st = self.settings
        P = np.asarray(points, dtype=float)
        # float32 squared distances (half the memory traffic), centred (|p|^2 ~ 1 m^2, so the float32
        # rounding of d^2 is ~1e-7 m^2), as ONE product [p, |p|^2, 1] [-2p, 1, |p|^2]^T (the scaling
        # and the two broadcast additions were three more passes over the K x K matrix); read at
        # the allowed entries only
        C = (P - P.mean(axis=0)).astype(np.float32)
        lhs = np.ones((self.k, 5), np.float32)
        rhs = np.ones((self.k, 5), np.float32)
        lhs[:, :3] = C
        rhs[:, :3] = -2.0 * C
        lhs[:, 3] = rhs[:, 4] = np.einsum("ij,ij->i", C, C)
        d2_all = (lhs @ rhs.T).ravel()[self._flat]  # may round below 0 for (near) coincident points
        # global threshold top-k
        hit = np.flatnonzero(d2_all <= st.tau * st.tau)
        ia, ib, d2 = self._rows[hit], self._cols[hit], np.maximum(d2_all[hit], 0.0)
        if len(d2) > st.self_topk:
            # the k closest (argpartition, O(n)); ties at the k-th distance resolved by index order
            kth = np.partition(d2, st.self_topk - 1)[st.self_topk - 1]
            cand = np.flatnonzero(d2 <= kth)
            keep = cand[np.lexsort((ib[cand], ia[cand], d2[cand]))[: st.self_topk]]
            ia, ib, d2 = ia[keep], ib[keep], d2[keep]
        w = np.ones(len(ia))
        # closest pair of every allowed segment pair: group minima, then each group's first entry
        # attaining it (the first such entry at or after the group's start)
        cd = np.minimum.reduceat(d2_all, self._group_starts)
        at_min = np.flatnonzero(d2_all == np.repeat(cd, self._group_sizes))
        first = at_min[np.searchsorted(at_min, self._group_starts)]
        ca, cb = self._rows[first], self._cols[first]
        cd = np.maximum(cd, 0.0)
        rank = np.empty(len(cd))
        rank[np.argsort(cd, kind="stable")] = np.arange(len(cd))
        cw = 1.0 - (1.0 - st.self_rank_min) * rank / max(len(cd) - 1, 1)
        # union; a duplicate keeps the larger weight
        A_ = np.concatenate([ia, ca])
        B_ = np.concatenate([ib, cb])
        W = np.concatenate([w, cw])
        key = A_ * self.k + B_
        srt = np.lexsort((-W, key))
        _, first = np.unique(key[srt], return_index=True)
        sel = srt[first]
        a_orig, b_orig = A_[sel], B_[sel]
        diff = P[a_orig] - P[b_orig]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        dirs = diff / np.maximum(d, 1e-12)[:, None]
        dirs[d < 1e-12] = 0.0
        return SelfContactMap(np.stack([a_orig, b_orig], axis=1), d, W[sel], dirs)
