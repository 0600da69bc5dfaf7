"""The ink (mark) model of the wipe family: what MuJoCo does not simulate, driven by what it does.

The marked region is a grid of cells fixed on the object's surface, each with an ink level in [0, 1]
(1 = fully marked). Once per control step, after physics:

1. Contact patch. Every cell's position is expressed in the frame of the tool's sponge head (a box
   on a sprung slide joint: the joint's compression delta is the sponge's compression). A cell lies
   in the contact patch when it is inside the footprint of the face and closer to the compressed
   face than delta, i.e. inside the volume the uncompressed sponge would occupy: the sponge
   conforms there. On a flat surface the whole face touches at any force; on a curve of radius R
   the patch half-width is about ``sqrt(2 R delta)``, so it grows with the force, and it follows
   the real tool pose, tilt included.
2. Sliding. The tangential displacement of each patch cell relative to the head since the previous
   step (the head-frame x/y motion of the cell) is the distance the sponge rubbed over it.
3. Erasing. If the sponge's pressing force lies inside the object's force band, each patch cell
   loses ink in proportion to the distance rubbed: ``ink -= slide / erase_length``. The pressing
   force is the sponge's spring force (stiffness x compression) while its head touches the object
   (MuJoCo contacts between the head and the object's geoms, their normal forces read from the
   constraint solver): the compression integrates the contact force over the substeps, where the
   contact force of the last substep alone chatters. Below the band the sponge only glides over
   the ink (no progress); above it nothing is erased either and the task's excess-force rule fires
   when the overload lasts (see ``WipeTask``).

Everything is vectorised over the cells (a few hundred); nothing loops in Python per cell.
"""

from __future__ import annotations

import numpy as np


class InkLayer:
    """Ink levels of the mark cells and the erase rule.

    ``cells`` (n, 3) are the cell centres in the object frame.
    """

    ERASED_BELOW = 0.05  # a cell counts as erased once its ink is under 5 % of the original

    def __init__(self, cells: np.ndarray, erase_length_m: float, force_band: tuple[float, float]):
        self.cells = np.asarray(cells, float)
        self.n = len(self.cells)
        self.erase_length = float(erase_length_m)
        self.force_band = (float(force_band[0]), float(force_band[1]))
        self.ink = np.zeros(self.n)
        self.marked = np.zeros(self.n, bool)
        self._prev = np.zeros((self.n, 2))
        self._prev_valid = np.zeros(self.n, bool)
        self.patch = np.zeros(self.n, bool)
        self.last_erased = 0.0
        self._n_marked = 0
        self._n_erased = 0
        self._ink_left = 0.0

    def reset(self, marked: np.ndarray) -> None:
        self.marked = np.asarray(marked, bool).copy()
        self.ink = self.marked.astype(float)
        self._prev_valid[:] = False
        self.patch[:] = False
        self.last_erased = 0.0
        self._n_marked = int(self.marked.sum())
        self._n_erased = 0
        self._ink_left = float(self._n_marked)

    def cells_in_head(self, obj_pos, obj_mat, head_pos, head_mat) -> np.ndarray:
        """Cell centres in the head frame (n, 3): one (n, 3) x (3, 3) product."""
        head_mat = np.asarray(head_mat)
        rot = np.asarray(obj_mat).T @ head_mat
        return self.cells @ rot + (np.asarray(obj_pos) - head_pos) @ head_mat

    def step(
        self, q_head: np.ndarray | None, head_half, normal_force: float, compression_m: float
    ) -> float:
        """Advances the ink by one control step; returns the ink removed this step (cell units).

        ``q_head``: cell positions in the head frame (n, 3), the head's working face at
        ``z = +head_half[2]`` (may be None when ``normal_force`` is 0); ``normal_force``:
        tool-surface normal force (N);
        ``compression_m``: the sponge's compression (m).
        """
        self.last_erased = 0.0
        if normal_force <= 0.0:  # no contact: no patch, and no sliding history to keep
            self.patch[:] = False
            self._prev_valid[:] = False
            return 0.0
        hx, hy, hz = head_half
        x, y, z = q_head[:, 0], q_head[:, 1], q_head[:, 2]
        patch = (np.abs(x) < hx) & (np.abs(y) < hy) & (z < hz + compression_m + 1e-4) & (z > -hz)
        lo, hi = self.force_band
        removed = 0.0
        if lo <= normal_force <= hi:
            rub = np.flatnonzero(patch & self._prev_valid & (self.ink > 0.0))
            if rub.size:
                d = q_head[rub, :2] - self._prev[rub]
                slide = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
                before = self.ink[rub]
                after = np.maximum(0.0, before - slide / self.erase_length)
                self.ink[rub] = after
                removed = float((before - after).sum())
                self._ink_left -= removed
                self._n_erased += int(
                    np.count_nonzero((before >= self.ERASED_BELOW) & (after < self.ERASED_BELOW))
                )
        self._prev[:] = q_head[:, :2]
        self._prev_valid = patch
        self.patch = patch
        self.last_erased = removed
        return removed

    # -- read-outs -----------------------------------------------------------------------------
    def distance_to_ink(self, obj_pos, obj_mat, point) -> float:
        """Distance (m) from a world point to the nearest cell still inked (0 once none is)."""
        left = self.marked & (self.ink >= self.ERASED_BELOW)
        if not left.any():
            return 0.0
        local = (np.asarray(point) - np.asarray(obj_pos)) @ np.asarray(obj_mat)
        return float(np.sqrt(((self.cells[left] - local) ** 2).sum(axis=1).min()))

    @property
    def erased_fraction(self) -> float:
        """Fraction of marked cells whose ink is gone (below 5 % of the original)."""
        return 1.0 if self._n_marked == 0 else self._n_erased / self._n_marked

    @property
    def ink_removed(self) -> float:
        """Mean fraction of the marked ink removed (a smoother progress measure)."""
        return 1.0 if self._n_marked == 0 else 1.0 - self._ink_left / self._n_marked


def scribble(
    n_u: int, n_v: int, rng: np.random.Generator, strokes: int | None = None
) -> np.ndarray:
    """A random hand-drawn-looking mark pattern on an n_u x n_v grid (bool, u-major).

    Each stroke is a smooth curve across the band, v = a + b sin(2 pi f u + phase), a few cells
    thick; at least a quarter of the grid ends up marked.
    """
    uu, vv = np.meshgrid(np.linspace(0, 1, n_u), np.linspace(0, 1, n_v), indexing="ij")
    marked = np.zeros((n_u, n_v), bool)
    k = int(strokes if strokes is not None else rng.integers(3, 6))
    for _ in range(64):
        for _ in range(k):
            a = rng.uniform(0.15, 0.85)
            b = rng.uniform(0.05, 0.3)
            f = rng.uniform(0.5, 1.5)
            ph = rng.uniform(0, 2 * np.pi)
            w = rng.uniform(0.08, 0.16)
            u0, u1 = np.sort(rng.uniform(0.0, 1.0, 2))
            u0, u1 = min(u0, 0.2), max(u1, 0.8)
            curve = a + b * np.sin(2 * np.pi * f * uu + ph)
            marked |= (np.abs(vv - curve) < w) & (uu >= u0) & (uu <= u1)
        if marked.mean() >= 0.25:
            break
    return marked.ravel()
