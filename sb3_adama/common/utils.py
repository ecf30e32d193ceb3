"""Small rules the package applies in several places, written once."""

from __future__ import annotations

import ast
import difflib
import importlib
from types import ModuleType
from typing import Any

import numpy as np
import torch as th


def is_integer(value: Any) -> bool:
    """An int (Python's or numpy's) that is not a bool (``True`` is an int to Python, never a count to a user)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def optional_import(module: str, extra: str, needed_for: str) -> ModuleType:
    """
    Import an optional dependency, or fail with the command that installs it.

    :param module: the module to import (``"matplotlib.figure"``)
    :param extra: the package's extra that provides it (``"plots"``)
    :param needed_for: what needs it (``"the figures"``)
    """
    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise ImportError(
            f'{module.split(".")[0]} is needed for {needed_for} ({error}): pip install -e ".[{extra}]" from the '
            "repository's root."
        ) from error


def _scalar(value: Any) -> float:
    return float(value.item() if isinstance(value, th.Tensor) else value)


def is_plain_sgd(optimizer: th.optim.Optimizer, group: dict[str, Any] | None = None) -> bool:
    """
    Whether ``optimizer`` (or one of its param groups) is SGD without momentum, weight decay or maximisation: the
    optimizer whose step is ``-lr * gradient``, the paper's, for which the contributions need no optimizer state.
    """
    if type(optimizer) is not th.optim.SGD:
        return False
    groups = optimizer.param_groups if group is None else [group]
    return all(
        _scalar(g["momentum"]) == 0 and _scalar(g["weight_decay"]) == 0 and not g["maximize"] for g in groups
    )


def parse_key_values(pairs: list[str] | None) -> dict[str, Any]:
    """
    ``["m=50", "order='lookahead'", "adapt_direction=false"]`` -> ``{"m": 50, "order": "lookahead",
    "adapt_direction": False}``: values read as Python literals; ``true``/``false``/``none``/``null`` in any case as
    YAML reads them (True, False, None); any other bare word is a string, except one that looks like a misspelt
    true/false/none (``Tru``, ``fals``: a ``ValueError`` saying how to quote it, if a string is meant).
    """
    words = {"true": True, "false": False, "none": None, "null": None}
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"Expected key=value, got {pair!r}.")
        if value.strip().lower() in words:
            out[key] = words[value.strip().lower()]
            continue
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            # A bare word is a string, unless it is a misspelt true/false/none (`Tru` would be a truthy string).
            close = difflib.get_close_matches(value.strip().lower(), words, n=1, cutoff=0.8)
            if close and close[0][0] == value.strip().lower()[0] and len(value.strip()) <= len(close[0]):
                meant = repr(words[close[0]])
                raise ValueError(
                    f"{pair}: did you mean {key}={meant}? (A bare word is read as a string: quote it, "
                    f"\"{key}='{value}'\" on a command line, if a string is meant.)"
                ) from None
            out[key] = value
    return out


def check_device(device: str) -> None:
    """A ``ValueError`` saying what to give unless ``device`` is ``"auto"`` or a torch device string."""
    if device == "auto":
        return
    try:
        th.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"--device {device!r} is not a torch device: give auto, cpu, cuda or cuda:N.") from None
