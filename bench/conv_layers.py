"""Where a Breakout update's time goes, layer by layer, and two rewrites that did not pay.

Measures in this process's CPU time (one torch thread), best of ``--blocks`` blocks of
``--calls``, batch 32 (the cpu preset's): each of the Nature CNN's three convolutions, forward
(no grad) and forward + backward, in NCHW and channels-last, and the two strided ones also
rewritten as space-to-depth (the input cut into stride × stride blocks, then a stride-1
convolution with the weights rearranged: the same numbers, friendlier shapes for some
kernels); then the whole network's batch-32 forward eagerly and as a frozen TorchScript
module (``torch.jit.freeze`` + ``optimize_for_inference``, which prepacks the weights), its
forward + backward, fused Adam's step and the batch-1 acting forward. Issue 12's reading of
these numbers (docs/benchmarks.md, the Zen 2 section): the update process is the overlapped
schedule's bottleneck, and its convolutions already run near the core's peak.

    python bench/conv_layers.py [--calls 20] [--blocks 5] [--dry-run]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]

BATCH = 32
#: (name, in channels, out channels, kernel, stride, input side): the Nature CNN on 84×84.
LAYERS = (("conv1", 4, 32, 8, 4, 84), ("conv2", 32, 64, 4, 2, 20), ("conv3", 64, 64, 3, 1, 9))


def cpu_ms(fn: Callable[[], Any], calls: int, blocks: int) -> float:
    """The best block's milliseconds of CPU per call (:func:`machine.cpu_ms`)."""
    from machine import cpu_ms as per_block

    return min(per_block(fn, calls, blocks))


def space_to_depth(x: Any, r: int) -> Any:
    """(B, C, H, W) → (B, C·r·r, H/r, W/r): each r × r block becomes r·r channels."""
    b, c, h, w = x.shape
    h2, w2 = h // r, w // r
    x = x[:, :, :h2 * r, :w2 * r].reshape(b, c, h2, r, w2, r)
    return x.permute(0, 1, 3, 5, 2, 4).reshape(b, c * r * r, h2, w2)


def layer_rows(calls: int, blocks: int) -> list[str]:
    import torch
    import torch.nn.functional as F  # noqa: N812

    rows = []
    for cl in (True, False):
        fmt = torch.channels_last if cl else torch.contiguous_format
        for name, cin, cout, k, s, side in LAYERS:
            x = torch.rand(BATCH, cin, side, side).contiguous(memory_format=fmt)
            w = (torch.randn(cout, cin, k, k) * 0.05).contiguous(memory_format=fmt)
            xg, wg = x.clone().requires_grad_(name != "conv1"), w.clone().requires_grad_()

            def fwd(x: Any = x, w: Any = w, s: int = s) -> None:
                with torch.no_grad():
                    F.conv2d(x, w, None, s)

            def fwd_bwd(x: Any = xg, w: Any = wg, s: int = s) -> None:
                y = F.conv2d(x, w, None, s)
                y.backward(torch.ones_like(y))

            label = "channels-last" if cl else "NCHW"
            row = (f"{label} {name}: forward {cpu_ms(fwd, calls, blocks):.2f} ms, "
                   f"forward+backward {cpu_ms(fwd_bwd, calls, blocks):.2f} ms")
            if s > 1:
                w2 = w.reshape(cout, cin, k // s, s, k // s, s).permute(0, 1, 3, 5, 2, 4)
                w2 = w2.reshape(cout, cin * s * s, k // s, k // s).contiguous(memory_format=fmt)

                def s2d(x: Any = x, w2: Any = w2, s: int = s, fmt: Any = fmt) -> None:
                    with torch.no_grad():
                        F.conv2d(space_to_depth(x, s).contiguous(memory_format=fmt), w2)

                with torch.no_grad():
                    err = (F.conv2d(space_to_depth(x, s), w2) - F.conv2d(x, w, None, s)).abs()
                row += (f"; space-to-depth forward {cpu_ms(s2d, calls, blocks):.2f} ms (max "
                        f"difference {float(err.max()):.0e})")
            rows.append(row)
    return rows


def network_rows(calls: int, blocks: int) -> list[str]:
    import torch

    from agents.networks import NatureCNN

    net = NatureCNN((4, 84, 84), 4)
    net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    x = torch.randint(0, 256, (BATCH, 4, 84, 84), dtype=torch.uint8)
    opt = torch.optim.Adam(net.parameters(), fused=True)

    def fwd() -> None:
        with torch.no_grad():
            net(x)

    def fwd_bwd() -> None:
        net.zero_grad(set_to_none=True)
        net(x).sum().backward()

    def act() -> None:
        with torch.inference_mode():
            net(x[:1])

    rows = [f"network forward, batch {BATCH}: {cpu_ms(fwd, calls, blocks):.2f} ms",
            f"network forward+backward: {cpu_ms(fwd_bwd, calls, blocks):.2f} ms"]
    fwd_bwd()
    rows.append(f"fused Adam step: {cpu_ms(opt.step, calls, blocks):.2f} ms")
    rows.append(f"acting forward, batch 1: {cpu_ms(act, calls * 5, blocks):.3f} ms")
    frozen = torch.jit.optimize_for_inference(torch.jit.freeze(torch.jit.trace(net.eval(), x)))

    def fwd_frozen() -> None:
        with torch.no_grad():
            frozen(x)

    rows.append(f"network forward, frozen TorchScript: {cpu_ms(fwd_frozen, calls, blocks):.2f} ms")
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=20)
    p.add_argument("--blocks", type=int, default=5)
    p.add_argument("--dry-run", action="store_true", help="print the plan and exit")
    a = p.parse_args(argv)
    if a.dry_run:
        print("\n".join(f"{name}: NCHW and channels-last, forward and forward+backward"
                        for name, *_ in LAYERS))
        print("network: forward (eager, frozen), forward+backward, Adam, acting forward")
        return 0
    import torch
    from machine import cpu_name

    torch.set_num_threads(1)
    print(f"# CPU: {cpu_name()}; 1 torch thread; CPU time, best of {a.blocks} blocks of "
          f"{a.calls}", flush=True)
    for row in [*layer_rows(a.calls, a.blocks), *network_rows(a.calls, a.blocks)]:
        print(row, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
