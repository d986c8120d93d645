"""Files the lab reads and writes: weights JSON (``pdhp_lab.weights``), scenario
YAML (``pdhp_lab.scenario_io``) and the sniffing of uploads.

The weights format belongs to ``pdhp_lab.weights``; this module only adapts
it to the lab: a *document* here is the JSON-ready dict of ``make_weights``
(lists, no numpy), so it can be exported again after an upload.
"""
from __future__ import annotations

import numpy as np

from ..config import Scenario
from ..weights import WeightsError, load_weights, make_weights, weights_to_json

__all__ = ["WeightsFileError", "weights_document", "weights_json", "parse_weights",
           "sniff_upload", "display_name", "MAX_UPLOAD_BYTES"]

MAX_UPLOAD_BYTES = 10_000_000
WeightsFileError = WeightsError      # one error type for bad weights files


def weights_document(sc: Scenario, method: str, seed: int, w: dict, metrics: dict | None = None,
                     variant=None) -> dict:
    """One seed's trained weights as a self-describing document (scenario and
    learner variant included)."""
    return make_weights(sc, method, int(seed), w, metrics, variant)


def weights_json(doc: dict) -> str:
    return weights_to_json(doc)


def parse_weights(content: bytes | str, source: str) -> dict:
    """Validate an uploaded weights file; returns ``load_weights``' dict (numpy
    arrays, ``scenario_obj``, ``variant_obj``); raises WeightsError."""
    return load_weights(content, source)


def exportable(loaded: dict) -> dict:
    """A loaded weights dict back as a JSON-ready document."""
    out = {k: v for k, v in loaded.items() if not k.endswith("_obj")}
    out["weights"] = {k: np.asarray(v, dtype=float).tolist() for k, v in loaded["weights"].items()}
    return out


def sniff_upload(name: str, content: bytes) -> str:
    """'weights' or 'scenario' from the name and first bytes; raises ValueError."""
    low = name.lower()
    if len(content) > MAX_UPLOAD_BYTES:
        raise ValueError(f"{name}: {len(content)} bytes is too large (at most {MAX_UPLOAD_BYTES})")
    if not content.strip():
        raise ValueError(f"{name}: empty file")
    if low.endswith(".json"):
        return "weights"
    if low.endswith((".yaml", ".yml")):
        return "scenario"
    return "weights" if content.lstrip()[:1] == b"{" else "scenario"


def display_name(name: str, limit: int = 80) -> str:
    """A client's file name made safe to show: the last path component, no
    control characters or markdown code marks, at most ``limit`` characters.
    (Names are only ever shown; nothing a client sends is opened as a path.)"""
    base = str(name).replace("\\", "/").rsplit("/", 1)[-1]
    base = "".join(c for c in base if c.isprintable() and c not in "`<>|*[]")
    base = base.strip() or "upload"
    return base if len(base) <= limit else base[: limit - 1] + "…"
