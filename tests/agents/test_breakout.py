"""The agent on the real Breakout env with the paper's rules: frame-once replay, masks, info."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import knowfn
import knowfn.envs
from agents import DQN, DQNConfig, FrameReplay, NatureCNN

RULES = Path(__file__).resolve().parents[2] / "rules" / "breakout.yaml"


def test_paper_breakout_with_its_rules_trains_a_few_steps() -> None:
    env = knowfn.envs.make("breakout", seed=0)
    tutor = knowfn.Tutor(knowfn.load_rules(RULES), seed=0)
    cfg = DQNConfig.paper(learning_starts=48, buffer_size=500, batch_size=8,
                          target_update_interval=40)
    agent = DQN(env, cfg, tutor=tutor)
    assert isinstance(agent.q_net, NatureCNN) and isinstance(agent.replay, FrameReplay)
    assert env.observation_space.shape == (4, 105, 105)
    agent.learn(96)
    rb = agent.replay
    assert rb.count == 96 and agent.updates == (96 - 48) // 4
    # frames stored once: an episode start writes 4 frames, every step one more
    assert rb.frame_count == 4 + 96
    assert rb.from_tutor[:96].mean() > 0.9  # tau ≈ 1 at the start of the paper's schedule
    report = {r["name"]: r for r in tutor.report().to_records()}
    assert report["serve"]["followed"] + report["land_serve"]["followed"] >= 1
    assert np.isfinite(agent.pop_metrics()["loss"])
