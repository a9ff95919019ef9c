"""Knowledge functions for reinforcement learning (Tutor4RL)."""
