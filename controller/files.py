"""Files of tensors and plain data: how every controller, controller training state and design
model is written, and how it is read back.

A file is read with torch's weights-only loader (``torch.load(..., weights_only=True)``), which
builds tensors, dicts, lists, tuples, strings, numbers and nothing else: a file from someone
else cannot run code when it is opened. What is saved is first made plain (``to_plain``):
numpy arrays become tensors of the same dtype and values, numpy scalars Python numbers; a
dataclass or any other object is refused at save time (save ``asdict`` and rebuild it, with
its checks, when loading).

Files written before this rule held numpy arrays (the observation statistics, the training
state's hard-negative scores and design pools) and are refused, with a message that says how to
convert one: ``evo-design controller convert OLD NEW`` (``convert_old_file``), the one place
that loads such a file with full pickle, and only a file its user names and trusts.
"""
from __future__ import annotations

import hashlib
import os
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bodies.errors import InputError

__all__ = ["OLD_FORMAT_GLOBALS", "FileFormatError", "convert_old_file", "read_plain",
           "save_plain", "to_plain"]

OLD_FORMAT_GLOBALS = frozenset({
    "numpy.ndarray", "numpy.dtype", "numpy._core.multiarray._reconstruct",
    "numpy.core.multiarray._reconstruct", "numpy._core.multiarray.scalar",
    "numpy.core.multiarray.scalar", "numpy.dtypes.Float64DType", "numpy.dtypes.Float32DType",
    "numpy.dtypes.Int64DType", "numpy.dtypes.BoolDType"})
"""The classes an evo-design file of the old format needs beyond plain data (numpy's arrays,
dtypes and scalars): a file that needs only these is offered the conversion; one that needs
anything else is refused as foreign."""

KINDS = {"evo-design controller": "controller"}
"""Markers (``kind`` or ``format``) of the project's own files, for ``convert_old_file``;
every ``format`` that starts with ``evo-design `` is one too (design models and their
training states)."""


class FileFormatError(InputError):
    """A file that is not tensors and plain data (or cannot be converted)."""


def to_plain(value: Any, *, where: str = "file") -> Any:
    """``value`` with numpy arrays as tensors (same dtype, same values: ``np.asarray`` of the
    tensor gives the array back bit for bit) and numpy scalars as Python numbers, in dicts,
    lists and tuples; ``TypeError`` naming the place (``where`` and the keys down to it) for
    anything else that is not a tensor, str, int, float, bool or None."""
    if isinstance(value, np.generic):          # before float: np.float64 is a float
        return value.item()
    if isinstance(value, torch.Tensor) or value is None or isinstance(value, (str, bool, int, float)):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            raise TypeError(f"{where}: an array of Python objects cannot be saved as plain data")
        return torch.from_numpy(np.array(value, copy=True))
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, (str, int, float, bool)) and k is not None:
                raise TypeError(f"{where}: key {k!r} ({type(k).__name__}) is not plain data")
            out[k] = to_plain(v, where=f"{where}[{k!r}]")
        return out
    if isinstance(value, (list, tuple)):
        items = [to_plain(v, where=f"{where}[{i}]") for i, v in enumerate(value)]
        return items if isinstance(value, list) else tuple(items)
    raise TypeError(f"{where}: {type(value).__module__}.{type(value).__qualname__} is not plain "
                    "data (save it as a dict, list, str, number or tensor)")


def save_plain(obj: Any, path: str | Path) -> Path:
    """``to_plain(obj)`` to ``path`` with ``torch.save``, through a temporary file (a kill
    leaves the old file whole)."""
    path = Path(path)
    plain = to_plain(obj, where=str(path))
    tmp = path.with_name(path.name + ".tmp")
    torch.save(plain, tmp)
    os.replace(tmp, path)
    return path


def _unsafe_globals(path: Path, err: Exception) -> list[str]:
    """The classes and functions a refused file names beyond what a weights-only load admits,
    read off its pickle's opcodes (nothing is run), else off torch's error message."""
    try:
        names = list(torch.serialization.get_unsafe_globals_in_checkpoint(path))
    except Exception:  # noqa: BLE001 - not a zip checkpoint: fall back on the message
        names = []
    if not names:
        names = re.findall(r"GLOBAL ([\w.]+)", str(err))
    return sorted(set(names))


def _first_line(err: Exception) -> str:
    """The gist of one of torch's long multi-paragraph load errors."""
    text = str(err)
    if "WeightsUnpickler error:" in text:        # the reason sits between two blank lines
        text = text.split("WeightsUnpickler error:", 1)[1]
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[0] if lines else type(err).__name__


def read_plain(path: str | Path, *, what: str, error: type[InputError] = FileFormatError,
               unreadable: str | None = None) -> Any:
    """The contents of ``path``, read with torch's weights-only loader (tensors and plain data,
    never code). A file that needs more is refused with ``error`` naming the file and what it
    would load: an old evo-design file (numpy arrays, ``OLD_FORMAT_GLOBALS``) with the command
    that converts it, anything else as foreign. ``what`` names the expected file in messages,
    ``unreadable`` how one that is no torch file at all is named (default "not a readable
    WHAT")."""
    path = Path(path)
    unreadable = unreadable or f"not a readable {what}"
    if not path.is_file():
        raise error(f"{path}: no such {what}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        names = _unsafe_globals(path, err)
        if names and set(names) <= OLD_FORMAT_GLOBALS:
            raise error(
                f"{path}: a {what} in the old file format (it holds numpy arrays, which a "
                "weights-only load does not read); it was not opened. If you trust this file, "
                f"convert it: evo-design controller convert {path} NEW.pt (converting loads it "
                "with pickle, which runs any code the file carries)") from None
        if not names:                  # not a pickle torch reads (a text file, a cut file)
            raise error(f"{path}: {unreadable} ({_first_line(err)})") from None
        raise error(f"{path}: refused: not a {what} of tensors and plain data (it would load "
                    f"{', '.join(names)}); nothing in it was run") from None
    except Exception as err:  # noqa: BLE001 - torch raises many kinds for a bad file
        raise error(f"{path}: {unreadable} ({type(err).__name__}: {err})") from None


def _kind(obj: Any) -> str | None:
    """What project file ``obj`` is (a controller, a training state, a design model or its
    training state), or None."""
    if not isinstance(obj, dict):
        return None
    if obj.get("kind") in KINDS:
        return KINDS[obj["kind"]]
    if {"net", "describe", "config"} <= set(obj):
        return "controller training state"
    fmt = obj.get("format")
    if isinstance(fmt, str) and fmt.startswith("evo-design "):
        return fmt.removeprefix("evo-design ")
    return None


def convert_old_file(old: str | Path, new: str | Path) -> str:
    """Rewrite the evo-design file ``old`` (a controller, a controller training state, a
    design model or a design model's training state, in the old format) as tensors and plain
    data at ``new``, and return what it is. This loads ``old`` with full pickle
    (``weights_only=False``), which runs any code the file carries: call it only on a file the
    user named and trusts. ``FileFormatError`` when ``old`` is missing or not a project file,
    or ``new`` exists (nothing is overwritten); the new file is read back with ``read_plain``.
    A converted controller's ``info`` records ``converted_from_sha256``, the old file's."""
    old, new = Path(old), Path(new)
    if not old.is_file():
        raise FileFormatError(f"{old}: no such file")
    if new.exists():
        raise FileFormatError(f"{new}: already exists; give a new file name")
    try:
        obj = torch.load(old, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unreadable file is bad input
        raise FileFormatError(f"{old}: not a readable torch file ({type(err).__name__}: {err})") from None
    kind = _kind(obj)
    if kind is None:
        raise FileFormatError(f"{old}: not an evo-design controller, training state or design model")
    if kind == "controller" and isinstance(obj.get("info"), dict):
        # the same weights as the old file: records that name the old file's sha256 (a search
        # state, a design model) may be matched to this one through it
        obj["info"] = {**obj["info"],
                       "converted_from_sha256": hashlib.sha256(old.read_bytes()).hexdigest()}
    try:
        plain = to_plain(obj, where=str(old))
    except TypeError as err:
        raise FileFormatError(f"cannot convert: {err}") from None
    new.parent.mkdir(parents=True, exist_ok=True)
    tmp = new.with_name(new.name + ".tmp")
    torch.save(plain, tmp)
    os.replace(tmp, new)
    read_plain(new, what=kind)
    return kind
