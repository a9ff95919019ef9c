"""Data for the rule-language tests: rule files and Python modules they import."""
