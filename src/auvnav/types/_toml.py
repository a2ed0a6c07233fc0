"""Checks of TOML data against a section's pydantic model that pydantic itself does not make.

Shared by the mission.toml reader (:mod:`auvnav.io.bundle`) and the run configuration (:mod:`auvnav.config`):

- pydantic's lax mode reads a TOML boolean as a number (``true`` -> 1), so ``accel_scale_ppm = true`` would be
  1 ppm and ``rate_hz = true`` 1 Hz without a word: :func:`boolean_for_number` finds such a value first;
- pydantic names an unknown key but not the key it likely misspells: :func:`misspelt_key_hint`.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from typing import Any, Union, get_args, get_origin

from pydantic import BaseModel

__all__ = ["boolean_for_number", "misspelt_key_hint", "submodel"]


def submodel(ann: Any) -> type[BaseModel] | None:
    """The pydantic model a field annotation holds (``Spec | None`` included), or None."""
    sub = [a for a in (get_args(ann) or (ann,)) if isinstance(a, type) and issubclass(a, BaseModel)]
    return sub[0] if sub else None


def _numeric_only(ann: Any) -> bool:
    """Whether a field annotation takes a number (int/float, maybe optional) and not a boolean."""
    if get_origin(ann) is Union or type(ann).__name__ == "UnionType":
        args = [a for a in get_args(ann) if a is not type(None)]
        return bool(args) and all(_numeric_only(a) for a in args)
    return ann is float or ann is int


def boolean_for_number(data: Mapping[str, Any], model: type[BaseModel], where: str = "") -> str | None:
    """The first TOML boolean given where ``model`` (or a section below it) wants a number, as a message.

    Parameters
    ----------
    data : mapping
        The parsed TOML of the section.
    model : type of BaseModel
        The section's model.
    where : str
        The section's dotted name, prefixed to the key in the message.

    Returns
    -------
    str or None
        ``"imu.accel_scale_ppm: expected a number, got true (a TOML boolean)"`` (array items as ``key[i]``), or
        None when there is none.
    """
    for key, value in data.items():
        info = model.model_fields.get(key) if isinstance(key, str) else None
        if info is None:
            continue
        ann, name = info.annotation, f"{where}.{key}" if where else key
        sub = submodel(ann)
        if isinstance(value, Mapping) and sub is not None:
            found = boolean_for_number(value, sub, name)
            if found:
                return found
            continue
        items = get_args(ann) if get_origin(ann) in (tuple, list) else ()
        if isinstance(value, list) and items and all(_numeric_only(a) for a in items if a is not Ellipsis):
            for i, v in enumerate(value):
                if isinstance(v, bool):
                    return f"{name}[{i}]: expected a number, got {str(v).lower()} (a TOML boolean)"
        elif isinstance(value, bool) and _numeric_only(ann):
            return f"{name}: expected a number, got {str(value).lower()} (a TOML boolean)"
    return None


def misspelt_key_hint(model: type[BaseModel] | None, loc: tuple[Any, ...]) -> tuple[type[BaseModel] | None, str]:
    """For an unknown key at ``loc`` (pydantic's error location) under ``model``: its section's model, and
    ``"; did you mean 'key'?"`` naming the section's key it likely misspells (empty when none is close)."""
    for part in loc[:-1]:
        info = model.model_fields.get(str(part)) if model is not None else None
        model = submodel(info.annotation) if info is not None else None
    if model is None or not loc:
        return model, ""
    close = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1, cutoff=0.75)
    return model, f"; did you mean {close[0]!r}?" if close else ""
