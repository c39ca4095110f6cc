"""Results as strict JSON: dataclasses, numpy values and paths, with NaN and infinities as null.

`--json` output, session metadata and result files all go through `to_json`, which refuses
anything it cannot represent exactly instead of writing `NaN` or `Infinity` (not JSON).
A dataclass field with `metadata={"json": False}` (bulky arrays for plots) is left out.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any

import numpy as np


def jsonable(obj: Any) -> Any:
    """`obj` as plain JSON types (dict, list, str, int, float, bool, None)."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, enum.Enum):
        return jsonable(obj.value)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, PurePath):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if f.metadata.get("json", True)}
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in obj]
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def to_json(obj: Any, indent: int | None = 2) -> str:
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False)


def no_json(**kw: Any) -> Any:
    """A dataclass field left out of the JSON form (e.g. a trajectory kept for plots)."""
    return dataclasses.field(metadata={"json": False}, **kw)
