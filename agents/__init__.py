"""A pluggable PyTorch DQN that learns with a tutor."""
