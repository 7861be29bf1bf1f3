"""Readable names of the limits the wrench analysis reports (no plotting: the CLI tables use them too).

The analysis labels a limit ``tension_max[1]``, ``tendon_length_min[3]`` or ``bending_limit`` and a
set of limits that bind together by joining them with ``+``; :func:`binding_label` writes such a
label for a reader (``"tension min, tendons 3, 4 + tendon length min, tendon 1"``).
"""

from __future__ import annotations

import re

__all__ = ["binding_label"]

_TOKEN = re.compile(r"^(tension_max|tension_min|tendon_length_max|tendon_length_min)\[(\d+)\]$")
#: Readable kind of each limit, in the order a combined label lists them.
_KINDS = {"tension_max": "tension max", "tension_min": "tension min",
          "tendon_length_max": "tendon length max", "tendon_length_min": "tendon length min"}  # fmt: skip
_OTHER = {"bending_limit": "bending limit", "": "limit not identified"}


def binding_label(raw: str) -> str:
    """Readable name of a binding-limit label of the analysis.

    ``"tension_max[1]"`` -> ``"tension max, tendon 1"``; ``"tension_min[3]+tension_min[4]+
    tendon_length_min[1]"`` -> ``"tension min, tendons 3, 4 + tendon length min, tendon 1"``;
    ``"bending_limit"`` -> ``"bending limit"``; other labels are returned as given.
    """
    raw = str(raw).strip()
    if raw in _OTHER:
        return _OTHER[raw]
    tendons: dict[str, list[int]] = {}
    others: list[str] = []
    for tok in raw.split("+"):
        m = _TOKEN.match(tok.strip())
        if m is None:
            others.append(_OTHER.get(tok.strip(), tok.strip().replace("_", " ")))
            continue
        tendons.setdefault(m.group(1), []).append(int(m.group(2)))
    parts = []
    for kind, name in _KINDS.items():
        if kind in tendons:
            ids = sorted(set(tendons[kind]))
            parts.append(f"{name}, tendon{'s' if len(ids) > 1 else ''} {', '.join(str(i) for i in ids)}")
    return " + ".join(parts + others)
