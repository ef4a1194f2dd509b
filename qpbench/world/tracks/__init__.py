"""Tracks bundled with qpbench, as TOML files."""
