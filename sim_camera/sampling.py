"""Sub-pixel sampling: where inside a pixel the renderers' rays go.

A pixel is sampled at the centres of an ``n x n`` grid of equal cells (stratified sampling).
The kernels (:mod:`wmrlab.sim_camera.kernels`) interpolate the rays precomputed at the four pixel
corners bilinearly, so a sample position is handed to them as its four corner weights
(top-left, top-right, bottom-left, bottom-right). The order of the positions matters for
motion blur: see :func:`spread_order` and :mod:`wmrlab.sim_camera.blur`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["spread_order", "subsample_weights"]


def spread_order(n: int) -> np.ndarray:
    """Order of the n x n subsample grid for interleaved space-time sampling.

    Positions come in point-symmetric pairs (a position, then its mirror through the pixel
    centre), the pairs in greedy farthest-point order (toroidal distance). Any run of whole
    pairs therefore has its centroid exactly at the pixel centre, so the time samples of a
    moving edge are not correlated with sub-pixel offsets (which would bias the blur
    extent). For odd ``n`` the centre position comes first, on its own.
    """
    pts = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
    index = {tuple(p): i for i, p in enumerate(pts)}
    order: list[int] = []
    if n % 2:
        order.append(index[(n // 2, n // 2)])
    remaining = [i for i in range(len(pts)) if i not in order]
    chosen: list[int] = []
    while remaining:
        if not chosen:
            k = remaining[0]
        else:
            d = np.abs(pts[remaining][:, None, :] - pts[chosen][None, :, :])
            d = np.minimum(d, n - d)
            k = remaining[int(np.argmax((d**2).sum(-1).min(1)))]
        mirror = index[tuple(n - 1 - pts[k])]
        for q in (k, mirror):
            order.append(q)
            chosen.append(q)
            remaining.remove(q)
    return np.array(order)


def subsample_weights(n: int) -> np.ndarray:
    """Bilinear corner weights (tl, tr, bl, br) of n x n stratified subsamples, (n*n, 4).

    Rows are in :func:`spread_order`."""
    f = (np.arange(n) + 0.5) / n
    fv, fu = np.meshgrid(f, f, indexing="ij")
    order = spread_order(n)
    fu = fu.ravel()[order]
    fv = fv.ravel()[order]
    return np.stack([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv], axis=1).astype(
        np.float64
    )
