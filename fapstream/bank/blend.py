"""The compiled inner loop that turns region weights into a mesh (runs once per rendered frame)."""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def blend_regions(disp, regions, w, used, out):
    """out (V, 3) += sum over used entries k of (sum_r regions[v, r] * w[r, k]) * disp[k, v].

    disp (K, V, 3) float32, regions (V, R), w (R, K); one pass over the vertices, touching only the
    entries with a weight (solutions are sparse).
    """
    V = out.shape[0]
    R = regions.shape[1]
    n = used.shape[0]
    for v in range(V):
        ax = 0.0
        ay = 0.0
        az = 0.0
        for j in range(n):
            k = used[j]
            f = 0.0
            for r in range(R):
                f += regions[v, r] * w[r, k]
            if f != 0.0:
                ax += f * disp[k, v, 0]
                ay += f * disp[k, v, 1]
                az += f * disp[k, v, 2]
        out[v, 0] += ax
        out[v, 1] += ay
        out[v, 2] += az
