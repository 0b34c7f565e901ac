"""Method names of the workflow and the CLI: ``<base>[_icp|_zo]`` (torch-free, read at parse time).

The one home of the method grammar: the workflow's wildcard constraint, the config check,
evaluation and the report's paper rows all derive from :data:`BASES` and :data:`REFINEMENTS`.
"""

from __future__ import annotations

import re
from typing import Any

#: base method -> (checkpoint stem it needs or None, training setting or None, optimises C directly)
BASES: dict[str, tuple[str | None, str | None, bool]] = {
    "surfmnet_sub": ("surfmnet_sub", "sub", False),
    "surfmnet_all": ("surfmnet_all", "all", False),
    "fmap_ours_opt_sub": ("surfmnet_sub", "sub", True),
    "fmap_ours_opt_all": ("surfmnet_all", "all", True),
    "fmap_basic": (None, None, True),
    "fmnet": ("fmnet", None, False),
    "diffusion_sub": ("diffusion_sub", "sub", False),
    "diffusion_all": ("diffusion_all", "all", False),
}
#: refinement suffix -> refinement name
REFINEMENTS = {"": None, "_icp": "icp", "_zo": "zo"}

#: an unanchored regular expression of every method name (a Snakemake wildcard constraint)
METHOD_PATTERN = (
    "(?:" + "|".join(sorted(BASES, key=len, reverse=True)) + ")(?:" + "|".join(s for s in REFINEMENTS if s) + ")?"
)
METHOD_RE = re.compile(
    r"^(?P<base>" + "|".join(sorted(BASES, key=len, reverse=True)) + r")(?P<refine>"
    + "|".join(s for s in REFINEMENTS if s) + r")?$"
)


def method_grammar() -> str:
    """The grammar in words, for error messages."""
    return f"<{'|'.join(BASES)}>[{'|'.join(s for s in REFINEMENTS if s)}]"


def parse_method(method: str) -> dict[str, Any]:
    """Split a method name into its parts.

    Returns
    -------
    dict with ``base`` (e.g. "surfmnet_sub"), ``model`` (checkpoint stem it needs, or None),
    ``setting`` ("sub"/"all"/None), ``optimise`` (Fmap Basic-style optimisation of C),
    ``refine`` (None, "icp" or "zo"), ``icp`` (bool) and ``backbone`` ("diffusion" for the
    DiffusionNet methods, whose inputs include per-shape operators; else "resmlp").
    """
    m = METHOD_RE.match(method) if isinstance(method, str) else None
    if not m:
        raise ValueError(f"unknown method {method!r}; expected {method_grammar()}")
    base = m.group("base")
    model, setting, optimise = BASES[base]
    refine = REFINEMENTS[m.group("refine") or ""]
    return {"base": base, "model": model, "setting": setting, "optimise": optimise, "refine": refine,
            "icp": refine == "icp", "backbone": "diffusion" if base.startswith("diffusion") else "resmlp"}


def is_method(name: str) -> bool:
    """True for a name of the grammar."""
    return isinstance(name, str) and METHOD_RE.match(name) is not None


def paper_key(method: str) -> str:
    """The paper's row for our method name (its 'Fmap Ours Opt' row does not say which network)."""
    spec = parse_method(method)
    return "fmap_ours_opt" if spec["base"].startswith("fmap_ours_opt") and spec["refine"] is None else method
