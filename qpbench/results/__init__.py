"""Versioned results files: atomic writes, loading with checks, provenance."""
