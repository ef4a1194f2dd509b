"""Markdown reports, figures, the solver choice and comparisons, made from files only."""
