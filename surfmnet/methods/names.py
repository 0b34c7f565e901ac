"""Method names of the workflow and the CLI: ``<base>[_tta][_icp|_zo]`` (torch-free, read at parse time).

The one home of the method grammar: the workflow's wildcard constraint, the config check,
evaluation and the report's paper rows all derive from :data:`BASES`, :data:`TTA_BASES` and
:data:`REFINEMENTS`. ``_tta``: test-time adaptation of the network on each pair (``docs/design/methods_tta.md``).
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
#: the test-time adaptation suffix; it comes before a refinement (``surfmnet_all_tta_icp``): the
#: network adapts first, the refinement works on the adapted network's map
TTA = "_tta"
#: bases that may take ``_tta``: the networks trained without supervision whose map is read from
#: their descriptors (not ``fmap_basic``: no network; not ``fmap_ours_opt_*``: they optimise C;
#: not ``fmnet``: supervised)
TTA_BASES = tuple(b for b, (model, setting, optimise) in BASES.items() if model is not None and setting is not None
                  and not optimise)



def _alt(names) -> str:
    """A regular-expression alternation of ``names``, longest first."""
    return "|".join(sorted(names, key=len, reverse=True))


_REFINE = "|".join(s for s in REFINEMENTS if s)
#: an unanchored regular expression of every method name (a Snakemake wildcard constraint)
METHOD_PATTERN = f"(?:(?:{_alt(BASES)})|(?:{_alt(TTA_BASES)}){TTA})(?:{_REFINE})?"
METHOD_RE = re.compile(rf"^(?:(?P<base>{_alt(BASES)})|(?P<tta_base>{_alt(TTA_BASES)}){TTA})(?P<refine>{_REFINE})?$")
_ANY_TTA_RE = re.compile(rf"^(?P<base>{_alt(BASES)}){TTA}(?:{_REFINE})?$")


def method_grammar() -> str:
    """The grammar in words, for error messages."""
    return f"<{'|'.join(BASES)}>[{_REFINE}] or <{'|'.join(TTA_BASES)}>{TTA}[{_REFINE}]"


def parse_method(method: str) -> dict[str, Any]:
    """Split a method name into its parts.

    Returns
    -------
    dict with ``base`` (e.g. "surfmnet_sub"), ``model`` (checkpoint stem it needs, or None),
    ``setting`` ("sub"/"all"/None), ``optimise`` (Fmap Basic-style optimisation of C),
    ``tta`` (bool: test-time adaptation of the network on each pair, see
    :mod:`surfmnet.methods.tta`), ``refine`` (None, "icp" or "zo"), ``icp`` (bool) and ``backbone``
    ("diffusion" for the DiffusionNet methods, whose inputs include per-shape operators; else "resmlp").

    Raises
    ------
    ValueError
        For a name outside the grammar, with its own message for ``_tta`` on a base without an
        unsupervised network.
    """
    m = METHOD_RE.match(method) if isinstance(method, str) else None
    if not m:
        wrong_tta = _ANY_TTA_RE.match(method) if isinstance(method, str) else None
        if wrong_tta:
            raise ValueError(f"method {method!r}: {wrong_tta.group('base')} cannot take {TTA} (test-time adaptation "
                             f"needs a network trained without supervision whose map is read from its descriptors); "
                             f"{TTA} applies to {', '.join(TTA_BASES)}")
        if isinstance(method, str) and method.endswith(TTA) and is_method(method[: -len(TTA)]):
            raise ValueError(f"unknown method {method!r}; {TTA} comes before the refinement, as in "
                             f"<base>{TTA}[{_REFINE}]")
        raise ValueError(f"unknown method {method!r}; expected {method_grammar()}")
    tta = m.group("tta_base") is not None
    base = m.group("tta_base") if tta else m.group("base")
    model, setting, optimise = BASES[base]
    refine = REFINEMENTS[m.group("refine") or ""]
    return {"base": base, "model": model, "setting": setting, "optimise": optimise, "tta": tta, "refine": refine,
            "icp": refine == "icp", "backbone": "diffusion" if base.startswith("diffusion") else "resmlp"}


def is_method(name: str) -> bool:
    """True for a name of the grammar."""
    return isinstance(name, str) and METHOD_RE.match(name) is not None


def paper_key(method: str) -> str:
    """The paper's row for our method name (its 'Fmap Ours Opt' row does not say which network).

    A ``_tta`` method keeps its own name, which is no paper row: the paper adapted nothing at test time.
    """
    spec = parse_method(method)
    if spec["tta"]:
        return method
    return "fmap_ours_opt" if spec["base"].startswith("fmap_ours_opt") and spec["refine"] is None else method
