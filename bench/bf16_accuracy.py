"""How far the bf16-autocast update is from the fp32 one, on the same weights and batches.

Trains a Breakout agent (fp32) for ``--steps`` steps so its Q-values are not init noise, then
for ``--batches`` replay minibatches computes Q(s, a), the TD target, the loss and the
gradient both ways (same weights, same batch) and prints the relative errors and the
gradients' cosine similarity. The optimizer is not stepped.

    python bench/bf16_accuracy.py [--size 84] [--steps 3000] [--batches 20]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=84)
    p.add_argument("--steps", type=int, default=3_000)
    p.add_argument("--batches", type=int, default=20)
    a = p.parse_args(argv)

    import numpy as np
    import torch
    import torch.nn.functional as F  # noqa: N812

    from agents import DQN, DQNConfig
    from envs_breakout import make_env

    torch.set_num_threads(1)
    env = make_env("paper" if a.size == 105 else "standard", seed=0)
    cfg = DQNConfig.cpu(a.steps, learning_starts=500, buffer_size=10_000, precision="fp32",
                        target_update_interval=500, checkpoint_replay=False)
    agent = DQN(env, cfg)
    agent.learn(a.steps)
    net, tgt = agent.q_net, agent.target_net
    rng = np.random.default_rng(1)

    def run(bf16: bool, b) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        net.zero_grad(set_to_none=True)
        with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
            q = net(b.obs).float()
            with torch.no_grad():
                nt = tgt(b.next_obs).float()
                no = net(b.next_obs).float()
        next_v = nt.gather(1, no.argmax(1, keepdim=True)).squeeze(1)
        target = b.rewards + cfg.gamma * torch.where(b.dones, 0.0, next_v)
        q_taken = q.gather(1, b.actions.unsqueeze(1)).squeeze(1)
        loss = F.smooth_l1_loss(q_taken, target)
        loss.backward()
        grad = torch.cat([p.grad.flatten() for p in net.parameters() if p.grad is not None])
        return q.detach(), target.detach(), loss.detach(), grad

    rows: dict[str, list[float]] = {k: [] for k in (
        "q_rel", "q_abs", "target_abs", "td_abs_fp32", "loss_rel", "grad_cos", "grad_norm_rel",
        "argmax_agree")}
    for _ in range(a.batches):
        b = agent.replay.sample(32, rng)
        q32, t32, l32, g32 = run(False, b)
        q16, t16, l16, g16 = run(True, b)
        rows["q_rel"].append(float(((q16 - q32).abs() / q32.abs().clamp_min(1e-3)).median()))
        rows["q_abs"].append(float((q16 - q32).abs().max()))
        rows["target_abs"].append(float((t16 - t32).abs().max()))
        td = (q32.gather(1, b.actions.unsqueeze(1)).squeeze(1) - t32).abs()
        rows["td_abs_fp32"].append(float(td.median()))
        rows["loss_rel"].append(float((l16 - l32).abs() / l32.abs().clamp_min(1e-12)))
        rows["grad_cos"].append(float(F.cosine_similarity(g16, g32, dim=0)))
        rows["grad_norm_rel"].append(float((g16.norm() - g32.norm()).abs() / g32.norm()))
        rows["argmax_agree"].append(float((q16.argmax(1) == q32.argmax(1)).float().mean()))
    q = agent.q_values(env.reset(seed=3)[0])
    print(f"# {a.size}×{a.size}, fp32-trained {a.steps} steps ({agent.updates} updates); "
          f"Q of a start state {np.round(q, 4).tolist()}; {a.batches} batches of 32")
    for k, v in rows.items():
        print(f"{k:14s} median {statistics.median(v):.5f}  worst "
              f"{(min(v) if k in ('grad_cos', 'argmax_agree') else max(v)):.5f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
