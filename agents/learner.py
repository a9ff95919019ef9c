"""The learning half of the DQN: the online and target networks, the optimizer and the loss.

A :class:`Learner` owns everything one gradient update reads and writes, and nothing else: the
online network, the target network (and its bfloat16 shadow when the update runs in bf16),
Adam, and the loss — the TD loss (one-step or :mod:`agents.nstep`) plus the supervised terms:
the imitation of the tutor's labels (:mod:`agents.imitation`) and the large margin on the
tutor's own transitions (:mod:`agents.margin`). Its
surface is :meth:`Learner.step` (one update on a minibatch), :meth:`Learner.next_target` (the
target network's values for a minibatch, which the overlapped loop computes beside the update
in flight), :meth:`Learner.sync_target` and ``state_dict`` / ``load_weights``. Where the
updates run (here, or in a forked child over this very object) is :mod:`agents.updaters`' job;
what the agent acts with and when is :mod:`agents.dqn`'s.

It also decides how the update computes on this machine (bf16 or fp32, channels-last or not:
:func:`choose_precision`, :func:`choose_channels_last`, measured or detected by
:mod:`agents.speed`), since those choices are properties of the update alone.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

from agents import speed
from agents.errors import NonFiniteError
from agents.imitation import imitation_term
from agents.margin import term as margin_term
from agents.networks import draws_random, infer, zero_batch
from agents.optim import AdamStep
from agents.rounding import Bf16Rounding, round_weights_

if TYPE_CHECKING:
    from agents.batch import Batch
    from agents.config import DQNConfig


_ENGINE_BACKWARD: Callable[..., Any] | None = getattr(torch.autograd.graph,
                                                     "_engine_run_backward", None)
"""What ``torch.autograd.backward`` calls once its arguments are normalised (:func:`backward`)."""

_MEAN = 1  # torch's reduction enum for "mean" (torch.nn._reduction.get_enum("mean"))


class UpdateStats(NamedTuple):
    """What one gradient update reports."""

    loss: float
    """The minibatch's loss (TD plus any supervised terms)."""
    q_mean: float
    """Mean Q of the taken actions."""
    imitation: float = 0.0
    """The imitation term's part of ``loss`` (:mod:`agents.imitation`)."""
    labelled: float = 0.0
    """Share of the minibatch with a tutor label."""
    stepped_aside: float = 0.0
    """Share of the labelled transitions the Q-filter left out."""
    pretraining: float = 0.0
    """1.0 for one of pre-training's updates (no Q-filter: :mod:`agents.pretrain`), else 0.
    (A float like the rest: the update process sends the stats as a tuple of floats.)"""


class Learner:
    """``Learner(q_net, config, bf16=..., obs_shape=..., obs_dtype=...)``: see the module
    docstring. ``q_net`` is used as given (already in its memory format); the target network
    is a copy of it."""

    def __init__(self, q_net: nn.Module, config: DQNConfig, *, bf16: bool,
                 obs_shape: tuple[int, ...], obs_dtype: np.dtype[Any],
                 rounded: bool = False) -> None:
        self.config = config
        self.q_net = q_net
        self.bf16 = bf16
        self.rounded = rounded and not bf16
        """Whether the update runs fp32 kernels with bf16's rounding (:mod:`agents.rounding`)."""
        self.target_net = copy.deepcopy(q_net)
        self.target_net.requires_grad_(False)
        self.target_bf16 = self._bf16_shadow(obs_shape, obs_dtype) if bf16 else \
            round_weights_(copy.deepcopy(self.target_net)) if self.rounded else None
        """A bf16 copy of the target network (None unless the update runs in bf16 and the
        network can): cast once per target copy instead of once per update. bf16-rounded:
        a float32 copy holding the bf16 copy's numbers (:func:`agents.rounding.round_weights_`),
        so the TD target is the one bf16 computes (a bf16 module rounds its weights before
        anything else, e.g. the Nature CNN's folded 1/255 scale, is computed from them)."""
        self.draws_random = draws_random(q_net, obs_shape, obs_dtype)
        """Whether the network's forward draws random numbers (then ``auto`` never forks)."""
        self.params = list(q_net.parameters())
        self.optimizer = torch.optim.Adam(self.params, lr=config.lr, eps=config.adam_eps,
                                          fused=config.fused_adam or None)
        self.adam_step = AdamStep(self.optimizer)
        """``optimizer.step()`` without its per-call overhead (:mod:`agents.optim`)."""

    @classmethod
    def build(cls, q_net: nn.Module, config: DQNConfig, plan: speed.SpeedPlan,
              obs_shape: tuple[int, ...], obs_dtype: np.dtype[Any]) -> Learner:
        """A learner for ``q_net`` with the precision and memory format this machine runs its
        update fastest in (:func:`choose_precision`, :func:`choose_channels_last`; ``plan``
        records the choices and why)."""
        has_conv = any(isinstance(m, nn.Conv2d) for m in q_net.modules())
        bf16 = choose_precision(plan, config, q_net, has_conv, obs_shape, obs_dtype)
        rounded = plan.precision == "bf16-rounded"
        if choose_channels_last(plan, config, q_net, has_conv, obs_shape, obs_dtype, bf16,
                                rounded):
            q_net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        return cls(q_net, config, bf16=bf16, obs_shape=obs_shape, obs_dtype=obs_dtype,
                   rounded=rounded)

    def arithmetic(self) -> contextlib.AbstractContextManager[Any]:
        """The region the update's forwards run in: bf16 autocast, bf16's rounding on fp32
        kernels (:mod:`agents.rounding`), or plain fp32."""
        if self.bf16:
            return torch.autocast("cpu", torch.bfloat16)
        return Bf16Rounding() if self.rounded else contextlib.nullcontext()

    @property
    def has_conv(self) -> bool:
        """Whether the network has 2-D convolutions (the speed choices depend on it)."""
        return any(isinstance(m, nn.Conv2d) for m in self.q_net.modules())

    # ------------------------------------------------------------------------- the update
    def next_target(self, b: Batch) -> torch.Tensor:
        """The target network's Q(s', ·) for a minibatch (its bf16 shadow when the update runs
        in bf16). It depends only on the target weights, which change only at target copies,
        so the overlapped loop computes it in its own process, beside the update in flight,
        and hands it over: the same numbers, a forward less for the update process."""
        with torch.no_grad(), self.arithmetic():
            net = self.target_net if self.target_bf16 is None else self.target_bf16
            return infer(net, b.next_obs).float()

    def next_online(self, b: Batch, net: nn.Module) -> torch.Tensor:
        """Double DQN's online Q(s', ·) for a minibatch, from ``net`` (a copy of the online
        weights: the overlapped loop's acting copy, right after an update finished, holds
        exactly the weights the next update starts from), as :meth:`step`'s own no-grad
        forward computes it."""
        with torch.no_grad(), self.arithmetic():
            return infer(net, b.next_obs).float()

    def step(self, b: Batch, margin_coef: float, env_step: int,
             next_target: torch.Tensor | None = None,
             next_online: Callable[[], torch.Tensor] | None = None, *,
             pretraining: bool = False) -> UpdateStats:
        """One gradient update on minibatch ``b``. ``margin_coef``: ``λ b_t`` of the margin
        term (:func:`agents.margin.coefficient`, read when the update was submitted);
        ``env_step``: the step it belongs to (for error messages); ``next_target``:
        :meth:`next_target` of ``b`` when already computed; ``next_online``: returns Double
        DQN's online Q(s', ·) computed elsewhere (called after the forward of s, which it
        overlaps); ``pretraining``: one of pre-training's updates (:mod:`agents.pretrain`),
        whose imitation term runs without the Q-filter and whose stats say so. Reads only
        its arguments, the networks, the optimizer and the config, so it runs as well in a
        forked child."""
        cfg = self.config
        if next_target is None:
            next_target = self.next_target(b)
        # One bf16 autocast region (when self.bf16) for all three forwards, so the online
        # weights are cast to bf16 once per update; the online forward with grad comes first
        # (autocast caches that cast, grad-tracking, for the no-grad forward after it). The
        # target net runs as its bf16 shadow (cast once per target copy). Outputs, the TD
        # target, the loss, gradients and Adam are float32. (bf16-rounded: the same region
        # rounds instead, agents.rounding.)
        with self.arithmetic():
            q_all = self.q_net(b.obs).float()
            with torch.no_grad():
                if cfg.double_dqn:
                    q_next = next_online() if next_online is not None else \
                        infer(self.q_net, b.next_obs).float()
                    if b.next_mask is not None:
                        q_next = q_next.masked_fill(~b.next_mask, -math.inf)
                    next_v = next_target.gather(1, q_next.argmax(1, keepdim=True)).squeeze(1)
                else:
                    if b.next_mask is not None:
                        next_target = next_target.masked_fill(~b.next_mask, -math.inf)
                    next_v = next_target.max(1).values
                discount = cfg.gamma if b.discounts is None else b.discounts  # n-step: γ^K
                target = b.rewards + discount * torch.where(b.dones, 0.0, next_v)
        q_taken = q_all.gather(1, b.actions.unsqueeze(1)).squeeze(1)
        if cfg.loss == "huber":
            # F.smooth_l1_loss's kernel, without its wrapper (a broadcast of equal shapes,
            # checks): the same numbers, measurably cheaper for small networks
            if cfg.huber_delta > 0:
                loss = torch._C._nn.smooth_l1_loss(q_taken, target, _MEAN,  # type: ignore[arg-type]
                                                   cfg.huber_delta)
            else:
                loss = F.smooth_l1_loss(q_taken, target, beta=0.0)
        else:
            loss = F.mse_loss(q_taken, target)
        if cfg.margin_loss > 0.0:  # DQfD large margin on the tutor's transitions
            extra = margin_term(margin_coef, q_all, b, cfg.margin)
            loss = loss if extra is None else loss + extra
        imit = imitation_term(q_all, b, cfg.imitation, cfg.margin,
                              None if pretraining else cfg.qfilter) if cfg.imitation > 0.0 else None
        if imit is not None:  # the tutor's labels on every visited state
            loss = loss + imit.loss
        loss_value = float(loss.item())
        if not math.isfinite(loss_value):
            raise self.diagnose(env_step, loss_value, b.obs, b.rewards, q_taken, target)
        params = self.params
        for p in params:  # optimizer.zero_grad(set_to_none=True), without its dispatch cost
            p.grad = None
        backward(loss)
        if cfg.max_grad_norm is not None:
            clip_grad_norm(params, cfg.max_grad_norm)
        self.adam_step()
        q_mean = float(q_taken.detach().mean())
        phase = 1.0 if pretraining else 0.0
        if imit is None:
            return UpdateStats(loss_value, q_mean, pretraining=phase)
        return UpdateStats(loss_value, q_mean, float(imit.loss.detach()), imit.labelled,
                           imit.stepped_aside, phase)

    def sync_target(self, *, copy_online: bool = True) -> None:
        """The hard target update (online → target), and the target's bf16 shadow."""
        if copy_online:
            self.target_net.load_state_dict(self.q_net.state_dict())
        if self.target_bf16 is not None:
            self.target_bf16.load_state_dict(self.target_net.state_dict())
            if self.rounded:
                round_weights_(self.target_bf16)

    # ------------------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        """The networks' and the optimizer's state dicts (keys ``q_net``, ``target_net``,
        ``optimizer``: the agent's checkpoint keys)."""
        return {"q_net": self.q_net.state_dict(), "target_net": self.target_net.state_dict(),
                "optimizer": self.optimizer.state_dict()}

    def load_weights(self, state: Mapping[str, Any]) -> None:
        """Load ``q_net`` and ``target_net`` from ``state`` (in place: shared memory stays
        shared) and refresh the bf16 shadow; the optimizer is loaded separately. Both
        networks' keys and shapes are compared first: torch copies the tensors that fit before
        it raises on one that does not, so a refused load would leave a mix of two agents."""
        for name, net in (("q_net", self.q_net), ("target_net", self.target_net)):
            mine = {k: tuple(v.shape) for k, v in net.state_dict().items()}
            theirs = {k: tuple(getattr(v, "shape", ())) for k, v in state[name].items()}
            if mine != theirs:
                odd = sorted(set(mine) ^ set(theirs)) or [
                    f"{k} {theirs[k]} there, {mine[k]} here" for k in mine if mine[k] != theirs[k]]
                raise RuntimeError(f"{name}: {', '.join(map(str, odd[:3]))}")
        self.q_net.load_state_dict(state["q_net"])
        self.target_net.load_state_dict(state["target_net"])
        self.sync_target(copy_online=False)

    def weights_finite(self) -> bool:
        return all(bool(torch.isfinite(p).all()) for p in self.q_net.parameters())

    # ------------------------------------------------------------------------- pieces
    def _bf16_shadow(self, obs_shape: tuple[int, ...], dtype: np.dtype[Any]
                     ) -> nn.Module | None:
        """A bf16 copy of the target net (None if this network cannot run in bf16)."""
        shadow = copy.deepcopy(self.target_net).to(torch.bfloat16)
        try:
            with torch.no_grad(), torch.autocast("cpu", torch.bfloat16):
                shadow(zero_batch(2, obs_shape, dtype))
        except (RuntimeError, TypeError):
            return None
        return shadow

    def diagnose(self, step: int, loss: float, obs: torch.Tensor, rewards: torch.Tensor,
                 q: torch.Tensor, target: torch.Tensor) -> NonFiniteError:
        """The error for a non-finite loss, naming its most likely cause."""
        if not torch.isfinite(rewards).all():
            cause, fix = "rewards", "the env returned a NaN/inf reward; fix the env or wrap it"
        elif obs.is_floating_point() and not torch.isfinite(obs).all():
            cause, fix = "observations", "the env returned NaN/inf observations"
        elif not all(torch.isfinite(p).all() for p in self.q_net.parameters()):
            cause, fix = "weights", "the weights diverged; lower lr or set max_grad_norm"
        elif not torch.isfinite(q).all():
            cause, fix = "q_values", "Q-values overflowed; lower lr, set clip_rewards"
        elif not torch.isfinite(target).all():
            cause, fix = "td_target", ("the TD target is non-finite (target network "
                                       "diverged, or a mask forbade every next action)")
        else:
            cause, fix = "loss", "the loss overflowed; lower lr or use the huber loss"
        return NonFiniteError(f"non-finite loss ({loss}) at step {step}: cause: {cause} — "
                              f"{fix}. Nothing was written to a checkpoint.",
                              step=step, cause=cause)


def backward(loss: torch.Tensor) -> None:
    """``loss.backward()`` for a plain scalar float loss, without ``torch.autograd.backward``'s
    argument handling (tuples, ``_make_grads``' shape and nested-tensor checks, a
    ``__torch_function__`` scan): the same engine call with the same seed gradient (a fresh
    ``ones_like(loss)``), so the same gradients, ~40 us less per update — 4% of a CartPole
    step (docs/speed.md). Anything else (a tensor subclass, a functorch transform, a torch
    without the private entry point) goes through ``loss.backward()``."""
    if (_ENGINE_BACKWARD is None or type(loss) is not torch.Tensor or loss.dim() != 0
            or torch._C._are_functorch_transforms_active()):
        loss.backward()
        return
    _ENGINE_BACKWARD((loss,), (torch.ones_like(loss),), False, False, (),
                     allow_unreachable=True, accumulate_grad=True)


def clip_grad_norm(params: list[nn.Parameter], max_norm: float) -> None:
    """``nn.utils.clip_grad_norm_`` (its foreach path: the same arithmetic, so the same
    numbers) without its per-call grouping and checks, which cost more than the clipping for
    a small network."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    # torch's float32 arithmetic, on the host: max_norm / (total + 1e-6), clamped to 1.
    # Multiplying by exactly 1 changes nothing, so that (the usual case) is skipped.
    coef = np.float32(max_norm) / (np.float32(total.item()) + np.float32(1e-6))
    if coef < 1.0:
        torch._foreach_mul_(grads, float(coef))


# ----------------------------------------------------------------------------- speed choices
def choose_precision(plan: speed.SpeedPlan, config: DQNConfig, net: nn.Module, has_conv: bool,
                     obs_shape: tuple[int, ...], dtype: np.dtype[Any]) -> bool:
    """bf16 autocast for the update: only for convolutional networks, and only where the
    CPU computes bf16 natively (its flags; a cached micro-benchmark where they can't be
    read). Records the choice and why in ``plan``. See :mod:`agents.speed`."""
    if config.precision != "auto" or not has_conv:
        plan.precision = config.precision if config.precision != "auto" else "fp32"
        plan.precision_why = f"precision={config.precision}" if config.precision != "auto" \
            else "no convolutions"
        return config.precision == "bf16"
    native = speed.native_bf16()
    if native is not None:
        plan.precision = "bf16" if native else "fp32"
        plan.precision_why = ("the CPU has native bf16" if native else
                              "the CPU has no avx512_bf16/amx_bf16: bf16 would be emulated")
        return native
    choice, secs, cached = speed.measured_choice(
        speed.machine_key("precision", repr(net), obs_shape, config.batch_size),
        {v: speed.update_probe(net, obs_shape, dtype, config.batch_size,
                               bf16=v == "bf16", channels_last=False)
         for v in ("fp32", "bf16")}, repeats=2)  # emulated bf16 is ~2x: plain to see
    plan.precision = choice
    plan.precision_why = _measured_why(secs, cached)
    return choice == "bf16"


def choose_channels_last(plan: speed.SpeedPlan, config: DQNConfig, net: nn.Module,
                         has_conv: bool, obs_shape: tuple[int, ...], dtype: np.dtype[Any],
                         bf16: bool, rounded: bool = False) -> bool:
    """channels_last for convolutional networks: as configured, or (``auto``) whichever
    layout a cached micro-benchmark of this network's update, in its precision, found faster
    on this machine."""
    if not has_conv:
        return False
    if config.channels_last != "auto":
        plan.channels_last = config.channels_last == "on"
        plan.channels_last_why = f"channels_last={config.channels_last}"
        return plan.channels_last
    choice, secs, cached = speed.measured_choice(
        speed.machine_key("channels_last", repr(net), obs_shape, config.batch_size,
                          "bf16-rounded" if rounded else bf16),
        {v: speed.update_probe(net, obs_shape, dtype, config.batch_size, bf16=bf16,
                               channels_last=v == "channels_last", rounded=rounded)
         for v in ("channels_last", "NCHW")})
    plan.channels_last = choice == "channels_last"
    plan.channels_last_why = _measured_why(secs, cached)
    return plan.channels_last


def flush_denormal_is_on() -> bool:
    """Whether this thread flushes denormal floats to zero (torch has a setter, no getter):
    a denormal times one is zero exactly when flushing is on."""
    return bool((torch.tensor([1e-39], dtype=torch.float32) * 1.0)[0] == 0.0)


class LoopSettings:
    """Torch's thread count and denormal flushing for one ``learn()`` call: applied when made,
    put back as they were by :meth:`restore` (torch's settings are the user's process's, not
    the agent's)."""

    def __init__(self, threads: int, flush_denormal: bool) -> None:
        self.threads_before = torch.get_num_threads()
        self.flushing = flush_denormal and not flush_denormal_is_on()
        if threads != self.threads_before:
            torch.set_num_threads(threads)
        if self.flushing:
            torch.set_flush_denormal(True)

    def restore(self) -> None:
        if self.flushing:
            torch.set_flush_denormal(False)
        if torch.get_num_threads() != self.threads_before:
            torch.set_num_threads(self.threads_before)


def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX-512 BF16 or AMX), so bf16 autocast is
    faster than fp32 rather than emulated: its flags say so (:func:`agents.speed.native_bf16`;
    not torch's ``_is_mkldnn_bf16_supported()``, which is True on any AVX-512 core)."""
    return bool(speed.native_bf16())


def _measured_why(seconds: Mapping[str, float], cached: bool) -> str:
    times = ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in seconds.items())
    return f"measured on this machine{' (cached)' if cached else ''}: {times}"
