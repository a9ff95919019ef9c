"""``optimizer.step()`` for the fused Adam, without the optimizer's per-call overhead.

For a small network (CartPole's 128×128 MLP) ``torch.optim.Adam.step`` spends most of its time
in Python around the one fused kernel: the profiler hook, grouping tensors by device and
dtype, lazy-state checks (measured in docs/speed.md). :class:`AdamStep` calls the same two
kernels ``torch.optim.Adam`` calls on its fused CPU path (``_foreach_add_`` on the step
counters, then ``_fused_adam_``) with the optimizer's own state tensors, so the numbers are
identical and ``optimizer.state_dict()`` / checkpoints are unchanged. Anything outside the
plain case (not fused, several parameter groups, amsgrad, a parameter without a gradient, the
first step, which creates the state) goes through ``optimizer.step()``; so does everything
after the direct call fails once (a torch whose private kernel changed).
"""

from __future__ import annotations

from typing import Any

import torch


class AdamStep:
    """``AdamStep(optimizer)()`` is ``optimizer.step()`` for a ``torch.optim.Adam``."""

    def __init__(self, optimizer: torch.optim.Optimizer) -> None:
        self.optimizer = optimizer
        groups = optimizer.param_groups
        g = groups[0] if groups else {}
        self.direct = (isinstance(optimizer, torch.optim.Adam) and len(groups) == 1
                       and bool(g.get("fused")) and not g.get("amsgrad")
                       and not g.get("maximize") and not g.get("capturable")
                       and not g.get("decoupled_weight_decay")
                       and hasattr(torch, "_fused_adam_"))
        self._cached: tuple[Any, tuple[list[torch.Tensor], ...]] | None = None

    def __call__(self) -> None:
        if not self.direct or not self._step():
            self.optimizer.step()

    def _state_lists(self, params: list[torch.Tensor]) -> tuple[list[torch.Tensor], ...] | None:
        """(exp_avgs, exp_avg_sqs, steps), rebuilt only when the optimizer's state object
        changes (``load_state_dict`` replaces it)."""
        state = self.optimizer.state
        if self._cached is not None and self._cached[0] is state:
            return self._cached[1]
        if len(state) < len(params):
            return None  # the first step creates the state
        per = [state[p] for p in params]
        lists = ([s["exp_avg"] for s in per], [s["exp_avg_sq"] for s in per],
                 [s["step"] for s in per])
        self._cached = (state, lists)
        return lists

    def _step(self) -> bool:
        group: dict[str, Any] = self.optimizer.param_groups[0]
        params: list[torch.Tensor] = group["params"]
        lists = self._state_lists(params)
        if lists is None:
            return False
        grads = [p.grad for p in params]
        if any(x is None for x in grads):
            return False
        exp_avgs, exp_avg_sqs, steps = lists
        beta1, beta2 = group["betas"]
        try:
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs,  # type: ignore[arg-type]
                               [], steps, amsgrad=False,
                               lr=float(group["lr"]), beta1=float(beta1), beta2=float(beta2),
                               weight_decay=float(group["weight_decay"]),
                               eps=float(group["eps"]), maximize=False, grad_scale=None,
                               found_inf=None)
        except (TypeError, RuntimeError):
            torch._foreach_sub_(steps, 1)
            self.direct = False
            return False
        return True
