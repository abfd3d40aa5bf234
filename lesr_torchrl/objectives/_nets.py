"""Small network pieces shared by the algorithm builders."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from lesr_torchrl import _versions

__all__ = [
    "DirectWriteModule",
    "ScaledTanh",
    "action_bounds",
    "mlp",
    "qvalue_module",
    "tanh_normal_actor",
]


class ScaledTanh(nn.Module):
    """``loc + scale * tanh(x)``: maps a network output onto the action box.

    For the symmetric boxes of MuJoCo this is Fujimoto's ``max_action * tanh(x)``.

    Args:
        low: lower action bound, shape ``[action_dim]``.
        high: upper action bound, shape ``[action_dim]``.

    Examples:
        >>> m = ScaledTanh(torch.tensor([-2.0]), torch.tensor([2.0]))
        >>> m(torch.tensor([[100.0]]))
        tensor([[2.]])
    """

    def __init__(self, low: torch.Tensor, high: torch.Tensor) -> None:
        super().__init__()
        low = torch.as_tensor(low, dtype=torch.float32)
        high = torch.as_tensor(high, dtype=torch.float32)
        self.register_buffer("loc", (high + low) / 2)
        self.register_buffer("scale", (high - low) / 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.addcmul(self.loc, self.scale, torch.tanh(x))


def mlp(
    in_dim: int, out_dim: int, hidden: tuple[int, ...], activation: type[nn.Module]
) -> nn.Sequential:
    """A plain ``Linear``/activation stack (torchrl's ``MLP`` concatenates inputs).

    Args:
        in_dim: input size (the inputs are concatenated along the last dim).
        out_dim: output size.
        hidden: hidden layer sizes.
        activation: activation class between layers (none after the last).

    Examples:
        >>> mlp(3, 1, (8, 8), nn.ReLU)(torch.zeros(2, 3)).shape
        torch.Size([2, 1])
    """
    from torchrl.modules import MLP

    return MLP(
        in_features=in_dim,
        out_features=out_dim,
        num_cells=list(hidden),
        activation_class=activation,
    )


def action_bounds(action_spec) -> tuple[torch.Tensor, torch.Tensor]:
    """``(low, high)`` float32 tensors of a Bounded action spec (or a Composite holding one).

    Args:
        action_spec: the env's ``action_spec`` (``Bounded``), or ``full_action_spec``.

    Examples:
        >>> from torchrl.data import Bounded
        >>> action_bounds(Bounded(-1.0, 1.0, shape=(2,)))[1]
        tensor([1., 1.])
    """
    from torchrl.data import Bounded, Composite

    if isinstance(action_spec, Composite):
        action_spec = action_spec["action"]
    if not isinstance(action_spec, Bounded):
        raise TypeError(
            f"the action spec is {type(action_spec).__name__}, not Bounded: TD3/SAC/PPO here "
            "need a box action space with finite bounds"
        )
    low = action_spec.space.low.to(torch.float32)
    high = action_spec.space.high.to(torch.float32)
    while low.ndim > 1:  # batched envs: every env shares the box
        low, high = low[0], high[0]
    return low, high


class DirectWriteModule(TensorDictModule):
    """A ``TensorDictModule`` whose tensor outputs are written to the tensordict directly.

    tensordict 0.14's ``TensorDictModule`` passes every output through
    ``TensorDict.from_any``, which calls ``importlib.util.find_spec("pandas")`` each
    time (a file-system scan when pandas is absent), paid once per env step by the
    policy and per evaluation step. Plain tensor outputs need
    none of it; anything else takes the parent's path.

    Examples:
        >>> from tensordict import TensorDict
        >>> m = DirectWriteModule(nn.Linear(2, 1), in_keys=["x"], out_keys=["y"])
        >>> m(TensorDict(x=torch.zeros(3, 2), batch_size=[3]))["y"].shape
        torch.Size([3, 1])
    """

    def _write_to_tensordict(self, tensordict, tensors, tensordict_out=None, out_keys=None):
        if (
            _versions.internals_tested()  # a private hook of the tested tensordict
            and tensordict_out is None
            and self.inplace is True
            and all(isinstance(t, torch.Tensor) for t in tensors)
        ):
            out_keys = self.out_keys_source if out_keys is None else out_keys
            if len(out_keys) != len(tensors):
                raise RuntimeError(
                    f"the module returned {len(tensors)} tensors for out_keys {out_keys}"
                )
            for key, tensor in zip(out_keys, tensors, strict=True):
                if key != "_":
                    tensordict.set(key, tensor)
            return tensordict
        return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)


def tanh_normal_actor(obs_dim: int, action_spec, *, obs_key: str, hidden: tuple[int, ...]):
    """The squashed-Gaussian policy of SAC, REDQ and CrossQ: an MLP to ``loc`` and
    ``scale`` (``NormalParamExtractor``), a ``TanhNormal`` within the action bounds.

    Examples:
        >>> from torchrl.data import Bounded
        >>> actor = tanh_normal_actor(3, Bounded(-1.0, 1.0, (2,)), obs_key="obs", hidden=(8,))
        >>> actor.in_keys, actor.out_keys
        (['obs'], ['loc', 'scale', 'action'])
    """
    from tensordict.nn import NormalParamExtractor
    from torchrl.data import Bounded
    from torchrl.modules import ProbabilisticActor, TanhNormal

    low, high = action_bounds(action_spec)
    net = nn.Sequential(mlp(obs_dim, 2 * low.numel(), hidden, nn.ReLU), NormalParamExtractor())
    return ProbabilisticActor(
        DirectWriteModule(net, in_keys=[obs_key], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=Bounded(low, high, shape=low.shape),
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high},
        return_log_prob=False,
    )


def qvalue_module(net: nn.Module, *, obs_key: str) -> DirectWriteModule:
    """A critic ``net`` of ``[obs, action]`` as the module torchrl's losses call: reads
    ``obs_key`` and ``"action"``, writes ``"state_action_value"``."""
    return DirectWriteModule(net, in_keys=[obs_key, "action"], out_keys=["state_action_value"])
