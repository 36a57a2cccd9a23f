"""A* on a 3-D occupancy grid (26-connected), compiled with Numba; the grid it searches.

`astar(free, cost, shape, start, goal, resolution)` searches the graph whose nodes are the
free cells of a C-ordered (nx, ny, nz) grid (flat index ``(i·ny + j)·nz + k``) and whose
edges join each free cell to its free neighbours among the 26 around it. The edge from a to
b costs

    w(a, b) = ‖b − a‖ · (1 + (cost[a] + cost[b]) / 2),        cost ≥ 0,

so a path's cost is its length [m] plus a length-weighted penalty; the heuristic
h(c) = ‖goal − c‖ (Euclidean, in metres) never exceeds the cost still to go and is consistent
(|h(a) − h(b)| ≤ ‖b − a‖ ≤ w(a, b)), so the first time the goal leaves the open set its
cost is optimal and no node is expanded twice. The open set is a binary heap over flat
indices with a position table (decrease-key in place, no duplicate entries): memory is a
fixed five arrays of the grid's size. Ties (equal f) fall to heap order, which depends only
on the inputs, so the result is deterministic.

The function holds no Python objects (``nogil=True``): a planner thread runs it while the
control loop keeps the GIL.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["astar", "neighbour_offsets"]


def neighbour_offsets() -> np.ndarray:
    """The 26 (di, dj, dk) steps of the neighbourhood, int64 (26, 3), in a fixed order."""
    out = [(di, dj, dk) for di in (-1, 0, 1) for dj in (-1, 0, 1) for dk in (-1, 0, 1) if (di, dj, dk) != (0, 0, 0)]
    return np.array(out, dtype=np.int64)


_OFFSETS = neighbour_offsets()


@njit(cache=True, nogil=True, inline="always")
def _sift_up(heap, key, pos, i):
    node = heap[i]
    k = key[i]
    while i > 0:
        parent = (i - 1) >> 1
        if key[parent] <= k:
            break
        heap[i] = heap[parent]
        key[i] = key[parent]
        pos[heap[i]] = i
        i = parent
    heap[i] = node
    key[i] = k
    pos[node] = i


@njit(cache=True, nogil=True, inline="always")
def _sift_down(heap, key, pos, i, size):
    node = heap[i]
    k = key[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and key[c + 1] < key[c]:
            c += 1
        if key[c] >= k:
            break
        heap[i] = heap[c]
        key[i] = key[c]
        pos[heap[i]] = i
        i = c
    heap[i] = node
    key[i] = k
    pos[node] = i


@njit(cache=True, nogil=True)
def _astar(free, cost, nx, ny, nz, start, goal, res, offsets):
    n = nx * ny * nz
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    pos = np.full(n, -1, dtype=np.int64)  # ≥ 0: slot in the heap; -1: never opened; -2: closed
    heap = np.empty(n, dtype=np.int64)
    key = np.empty(n, dtype=np.float64)
    steps = np.empty(26, dtype=np.float64)
    for m in range(26):
        steps[m] = res * math.sqrt(float(offsets[m, 0] ** 2 + offsets[m, 1] ** 2 + offsets[m, 2] ** 2))
    gi = goal // (ny * nz)
    gj = (goal // nz) % ny
    gk = goal % nz
    empty = np.empty(0, dtype=np.int64)
    if free[start] == 0 or free[goal] == 0:
        return empty, np.inf, 0
    g[start] = 0.0
    si = start // (ny * nz)
    sj = (start // nz) % ny
    sk = start % nz
    heap[0] = start
    key[0] = res * math.sqrt(float((si - gi) ** 2 + (sj - gj) ** 2 + (sk - gk) ** 2))
    pos[start] = 0
    size = 1
    expanded = 0
    while size > 0:
        u = heap[0]
        pos[u] = -2
        size -= 1
        if size > 0:
            heap[0] = heap[size]
            key[0] = key[size]
            pos[heap[0]] = 0
            _sift_down(heap, key, pos, 0, size)
        expanded += 1
        if u == goal:
            break
        ui = u // (ny * nz)
        uj = (u // nz) % ny
        uk = u % nz
        gu = g[u]
        cu = cost[u]
        for m in range(26):
            vi = ui + offsets[m, 0]
            vj = uj + offsets[m, 1]
            vk = uk + offsets[m, 2]
            if vi < 0 or vi >= nx or vj < 0 or vj >= ny or vk < 0 or vk >= nz:
                continue
            v = (vi * ny + vj) * nz + vk
            if free[v] == 0 or pos[v] == -2:
                continue
            nv = gu + steps[m] * (1.0 + 0.5 * (cu + cost[v]))
            if nv < g[v]:
                g[v] = nv
                parent[v] = u
                f = nv + res * math.sqrt(float((vi - gi) ** 2 + (vj - gj) ** 2 + (vk - gk) ** 2))
                if pos[v] >= 0:  # in the open set: decrease its key
                    key[pos[v]] = f
                    _sift_up(heap, key, pos, pos[v])
                else:
                    heap[size] = v
                    key[size] = f
                    pos[v] = size
                    size += 1
                    _sift_up(heap, key, pos, size - 1)
    if not np.isfinite(g[goal]):
        return empty, np.inf, expanded
    count = 1
    c = goal
    while c != start:
        c = parent[c]
        count += 1
    path = np.empty(count, dtype=np.int64)
    c = goal
    for m in range(count - 1, -1, -1):
        path[m] = c
        c = parent[c]
    return path, g[goal], expanded


def astar(free: np.ndarray, cost: np.ndarray, start, goal, resolution: float) -> tuple[np.ndarray, float, int]:
    """Optimal 26-connected path on a grid: (flat cell indices start … goal, cost [m], expansions).

    free: (nx, ny, nz) bool/uint8, True where a cell may be entered; cost: same shape, ≥ 0,
    the penalty factor of the edge cost above; start, goal: (i, j, k) triples or flat indices;
    resolution: the cell edge [m]. No path (goal enclosed, or start/goal not free): an empty
    path and cost inf.
    """
    free = np.asarray(free)
    shape = free.shape
    if len(shape) != 3 or np.asarray(cost).shape != shape:
        raise ValueError(f"free, cost: shapes {free.shape}, {np.asarray(cost).shape}: must be the same (nx, ny, nz)")
    fl = np.ascontiguousarray(free.reshape(-1), dtype=np.uint8)
    cs = np.ascontiguousarray(np.asarray(cost, dtype=np.float64).reshape(-1))
    s = int(np.ravel_multi_index(tuple(int(x) for x in start), shape)) if np.ndim(start) else int(start)
    g = int(np.ravel_multi_index(tuple(int(x) for x in goal), shape)) if np.ndim(goal) else int(goal)
    return _astar(fl, cs, shape[0], shape[1], shape[2], s, g, float(resolution), _OFFSETS)
