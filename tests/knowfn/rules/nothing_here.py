"""A module with no features or knowledge functions (imported by a bad rule file)."""

VALUE = 1
