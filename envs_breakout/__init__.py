"""The paper's Breakout: env factory, frame parsing, features, knowledge."""
