"""The estimators of the Lipschitz feedback: per dimension over one trajectory (the
paper's Eq. 2), the discounted returns of mode ``"return"``, a whole dataset's constant
(Definition 1) and the spectral-norm bound of a critic.

Plain tensor functions, no torchrl: the collector-facing monitor
(:mod:`lesr_torchrl.monitor.lipschitz`, which re-exports each of them) calls them on
every complete trajectory, a script on any array.
"""

from __future__ import annotations

import math

import numpy as np
import torch

__all__ = [
    "DEFAULT_EPS",
    "DEFAULT_TAU",
    "dataset_lipschitz",
    "discounted_returns",
    "spectral_norm_bound",
    "trajectory_lipschitz",
]

_EXACT = "donot_use_mm_for_euclid_dist"  # the matmul path loses near-identical points

# Added to every gap |x_(k+1) - x_k| (design contract): tied values of a dimension with
# different rewards give |dr| / eps instead of a division by zero. 1e-6 is far below the
# spread of any MuJoCo / robotics state dimension over a trajectory.
DEFAULT_EPS = 1e-6
# Weight of the running value in C <- tau * C + (1 - tau) * C_T (paper Eq. 3). The paper
# gives no value; 0.9 averages over roughly the last ten trajectories.
DEFAULT_TAU = 0.9


def trajectory_lipschitz(
    states: torch.Tensor, rewards: torch.Tensor, *, eps: float = DEFAULT_EPS
) -> torch.Tensor:
    """Per-dimension Lipschitz constant of one trajectory (paper Eq. 2).

    For each dimension i: sort the trajectory by ``states[:, i]`` and take
    ``max_k |r_(k+1) - r_k| / (|x_(k+1) - x_k| + eps)``. Tied values are treated as one
    group so the result does not depend on the order of ties: within a group of equal
    ``x`` the value is ``(max r - min r) / eps``, between consecutive groups the largest
    reward difference across them over ``gap + eps``. This equals the all-pairs
    ``max_(j,k) |r_j - r_k| / (|x_j - x_k| + eps)`` (exactly when ``eps = 0`` for the
    pairs with distinct values; within ``(k - 1) * eps / gap`` relative otherwise).
    Vectorized: one sort over all dimensions, no loop over steps.

    Args:
        states: ``[T, D]`` states.
        rewards: ``[T]`` rewards (``[T, 1]`` accepted).
        eps: added to each gap.

    Returns:
        ``[D]`` float64; zeros when ``T < 2``.

    Examples:
        >>> x = torch.tensor([[0.0], [1.0], [3.0]])
        >>> trajectory_lipschitz(x, torch.tensor([0.0, 2.0, 3.0]), eps=0.0)
        tensor([2.], dtype=torch.float64)
    """
    x = torch.as_tensor(states).to(torch.float64)
    r = torch.as_tensor(rewards).to(torch.float64).reshape(-1)
    if x.ndim != 2 or x.shape[0] != r.shape[0]:
        raise ValueError(f"states must be [T, D] and rewards [T]; got {x.shape} and {r.shape}")
    t, d = x.shape
    if t < 2:
        return torch.zeros(d, dtype=torch.float64)
    # Lexicographic (x, r) order: sort by r, then a stable sort by x, so that inside a
    # tie group the rewards are ascending (first = min, last = max).
    by_r = torch.argsort(r, stable=True)
    order = by_r[torch.argsort(x[by_r], dim=0, stable=True)]  # [T, D]
    xs = x.gather(0, order)
    rs = r[order]
    new_group = torch.ones_like(xs, dtype=torch.bool)
    new_group[1:] = xs[1:] != xs[:-1]
    gid = torch.cumsum(new_group.long(), 0) - 1  # [T, D] group index per dimension
    n_groups = gid[-1] + 1  # [D]
    gmin = torch.full_like(xs, math.inf).scatter_reduce(0, gid, rs, "amin")
    gmax = torch.full_like(xs, -math.inf).scatter_reduce(0, gid, rs, "amax")
    gx = torch.zeros_like(xs).scatter(0, gid, xs)
    valid = torch.arange(t).unsqueeze(1) < n_groups  # [T, D]
    within = torch.where(valid, (gmax - gmin) / eps if eps > 0 else _inf_if_pos(gmax - gmin), 0.0)
    pair = valid[1:] & valid[:-1]
    cross = torch.maximum((gmax[1:] - gmin[:-1]).abs(), (gmax[:-1] - gmin[1:]).abs())
    across = torch.where(pair, cross / (gx[1:] - gx[:-1] + eps), 0.0)
    return torch.maximum(within.amax(0), across.amax(0))


def _inf_if_pos(spread: torch.Tensor) -> torch.Tensor:
    return torch.where(spread > 0, math.inf, 0.0).to(spread.dtype)


def discounted_returns(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """``G_t = sum_(k >= t) gamma^(k - t) r_k`` over one complete trajectory (float64).

    Vectorized as a reversed cumulative sum of ``gamma^k r_k`` rescaled by
    ``gamma^-t``, in float64; trajectories so long that ``gamma^T`` underflows are done
    in blocks.

    Args:
        rewards: ``[T]`` rewards.
        gamma: discount factor in ``(0, 1]``.

    Examples:
        >>> discounted_returns(torch.tensor([1.0, 1.0, 1.0]), 0.5)
        tensor([1.7500, 1.5000, 1.0000], dtype=torch.float64)
    """
    r = torch.as_tensor(rewards).to(torch.float64).reshape(-1)
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    # Blocks short enough that gamma^-block stays far from overflow.
    block = r.shape[0] if gamma == 1.0 else max(1, int(200.0 / -math.log(gamma)))
    out = torch.empty_like(r)
    carry = torch.zeros((), dtype=torch.float64)
    for end in range(r.shape[0], 0, -block):
        start = max(0, end - block)
        chunk = r[start:end]
        powers = gamma ** torch.arange(chunk.shape[0], dtype=torch.float64)
        tail = torch.flip(torch.cumsum(torch.flip(chunk * powers, [0]), 0), [0]) / powers
        out[start:end] = tail + carry * gamma ** torch.arange(
            chunk.shape[0], 0, -1, dtype=torch.float64
        )
        carry = out[start]
    return out


def spectral_norm_bound(module: torch.nn.Module) -> float:
    """Product of the spectral norms of the module's ``Linear`` weights.

    With 1-Lipschitz activations (ReLU, tanh) this bounds the network's Lipschitz
    constant (the paper's LESR(SN) feedback). Pass one Q-network: for a twin critic
    the product over both networks would not be a bound of either.

    Args:
        module: the critic (any module; its ``torch.nn.Linear`` layers are used, in
            ``module.modules()`` order, including lazy ones once initialized).

    Examples:
        >>> net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 1))
        >>> bound = spectral_norm_bound(net)
        >>> bound > 0
        True
    """
    bound = 1.0
    found = False
    for layer in module.modules():
        if isinstance(layer, torch.nn.Linear) and not isinstance(
            layer.weight, torch.nn.parameter.UninitializedParameter
        ):
            weight = layer.weight.detach().to(torch.float64)
            bound *= float(torch.linalg.matrix_norm(weight, ord=2))
            found = True
    if not found:
        raise ValueError(
            "spectral_norm_bound: the module has no initialized torch.nn.Linear layer; pass "
            "the critic network (run one forward pass first if it uses lazy layers)"
        )
    return bound


def dataset_lipschitz(
    x: torch.Tensor | np.ndarray,
    y: torch.Tensor | np.ndarray,
    *,
    exact_max: int = 4096,
    k: int = 10,
    chunk: int = 1024,
    neighbours: str = "auto",
) -> float:
    """Global Lipschitz constant of a dataset: ``sup ||y_i - y_j|| / ||x_i - x_j||``.

    The paper's Definition 1 (Figure 3: states or ``F(s)`` against rewards). Pairs of
    identical states are left out (the ratio is undefined). Up to ``exact_max`` points
    every pair is compared (chunked, so memory stays ``chunk x N``). Above that the
    supremum is estimated over each point's ``k`` nearest neighbours in state space
    (the supremum of a smooth-ish map is reached on close pairs): with scikit-learn
    installed by a KD-tree / ball tree, else by chunked ``torch.cdist`` top-k (both
    give the same neighbours up to ties). The estimate is a lower bound of the exact
    value.

    Args:
        x: ``[N, D]`` states.
        y: ``[N]`` or ``[N, m]`` labels (rewards).
        exact_max: largest N computed exactly.
        k: neighbours per point for the approximation.
        chunk: rows per block of the pairwise computations.
        neighbours: ``"auto"`` (scikit-learn when installed), ``"sklearn"`` or ``"torch"``.

    Examples:
        >>> x = torch.tensor([[0.0], [1.0], [3.0]])
        >>> dataset_lipschitz(x, torch.tensor([0.0, 2.0, 3.0]))
        2.0
    """
    xs = torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x)
    xs = xs.to(torch.float64).reshape(xs.shape[0], -1)
    ys = torch.as_tensor(np.asarray(y) if not isinstance(y, torch.Tensor) else y)
    ys = ys.to(torch.float64).reshape(xs.shape[0], -1)
    n = xs.shape[0]
    if n < 2:
        return 0.0
    if n <= exact_max:
        best = 0.0
        for start in range(0, n, chunk):
            dx = torch.cdist(xs[start : start + chunk], xs, compute_mode=_EXACT)
            dy = torch.cdist(ys[start : start + chunk], ys, compute_mode=_EXACT)
            ratio = torch.where(dx > 0, dy / dx.clamp_min(1e-300), 0.0)
            best = max(best, float(ratio.max()))
        return best
    k = min(k, n - 1)
    if neighbours not in ("auto", "sklearn", "torch"):
        raise ValueError(f"neighbours must be 'auto', 'sklearn' or 'torch', got {neighbours!r}")
    idx = _nearest(xs, k, chunk, neighbours)  # [N, k]
    dx = (xs.unsqueeze(1) - xs[idx]).norm(dim=-1)
    dy = (ys.unsqueeze(1) - ys[idx]).norm(dim=-1)
    ratio = torch.where(dx > 0, dy / dx.clamp_min(1e-300), 0.0)
    return float(ratio.max())


def _nearest(xs: torch.Tensor, k: int, chunk: int, method: str) -> torch.Tensor:
    """Indices of each point's k nearest other points, ``[N, k]``."""
    if method != "torch":
        try:
            from sklearn.neighbors import NearestNeighbors
        except ImportError:
            if method == "sklearn":
                raise ImportError(
                    "neighbours='sklearn' needs scikit-learn: pip install scikit-learn, or "
                    "pass neighbours='torch'"
                ) from None
        else:
            tree = NearestNeighbors(n_neighbors=k + 1).fit(xs.numpy())
            idx = tree.kneighbors(xs.numpy(), return_distance=False)
            own = idx == np.arange(xs.shape[0])[:, None]
            # Drop the point itself (usually column 0, not always when duplicates exist).
            keep = np.where(own.any(1, keepdims=True), ~own, np.arange(k + 1) < k)
            return torch.from_numpy(idx[keep].reshape(xs.shape[0], k))
    out = []
    for start in range(0, xs.shape[0], chunk):
        dist = torch.cdist(xs[start : start + chunk], xs, compute_mode=_EXACT)
        rows = torch.arange(start, start + dist.shape[0])
        dist[torch.arange(dist.shape[0]), rows] = math.inf  # not itself
        out.append(dist.topk(k, largest=False).indices)
    return torch.cat(out)
