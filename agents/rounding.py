"""bf16's rounding on fp32 kernels: ``precision="bf16-rounded"``.

Why it exists: to train with bf16 autocast's numbers on a CPU without native bf16 (the Intel
Xeon without ``avx512_bf16``, AMD Zen 2), where autocast itself is emulated and ~2.7× slower
than fp32 (docs/speed.md) — so that a run's arithmetic need not depend on the CPU family, and
to test whether bf16's arithmetic is what made some Breakout agents hold up better under
sticky actions (docs/experiment.md: on fresh games it was not; the mode stays an option,
not a default). It gives an fp32 CPU bf16's *numbers* on fp32 kernels — slower than plain
fp32 (0.65–0.72× its training speed on a Zen 5, docs/benchmarks.md), faster than emulated
autocast where that is 2.7× slower. Inside :class:`Bf16Rounding` every
matrix product of the update (convolutions, linear layers, matmuls — the ops CPU autocast runs
in bf16) reads its operands rounded to bfloat16 (8 significant bits, round to nearest even),
computes in float32 with the usual fp32 kernels, and has its result rounded to bf16, as
autocast's bf16 output is. The backward pass rounds each gradient the rounding passes back
(the gradient of a bf16 tensor is bf16 under autocast): in the forward direction
``round(x)``, in the backward direction ``round(g)``. What stays float32, as under autocast:
the weights themselves, Adam's state, the TD target, the loss, and every other op.

The learner's target network, which bf16 runs as a bf16 *copy* (its weights rounded before
anything is computed from them), runs as a float32 copy holding those rounded weights
(:func:`round_weights_`), so the TD target is bf16's too.

It is an emulation of autocast's arithmetic, not a replay of it: the kernels sum in their own
order, so one Breakout update (the Nature CNN at 105×105) comes out ~1e-4 (gradient) and
~3e-4 (TD target) from bf16's, where fp32's is ~1e-2 and ~3e-3 away; a run, as any run whose
numbers move at all, then follows its own trajectory (``tests/agents/test_rounding.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn
from torch.overrides import TorchFunctionMode


def _bf16(t: torch.Tensor) -> torch.Tensor:
    """``t`` rounded to bf16 precision (round to nearest even), in its own dtype."""
    return t.to(torch.bfloat16).to(t.dtype)


class _Round(torch.autograd.Function):
    """Round a float32 tensor to bf16 precision (and back to float32); the gradient, too."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor) -> torch.Tensor:
        return _bf16(x)

    @staticmethod
    def backward(ctx: Any, g: torch.Tensor) -> torch.Tensor:
        return _bf16(g)


class _RoundGrad(torch.autograd.Function):
    """The identity forward, the gradient rounded to bf16 backward: one use of a tensor whose
    values are exact in bf16 already (so only its gradient needs rounding, per use, as each
    use of a bf16 tensor under autocast gets a bf16 gradient)."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor) -> torch.Tensor:
        return x.view_as(x)

    @staticmethod
    def backward(ctx: Any, g: torch.Tensor) -> torch.Tensor:
        return _bf16(g)


def round_weights_(module: nn.Module) -> nn.Module:
    """Round ``module``'s float32 parameters to bf16 precision in place and mark them exact:
    a float32 copy of what a bf16 copy of the module holds (the learner's target shadow)."""
    with torch.no_grad():
        for p in module.parameters():
            if p.dtype == torch.float32:
                p.copy_(_bf16(p))
                _mark(p)
    return module


_EXACT = "_knowfn_bf16_exact"
"""The mark of a float32 tensor whose every value is already exact in bf16 — cast from 8-bit
integers (a uint8 frame stack: 8 significant bits at most), the rounded result of an op of
:data:`ROUNDED`, what :data:`KEEPS_EXACT` made of one, or rounded weights
(:func:`round_weights_`) — with the tensor's version when it was marked (an in-place change
since then voids it; a change through ``.data`` does not count, so do not make one inside a
region). Rounding such a tensor would change nothing, so the mode does not round its values
again, only, per use, its gradient: the frame stack is the largest operand of an image
network's update, and each layer's input is the previous layer's rounded output after a
ReLU."""
_SMALL_INTS = (torch.uint8, torch.int8, torch.bool)
KEEPS_EXACT: frozenset[Callable[..., Any]] = frozenset({
    F.relu, torch.relu, torch.Tensor.relu, torch.flatten, torch.Tensor.flatten,
    torch.Tensor.view, torch.Tensor.reshape, torch.reshape, torch.Tensor.contiguous,
    F.max_pool1d, F.max_pool2d, F.max_pool3d, torch.Tensor.float,
})
"""Ops whose result holds only values of their first operand (or zeros)."""


def _mark(t: torch.Tensor) -> torch.Tensor:
    if not t.is_inference():  # (inference tensors have no version counter)
        setattr(t, _EXACT, t._version)
    return t


def _is_exact(t: torch.Tensor) -> bool:
    return not t.is_inference() and getattr(t, _EXACT, None) == t._version


ROUNDED: frozenset[Callable[..., Any]] = frozenset({
    F.conv1d, F.conv2d, F.conv3d, F.conv_transpose1d, F.conv_transpose2d, F.conv_transpose3d,
    F.linear, F.prelu, torch.matmul, torch.mm, torch.bmm, torch.addmm, torch.baddbmm,
    torch.addbmm, torch.einsum, torch.tensordot, torch.inner, torch.Tensor.__matmul__,
    torch.Tensor.matmul, torch.Tensor.mm, torch.Tensor.bmm, torch.Tensor.addmm,
    torch.Tensor.baddbmm, torch.Tensor.addbmm, torch.Tensor.inner,
})
"""The ops whose operands and result are rounded: those of CPU autocast's bf16 list that a
Q-network is made of. Exact (autocast's numbers, forward and backward) for chains of them
with ReLUs, flattening and pooling between — the Nature CNN, an MLP. Not emulated: an
elementwise op or a normalisation *between* them, which autocast runs on bf16 tensors and
this mode in float32 (a dueling head's ``v + a - a.mean()``, LayerNorm), recurrent and
attention modules (their inner products are not seen by a function mode)."""


class Bf16Rounding(TorchFunctionMode):
    """``with Bf16Rounding(): ...``: every op of :data:`ROUNDED` called inside reads bf16-rounded
    float32 operands and returns a bf16-rounded float32 result (see the module docstring).
    Other ops and non-float32 tensors pass untouched.

    Two shortcuts: a tensor known to be exact in bf16 already (:data:`_EXACT`) is not
    rounded again — which changes no number, since each use that needs a gradient still
    rounds its own gradient (:class:`_RoundGrad`) — and a parameter is rounded once per
    region and version, as autocast's weight cache casts it once: its uses share one
    rounding, so a parameter read twice gets autocast's gradient (the sum of the uses'
    rounded gradients, rounded once), and the online weights serve the forward with grad and
    Double DQN's no-grad forward after it for the price of one rounding."""

    def __init__(self) -> None:
        super().__init__()
        self._params: dict[int, tuple[torch.Tensor, int, bool, torch.Tensor]] = {}

    def __torch_function__(self, func: Callable[..., Any], types: Sequence[type],
                           args: Sequence[Any] = (), kwargs: Mapping[str, Any] | None = None
                           ) -> Any:
        kwargs = kwargs or {}
        if func not in ROUNDED:
            out = func(*args, **kwargs)
            if isinstance(out, torch.Tensor) and out.dtype == torch.float32 and args \
                    and isinstance(args[0], torch.Tensor) and (
                        (func is torch.Tensor.to and args[0].dtype in _SMALL_INTS)
                        or (func in KEEPS_EXACT and _is_exact(args[0]))):
                _mark(out)
            return out
        out = func(*(self._round(a) for a in args),
                   **{k: self._round(v) for k, v in kwargs.items()})
        return _mark(_Round.apply(out)) if isinstance(out, torch.Tensor) \
            and out.dtype == torch.float32 else out

    def _round(self, x: Any) -> Any:
        if not isinstance(x, torch.Tensor) or x.dtype != torch.float32:
            return x
        grad = torch.is_grad_enabled() and x.requires_grad
        if _is_exact(x):
            return _RoundGrad.apply(x) if grad else x
        if not isinstance(x, nn.Parameter):
            return _Round.apply(x)
        hit = self._params.get(id(x))
        if hit is not None and hit[0] is x and hit[1] == x._version and (hit[2] or not grad):
            return _RoundGrad.apply(hit[3]) if grad else hit[3]
        rounded = _Round.apply(x)
        self._params[id(x)] = (x, x._version, grad, rounded)
        return _RoundGrad.apply(rounded) if grad else rounded
