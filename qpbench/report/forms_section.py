"""The structure gain: the same solver's call time on each form of the same QPs.

A case's form is part of its identity (``form`` in ``results.json``; a file written
before forms existed has none, and its cases are ``sparse``). Cases that differ only in
their form fly the same controller with the same solver, mode, profile and tube, so their
median calls side by side are what the structure (condensing, or none) is worth to that
solver. The form's own work (condensing, the hint, the expansion to the sparse answer) is
shown apart, as it is measured.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from qpbench.report.choice import call_ms
from qpbench.report.figures import blank_figure, save_figure

Case = dict[str, Any]
FORM_ORDER = ("sparse", "condensed", "stagewise")


def form_of(case: Case) -> str:
    """The case's form; ``sparse`` for a file without one, ``-`` for a case without a solver."""
    if not case.get("solver"):
        return "-"
    return str(case.get("form") or "sparse")


def _family(case: Case) -> tuple[Any, ...]:
    """What a case is apart from its form."""
    return tuple(case.get(k) for k in ("controller", "solver", "mode", "profile", "constraints"))


def _cell(case: Case) -> str:
    if not case["solves"]["count"]:
        return f"- ({case['status']})"
    bare = (case["solves"].get("call_ms") or {}).get("median")
    median = call_ms(case, "median") if bare is None else float(bare)
    form = (case["solves"].get("form_ms") or {}).get("median")
    extra = f" + {form:.3f}" if form else ""
    return f"{median:.2f}{extra}"


def structure_gain_section(cases: list[Case]) -> list[str]:
    """The table of median calls per form, where a solver flew more than one form."""
    families: dict[tuple[Any, ...], dict[str, Case]] = {}
    for case in cases:
        if case.get("solver"):
            families.setdefault(_family(case), {})[form_of(case)] = case
    forms = sorted({f for fam in families.values() for f in fam}, key=_form_rank)
    shown = {k: v for k, v in families.items() if len(v) > 1}
    if not shown:
        return []
    lines = ["## Structure gain", "",
             "Median backend call (ms) of each solver on each form of the same QPs, "
             "+ the form's own median work per step (condensing and expansion), where a "
             "solver flew more than one form.", "",
             "| controller | solver | mode | profile | constraints | "
             + " | ".join(forms) + " |", "|---" * (5 + len(forms)) + "|"]
    for family, by_form in shown.items():
        cells = [_cell(by_form[f]) if f in by_form else "" for f in forms]
        lines.append("| " + " | ".join(str(v or "") for v in family) + " | "
                     + " | ".join(cells) + " |")
    return lines + [""]


def _form_rank(form: str) -> int:
    return FORM_ORDER.index(form) if form in FORM_ORDER else len(FORM_ORDER)


def has_forms(cases: list[Case]) -> bool:
    """Whether any case flew a form other than the sparse one (the figure below is drawn)."""
    return any(form_of(c) not in ("sparse", "-") for c in cases)


def calls_by_form(cases: list[Case], path: Path) -> Path:
    """Median and p99 of the solver's time a step (call + form) per solver and form.

    A panel per controller and constraint form; bars per case that made solves, sorted by
    solver then form, on a log scale, with the 50 ms sampling period.
    """
    groups: dict[tuple[str, str], list[Case]] = {}
    for c in cases:
        if c.get("solver") and c["solves"]["count"]:
            groups.setdefault((c["controller"], str(c.get("constraints"))), []).append(c)
    keys = sorted(groups, key=lambda k: (["mpc", "lmpc"].index(k[0])
                                         if k[0] in ("mpc", "lmpc") else 2, k[1]))
    fig = blank_figure(7.5, 2.8 * max(1, len(keys)) + 0.6)
    axes = np.atleast_1d(fig.subplots(max(1, len(keys)), 1, squeeze=False)[:, 0])
    for ax, key in zip(axes, keys):
        shown = sorted(groups[key], key=lambda c: (c["solver"], _form_rank(form_of(c))))
        at = np.arange(len(shown))
        median = [call_ms(c, "median") for c in shown]
        p99 = [call_ms(c, "p99") for c in shown]
        ax.bar(at - 0.2, median, 0.4, label="median", color="tab:blue")
        ax.bar(at + 0.2, p99, 0.4, label="p99", color="tab:orange")
        ax.axhline(50.0, color="k", ls=":", lw=1, label="50 ms sampling period")
        ax.set_xticks(at, [f"{c['solver']}\n{form_of(c)}" for c in shown], fontsize=7)
        ax.set_yscale("log")
        ax.set_ylabel("call + form (ms)")
        ax.set_title(f"{key[0].upper()}, {key[1]} constraints", fontsize=9)
        ax.grid(alpha=0.3, axis="y", which="both")
    axes[0].legend(fontsize=7)
    return save_figure(fig, path)
