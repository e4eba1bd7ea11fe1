"""The strict table reader of the vehicle files (sim/vehicle_file.py): every value is checked for
type and range as it is read, and a table with a key nobody read is refused, each with a
VehicleFileError that names the dotted key at fault."""
from __future__ import annotations

import math


class VehicleFileError(ValueError):
    """A vehicle file was refused. `key` is the dotted key at fault ("vehicle.mass"), `source` the file."""

    def __init__(self, key: str, message: str, source: str = ""):
        self.key = key
        self.source = source
        self.reason = message
        text = f"{key}: {message}" if key else message
        super().__init__(f"{source}: {text}" if source else text)


_REQUIRED = object()


def _typename(v) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            dict: "table"}.get(type(v), type(v).__name__)


def _fmt(v) -> str:
    return repr(v)


class _Table:
    def __init__(self, data: dict, path: str, source: str):
        self.data = data
        self.path = path
        self.source = source
        self.seen: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def err(self, k: str, msg: str) -> VehicleFileError:
        return VehicleFileError(self.key(k), msg, self.source)

    def _get(self, k, default, what):
        self.seen.add(k)
        if k not in self.data:
            if default is _REQUIRED:
                raise self.err(k, f"missing (required: {what})")
            return _REQUIRED
        return self.data[k]

    @staticmethod
    def _range_msg(v, unit, gt, ge, lt, le):
        u = f" {unit}" if unit else ""
        if gt is not None and not v > gt:
            return f"must be > {gt:g}{u}, got {_fmt(v)}"
        if ge is not None and not v >= ge:
            return f"must be >= {ge:g}{u}, got {_fmt(v)}"
        if lt is not None and not v < lt:
            return f"must be < {lt:g}{u}, got {_fmt(v)}"
        if le is not None and not v <= le:
            return f"must be <= {le:g}{u}, got {_fmt(v)}"
        return None

    def number(self, k, unit="", *, default=_REQUIRED, gt=None, ge=None, lt=None, le=None) -> float:
        what = f"a number in {unit}" if unit else "a number"
        v = self._get(k, default, what)
        if v is _REQUIRED:
            return default
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(k, f"must be {what}, got {_typename(v)} {_fmt(v)}")
        if not math.isfinite(v):
            raise self.err(k, f"must be finite, got {_fmt(v)}")
        msg = self._range_msg(v, unit, gt, ge, lt, le)
        if msg:
            raise self.err(k, msg)
        return float(v)

    def integer(self, k, unit="", *, default=_REQUIRED, ge=None, le=None) -> int:
        what = f"an integer ({unit})" if unit else "an integer"
        v = self._get(k, default, what)
        if v is _REQUIRED:
            return default
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(k, f"must be {what}, got {_typename(v)} {_fmt(v)}")
        msg = self._range_msg(v, unit, None, ge, None, le)
        if msg:
            raise self.err(k, msg)
        return v

    def string(self, k, *, default=_REQUIRED, choices=None) -> str:
        what = "one of " + ", ".join(f'"{c}"' for c in choices) if choices else "a string"
        v = self._get(k, default, what)
        if v is _REQUIRED:
            return default
        if not isinstance(v, str):
            raise self.err(k, f"must be {what}, got {_typename(v)} {_fmt(v)}")
        if choices and v not in choices:
            raise self.err(k, f"must be {what}, got {_fmt(v)}")
        if not choices and not v.strip():
            raise self.err(k, "must not be empty")
        return v

    def vector(self, k, n, unit="", *, default=_REQUIRED, gt=None, ge=None, max_abs=None):
        what = f"an array of {n} numbers" + (f" in {unit}" if unit else "")
        v = self._get(k, default, what)
        if v is _REQUIRED:
            return default
        if not isinstance(v, list) or len(v) != n:
            got = f"{len(v)} elements" if isinstance(v, list) else f"{_typename(v)} {_fmt(v)}"
            raise self.err(k, f"must be {what}, got {got}")
        out = []
        for i, e in enumerate(v):
            self._check_element(k, i, e, unit, gt, ge, None)
            if max_abs is not None and abs(e) > max_abs:
                raise self.err(k, f"element {i} must be within +-{max_abs:g} {unit}, got {_fmt(e)}")
            out.append(float(e))
        return tuple(out)

    def _check_element(self, k, i, e, unit, gt, ge, le) -> None:
        """Element i of an array: a finite number within the bounds (as `number` checks one)."""
        if isinstance(e, bool) or not isinstance(e, (int, float)):
            raise self.err(k, f"element {i} must be a number, got {_typename(e)} {_fmt(e)}")
        if not math.isfinite(e):
            raise self.err(k, f"element {i} must be finite, got {_fmt(e)}")
        msg = self._range_msg(e, unit, gt, ge, None, le)
        if msg:
            raise self.err(k, f"element {i} {msg}")

    def boolean(self, k, *, default=_REQUIRED) -> bool:
        v = self._get(k, default, "true or false")
        if v is _REQUIRED:
            return default
        if not isinstance(v, bool):
            raise self.err(k, f"must be true or false, got {_typename(v)} {_fmt(v)}")
        return v

    def numbers(self, k, unit="", *, default=_REQUIRED, gt=None, le=None):
        """An array of any length (>= 1) of numbers, each checked as `number` does."""
        what = "an array of numbers" + (f" in {unit}" if unit else "")
        v = self._get(k, default, what)
        if v is _REQUIRED:
            return default
        if not isinstance(v, list) or not v:
            got = "an empty array" if isinstance(v, list) else f"{_typename(v)} {_fmt(v)}"
            raise self.err(k, f"must be {what}, got {got}")
        out = []
        for i, e in enumerate(v):
            self._check_element(k, i, e, unit, gt, None, le)
            out.append(float(e))
        return tuple(out)

    def table(self, k, *, required=False) -> "_Table":
        v = self._get(k, _REQUIRED if required else None, "a table")
        if v is _REQUIRED or v is None:
            return _Table({}, self.key(k), self.source)
        if not isinstance(v, dict):
            raise self.err(k, f"must be a table, got {_typename(v)} {_fmt(v)}")
        return _Table(v, self.key(k), self.source)

    def tables(self, k) -> list["_Table"]:
        v = self._get(k, None, "an array of tables")
        if v is _REQUIRED or v is None:
            return []
        if not isinstance(v, list) or not all(isinstance(e, dict) for e in v):
            raise self.err(k, f"must be an array of tables ([[{self.key(k)}]]), got {_typename(v)}")
        return [_Table(e, f"{self.key(k)}[{i}]", self.source) for i, e in enumerate(v)]

    def has(self, k) -> bool:
        return k in self.data

    def done(self) -> None:
        unknown = [k for k in self.data if k not in self.seen]
        if unknown:
            known = ", ".join(sorted(self.seen)) or "none"
            raise self.err(unknown[0], f"unknown key (known keys here: {known})")

