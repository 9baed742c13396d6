"""Single values and [[groups]] tables against the schema: type, range, choices.

`check_value` coerces one value and says what is wrong with it; `check_groups` validates
the [[groups]] array of tables into `Group`s. Messages name the file, the key, the value
and what was expected (docs/jobs.md, "Validation").
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass
from typing import Any

from .schema import GROUP_KEYS, Key


@dataclass(frozen=True)
class Group:
    """One [[groups]] table: a selection of blocks and its condition (``kind``)."""

    name: str
    kind: str  # fixed | velocity | force
    region: tuple = ()
    near: tuple = ()
    count: int = 1
    cell_data: str = ""
    value: float = 1.0
    fixed: bool = False
    velocity: tuple = ()
    force: tuple = ()
    components: str = "xy"

    def as_dict(self) -> dict:
        d = {"name": self.name}
        d.update({"region": self.region} if self.region else
                 {"cell_data": self.cell_data, "value": self.value} if self.cell_data else
                 {"near": self.near, "count": self.count})
        d.update({"fixed": True} if self.kind == "fixed" else {self.kind: getattr(self, self.kind)})
        if self.components != "xy":
            d["components"] = self.components
        return d


def check_groups(raw, source: str, errors: list) -> tuple:
    """Validate the [[groups]] array of tables; problems go to ``errors`` as groups[i].key lines."""
    if not isinstance(raw, list) or any(not isinstance(g, dict) for g in raw):
        errors.append(f"{source}: groups = {describe_value(raw)}: expected [[groups]] tables (an array of tables)")
        return ()
    out, names = [], {}
    known = {k.name: k for k in GROUP_KEYS}
    for i, given in enumerate(raw):
        at = f"{source}: groups[{i}]"
        vals, ok = {}, True
        for k in given:
            if k not in known:
                close = difflib.get_close_matches(k, list(known), n=1)
                errors.append(f"{at}.{k}: unknown key{'; did you mean ' + repr(close[0]) + '?' if close else ''} "
                              f"(known keys: {', '.join(sorted(known))})")
                ok = False
        for key in GROUP_KEYS:
            if key.name in given:
                v, err = check_value(key, given[key.name], f"{at}.{key.name}")
                if err:
                    errors.append(err)
                    ok = False
                    continue
                vals[key.name] = v
        name = vals.get("name", "")
        if "name" not in given:
            errors.append(f"{at}: no name; expected name = \"...\" (letters, digits, '_', '-')")
            ok = False
        elif "name" in vals and not re.fullmatch(r"[A-Za-z0-9_-]+", name):
            errors.append(f"{at}.name = {name!r}: expected letters, digits, '_' or '-' (it names history columns)")
            ok = False
        elif name in names:
            errors.append(f"{at}.name = {name!r}: already the name of groups[{names[name]}]")
            ok = False
        names.setdefault(name, i)
        selectors = [k for k in ("region", "near", "cell_data") if k in given]
        if len(selectors) != 1:
            errors.append(f"{at}: {'both ' + ' and '.join(selectors) if selectors else 'no selection'}; expected "
                          "exactly one of region = [xmin, ymin, xmax, ymax], near = [x, y] (with count = n) or "
                          "cell_data = \"field\" (with value = v)")
            ok = False
        if "value" in given and "cell_data" not in given:
            errors.append(f"{at}.value = {describe_value(given['value'])}: value goes with cell_data = \"field\"")
            ok = False
        if "cell_data" in vals and not vals["cell_data"]:
            errors.append(f"{at}.cell_data = \"\": expected the name of a cell-data field of the mesh")
            ok = False
        if "count" in given and "near" not in given:
            errors.append(f"{at}.count = {describe_value(given['count'])}: count goes with near = [x, y]")
            ok = False
        r = vals.get("region")
        if r and (r[0] >= r[2] or r[1] >= r[3]):
            errors.append(f"{at}.region = {list(r)}: expected [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax")
            ok = False
        conds = [k for k in ("fixed", "velocity", "force") if k in given and not (k == "fixed" and given[k] is False)]
        if len(conds) != 1:
            errors.append(f"{at}: {'both ' + ' and '.join(conds) if conds else 'no condition'}; expected exactly one "
                          "of fixed = true, velocity = [vx, vy] or force = [fx, fy]")
            ok = False
        if "components" in given and "force" in given:
            errors.append(f"{at}.components = {describe_value(given['components'])}: goes with fixed or velocity, "
                          "not with force")
            ok = False
        if ok:
            out.append(Group(kind=conds[0], **vals))
    return tuple(out)


def describe_value(value) -> str:
    return repr(value) if isinstance(value, str) else str(value).lower() if isinstance(value, bool) else str(value)


def check_value(key: Key, value, where: str) -> tuple[Any, str | None]:
    """Return (coerced value, error message or None)."""
    shown = f"{where} = {describe_value(value)}"
    kind = key.kind
    if kind == "float-or-auto":
        words = ("auto",) + tuple(key.choices)  # the named settings a number may be replaced by
        if isinstance(value, str) and value in words:
            return value, None
        kind = "float"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, f"{shown}: expected a number or {' or '.join(repr(w) for w in words)}"
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, f"{shown}: expected a number"
        value = float(value)
        if not math.isfinite(value):
            return value, f"{shown}: expected a finite number"
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                return value, f"{shown}: expected an integer"
    elif kind == "str":
        if not isinstance(value, str):
            return value, f"{shown}: expected a string"
        if key.choices and value not in key.choices:
            return value, f"{shown}: expected one of {', '.join(repr(c) for c in key.choices)}"
    elif kind == "bool":
        if not isinstance(value, bool):
            return value, f"{shown}: expected true or false"
    elif kind == "points":
        if (not isinstance(value, (list, tuple))
                or any(not isinstance(p, (list, tuple)) or len(p) != 2
                       or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in p)
                       for p in value)):
            return value, f"{shown}: expected a list of points [[x, y], ...]"
        return tuple(tuple(float(v) for v in p) for p in value), None
    elif kind == "vec4":
        if (not isinstance(value, (list, tuple)) or len(value) != 4
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            return value, f"{shown}: expected a list of four numbers"
        return tuple(float(v) for v in value), None
    elif kind == "vec2":
        if (not isinstance(value, (list, tuple)) or len(value) != 2
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            return value, f"{shown}: expected a list of two numbers [x, y]"
        return tuple(float(v) for v in value), None
    if kind in ("float", "int"):
        if key.lo is not None and (value < key.lo or (key.lo_open and value == key.lo)):
            rel = ">" if key.lo_open else ">="
            return value, f"{shown}: must be {rel} {key.lo:g}"
        if key.hi is not None and (value > key.hi or (key.hi_open and value == key.hi)):
            rel = "<" if key.hi_open else "<="
            return value, f"{shown}: must be {rel} {key.hi:g}"
    return value, None
