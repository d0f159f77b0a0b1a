"""Config dataclasses <-> plain dicts (YAML, checkpoints): overrides only known fields.

An unknown key is a Bike8dError naming where it came from (file, checkpoint, --set) and the key.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

from bike8d.errors import Bike8dError


def to_dict(cfg) -> dict[str, Any]:
    """Dataclass (nested) -> plain dict of builtins."""
    return dataclasses.asdict(cfg)


def _coerce(value, hint, where: str):
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if hint is int and isinstance(value, bool):
        raise Bike8dError(f"{where}: expected an integer, got {value!r}")
    if hint is int and isinstance(value, float) and value.is_integer():
        return int(value)
    if hint in (int, str, bool) and not isinstance(value, hint):
        raise Bike8dError(f"{where}: expected {hint.__name__}, got {value!r}")
    if origin in (list, tuple) and args:
        if not isinstance(value, list | tuple):
            raise Bike8dError(f"{where}: expected a list, got {value!r}")
        return [_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except Bike8dError:
                pass
        raise Bike8dError(f"{where}: {value!r} is not a valid value (expected {hint})")
    return value


def update(cfg, d: dict | None, where: str):
    """Return a copy of dataclass `cfg` with the fields in `d` (nested dicts: nested dataclasses) replaced."""
    if d is None:
        return cfg
    if not isinstance(d, dict):
        raise Bike8dError(f"{where}: expected a mapping, got {type(d).__name__}")
    hints = typing.get_type_hints(type(cfg))
    names = {f.name for f in dataclasses.fields(cfg)}
    changes = {}
    for k, v in d.items():
        if k not in names:
            raise Bike8dError(f"{where}: unknown config key {k!r} (known: {', '.join(sorted(names))})")
        cur = getattr(cfg, k)
        if dataclasses.is_dataclass(cur):
            changes[k] = update(cur, v, f"{where}: {k}")
        else:
            changes[k] = _coerce(v, hints[k], f"{where}: {k}")
    return dataclasses.replace(cfg, **changes)


def set_path(cfg, dotted: str, value, where: str):
    """Override one field by dotted path, e.g. set_path(cfg, 'train.lr', 1e-4, '--set')."""
    parts = dotted.split(".")
    d: dict = {}
    cur = d
    for p in parts[:-1]:
        cur[p] = {}
        cur = cur[p]
    cur[parts[-1]] = value
    return update(cfg, d, f"{where} {dotted}")
