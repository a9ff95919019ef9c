"""bf16's rounding on fp32 kernels: ``precision="bf16-rounded"``.

Why it exists: on Breakout, the follower-taught agent whose update ran in bf16 autocast held
up under sticky actions better than the same seeds trained in fp32 (docs/experiment.md, "The
spread follows the arithmetic"), and the CPUs without native bf16 (the Intel Xeon without
``avx512_bf16``, AMD Zen 2) compute bf16 autocast ~2.7× slower than fp32 (docs/speed.md). This
mode gives an fp32 CPU bf16's *numbers* at fp32's *speed*: inside :class:`Bf16Rounding` every
matrix product of the update (convolutions, linear layers, matmuls — the ops CPU autocast runs
in bf16) reads its operands rounded to bfloat16 (8 significant bits, round to nearest even),
computes in float32 with the usual fp32 kernels, and has its result rounded to bf16, as
autocast's bf16 output is. The backward pass rounds each gradient the rounding passes back
(the gradient of a bf16 tensor is bf16 under autocast): in the forward direction
``round(x)``, in the backward direction ``round(g)``. What stays float32, as under autocast:
the weights themselves, Adam's state, the TD target, the loss, and every other op.

It is an emulation of autocast's arithmetic, not a replay of it: autocast's kernels
accumulate in their own order and round some intermediate sums, so the two give numbers of
the same precision, not the same numbers (``tests/agents/test_rounding.py`` checks the Q
values agree with autocast's within bf16's rounding, and differ from fp32's by as much).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from torch.overrides import TorchFunctionMode


class _Round(torch.autograd.Function):
    """Round a float32 tensor to bf16 precision (and back to float32); the gradient, too."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor) -> torch.Tensor:  # noqa: ARG004
        return x.to(torch.bfloat16).to(x.dtype)

    @staticmethod
    def backward(ctx: Any, g: torch.Tensor) -> torch.Tensor:  # noqa: ARG004
        return g.to(torch.bfloat16).to(g.dtype)


def round_bf16(x: Any) -> Any:
    """``x`` rounded to bf16 precision if it is a float32 tensor, else ``x`` unchanged."""
    if isinstance(x, torch.Tensor) and x.dtype == torch.float32:
        return _Round.apply(x)
    return x


ROUNDED: frozenset[Callable[..., Any]] = frozenset({
    F.conv1d, F.conv2d, F.conv3d, F.conv_transpose1d, F.conv_transpose2d, F.conv_transpose3d,
    F.linear, F.bilinear, torch.matmul, torch.mm, torch.bmm, torch.addmm, torch.baddbmm,
    torch.addbmm, torch.Tensor.__matmul__, torch.Tensor.matmul, torch.Tensor.mm,
    torch.Tensor.bmm,
})
"""The ops whose operands and result are rounded: those CPU autocast computes in bf16."""


class Bf16Rounding(TorchFunctionMode):
    """``with Bf16Rounding(): ...``: every op of :data:`ROUNDED` called inside reads bf16-rounded
    float32 operands and returns a bf16-rounded float32 result (see the module docstring).
    Other ops and non-float32 tensors pass untouched."""

    def __torch_function__(self, func: Callable[..., Any], types: Sequence[type],
                           args: Sequence[Any] = (), kwargs: Mapping[str, Any] | None = None
                           ) -> Any:
        kwargs = kwargs or {}
        if func not in ROUNDED:
            return func(*args, **kwargs)
        out = func(*(round_bf16(a) for a in args),
                   **{k: round_bf16(v) for k, v in kwargs.items()})
        return round_bf16(out)
