"""Adversarial suite (issue 13): each case is the failing input and its expected clean outcome."""
