"""The config machinery: YAML defaults in ``configs/``, a declarative schema per family, one ``resolve``.

Every config family (the env, the traffic, a driver, training) is a YAML file of defaults and a
*schema*: a flat table from dotted key to :class:`Spec`, written once next to its user::

    FSM_SCHEMA = {
        "desired_speed": number(gt=0, null=True),      # null = the speed limit
        "ttc_min": number(ge=0),
        "prospect.horizon": number(gt=0),              # a nested key, dotted
        "weights.*": number(ge=0),                     # every key of a section
        "change_times": numbers(gt=0),                 # a non-empty list
        "politeness": pair(ge=0, le=1),                # [low, high]
        "lane": integer(ge=0, lt="lanes"),             # a bound may name another key ...
        "margin": number(ge=0, lt=computed("half a lane", lambda c: c["width"] / 2)),  # ... or be computed
        "type": choice("scene", "kinematics"),
        "time_limit": number(gt=0, derive=lambda cfg, base: base["time_limit"] * cfg["laps"]),  # when unset
        "tiv_min": number(ge=0, check=lambda v, cfg: None if v <= cfg["ttc_min"] else "must be <= ttc_min"),
    }
    cfg = resolve(load_yaml("fsm.yaml"), overrides, FSM_SCHEMA, where="fsm")

:func:`resolve` merges the user's nested dict over the defaults key by key and validates every
value, raising :class:`ConfigError` (a ``ValueError``) that names the dotted key and what it
allows: ``unknown key 'fsm.ttc_mni'; known keys here: ...`` or ``fsm.ttc_min: must be a finite
number >= 0, got nan``. Numbers are finite everywhere (NaN and inf never pass); numpy scalars
count as the Python ones (``np.int64`` where an int is wanted, ``np.float64`` where a float is,
``np.bool_`` where a bool is) and come back as Python ``int``/``float``/``bool``, so a resolved
config is plain data (YAML-dumpable). Checks run in three passes: every value's kind and fixed
bounds (in YAML order); the ``derive`` rules of the keys the user left alone; the bounds that
name or compute from other keys, and the ``check`` hooks, each key's after those of the keys it
reads, so that a bad value is reported under its own key and not under one computed from it.

A key of the defaults without a spec is held to its default's kind (:func:`infer_spec`), so a
key added to a YAML file is checked before its spec is written; :func:`schema_gaps` lists such
keys, and each family's test asserts there are none.

This module holds only the machinery and knows no family: each schema lives with the code that
reads it (the env's in :mod:`envs.config`, the traffic's in :mod:`envs.sim.traffic_config`, each
driver's in its module), so every layer can build on it without importing any other.
"""
from __future__ import annotations

import copy
import functools
import math
import os
from dataclasses import dataclass, replace
from importlib import resources
from numbers import Integral, Real
from typing import Any, Callable, Mapping

import numpy as np
import yaml

from envs.errors import ConfigError


@functools.lru_cache(maxsize=None)
def _parsed_yaml(name: str) -> Any:
    return yaml.safe_load(resources.files("configs").joinpath(name).read_text(encoding="utf-8"))


def load_yaml(name: str) -> dict[str, Any]:
    """Read ``configs/<name>`` (shipped as package data) into a fresh dict (parsed once)."""
    data = _parsed_yaml(name)
    if not isinstance(data, dict):
        raise ConfigError(f"configs/{name} must hold a mapping at the top level")
    return copy.deepcopy(data)


# --- specs -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Computed:
    """A bound computed from the config being resolved, e.g. the road's width."""

    label: str | Callable[[Mapping[str, Any]], str]  # in the message: "road.lanes × road.lane_width"
    value: Callable[[Mapping[str, Any]], float]

    def describe(self, cfg: Mapping[str, Any]) -> str:
        return self.label(cfg) if callable(self.label) else self.label


def computed(label: str | Callable[[Mapping[str, Any]], str],
             value: Callable[[Mapping[str, Any]], float]) -> Computed:
    """A bound computed from the resolved config (``value(cfg)``), named ``label`` in messages
    (a string, or a function of the config that spells out the numbers that went in)."""
    return Computed(label, value)


Bound = float | str | Computed | None
"""A number, the dotted key of another number of the same config, or a :class:`Computed`."""

Check = Callable[[Any, Mapping[str, Any]], str | None]
"""``check(value, cfg)``: the complaint (``"must be ..., got ..."``) or None if the value is fine."""

Derive = Callable[[Mapping[str, Any], Mapping[str, Any]], Any]
"""``derive(cfg, defaults)``: the value of a key the user did not set, from the merged config and
the YAML defaults (e.g. a time limit that scales with the laps)."""

_NOUNS = {"number": "a finite number", "int": "an integer", "bool": "true or false",
          "str": "a string", "path": "a non-empty file path (str or pathlib.Path)", "mapping": "a mapping",
          "list": "a list", "pair": "[low, high]", "choice": "one of", "any": "any value"}


@dataclass(frozen=True)
class Spec:
    """What one config key accepts. Build specs with :func:`number`, :func:`integer`, ..."""

    kind: str                      # number, int, bool, str, path, choice, list, pair, mapping, any
    gt: Bound = None               # bounds; for list and pair, of every element
    ge: Bound = None
    lt: Bound = None
    le: Bound = None
    null: bool = False             # None (YAML null) is allowed
    item: str = "number"           # list and pair: "number" or "int" (list: also "any")
    min_len: int = 1               # list: the fewest elements
    choices: tuple = ()
    check: Check | None = None     # a cross-key rule, run once every value has its kind
    derive: Derive | None = None   # the value when the user leaves the key alone
    why: str = ""                  # the reason for a bound, appended to its message
    as_float: bool = True          # number: return a float (False keeps an int an int)
    from_text: bool = False        # number, list of numbers: accept text such as "3e-4" (YAML 1.1 reads it as a str)

    # -- the value on its own --------------------------------------------------------------

    def parse(self, value: Any, key: str) -> Any:
        """The value in its plain form (Python scalars, lists), checked against its kind and
        its numeric bounds; :class:`ConfigError` naming ``key`` otherwise."""
        if value is None:
            if self.null or self.kind == "any":
                return None
            self._refuse(key, value)
        if self.kind in ("number", "int"):
            out = self._scalar(value, self.kind)
        elif self.kind in ("list", "pair"):
            out = self._sequence(value)
        elif self.kind == "bool":
            out = bool(value) if isinstance(value, (bool, np.bool_)) else None
        elif self.kind == "str":
            out = str(value) if isinstance(value, str) else None
        elif self.kind == "path":
            out = os.fspath(value) if isinstance(value, (str, os.PathLike)) else None
            out = out if isinstance(out, str) and out != "" else None
        elif self.kind == "choice":
            value = _plain(value)
            out = value if any(value == c and type(value) is type(c) for c in self.choices) else None
        elif self.kind == "mapping":
            out = copy.deepcopy(dict(value)) if isinstance(value, Mapping) else None
        else:
            out = copy.deepcopy(value)
        if out is None or not self.within(out, self.bounds(None)):
            self._refuse(key, value)
        return out

    def _scalar(self, value: Any, kind: str) -> int | float | None:
        if isinstance(value, (bool, np.bool_)):
            return None
        if kind == "int":
            return int(value) if isinstance(value, Integral) else None
        if self.from_text and isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                return None
        if not isinstance(value, Real):
            return None
        try:
            number = float(value)
        except OverflowError:  # an int past 1e308
            return None
        if not math.isfinite(number):
            return None
        return number if self.as_float or not isinstance(value, Integral) else int(value)

    def _sequence(self, value: Any) -> list | None:
        if isinstance(value, np.ndarray) and value.ndim == 1:
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            return None
        if self.kind == "pair" and len(value) != 2 or len(value) < self.min_len:
            return None
        if self.item == "any":
            return copy.deepcopy(list(value))
        items = [self._scalar(v, self.item) for v in value]
        if any(v is None for v in items) or self.kind == "pair" and items[0] > items[1]:
            return None
        return items

    # -- bounds and cross-key rules -----------------------------------------------------------

    def numbers_of(self, value: Any) -> list:
        """The numbers the bounds apply to: the value, or the elements of a list or pair."""
        if value is None or self.kind not in ("number", "int", "list", "pair") or self.item == "any":
            return []
        return list(value) if self.kind in ("list", "pair") else [value]

    def bounds(self, cfg: Mapping[str, Any] | None) -> list[tuple[str, float, str]]:
        """``(operator, limit, label)`` of every bound: the fixed ones, and with ``cfg`` those
        that name a key or are computed (label: what the limit is)."""
        out = []
        for op, bound in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le)):
            if bound is None:
                continue
            if isinstance(bound, Real):
                out.append((op, float(bound), ""))
            elif cfg is not None:
                limit = get_key(cfg, bound) if isinstance(bound, str) else bound.value(cfg)
                if limit is not None:
                    out.append((op, float(limit), bound if isinstance(bound, str) else bound.describe(cfg)))
        return out

    def within(self, value: Any, bounds: list[tuple[str, float, str]]) -> bool:
        tests = {">": float.__gt__, ">=": float.__ge__, "<": float.__lt__, "<=": float.__le__}
        return all(tests[op](float(v), limit) for v in self.numbers_of(value) for op, limit, _ in bounds)

    def relate(self, value: Any, cfg: Mapping[str, Any], key: str) -> None:
        """Check the bounds that depend on other keys, then the ``check`` hook."""
        if not self.within(value, self.bounds(cfg)):
            self._refuse(key, value, cfg)
        if self.check is not None and value is not None:
            complaint = self.check(value, cfg)
            if complaint:
                raise ConfigError(f"{key}: {complaint}")

    def allowed(self, cfg: Mapping[str, Any] | None = None) -> str:
        """What the spec accepts, in words: ``a finite number in (0, 1]``."""
        noun = _NOUNS[self.kind]
        if self.kind == "choice":
            noun += " " + ", ".join(map(_show, self.choices))
        elif self.kind in ("list", "pair"):
            each = "integers" if self.item == "int" else "finite numbers"
            noun = (f"[low, high]: two {each} with low <= high" if self.kind == "pair"
                    else f"a list of {self.min_len}+ {each}" if self.min_len > 1
                    else f"a non-empty list of {each}" if self.min_len == 1 else f"a list of {each}")
            if self.item == "any":
                noun = "a list" if self.min_len == 0 else "a non-empty list"
        text = noun + _bounds_text(self.bounds(cfg), each=self.kind in ("list", "pair"))
        return f"null or {text}" if self.null else text

    def _refuse(self, key: str, value: Any, cfg: Mapping[str, Any] | None = None) -> None:
        reason = f" ({self.why})" if self.why else ""
        raise ConfigError(f"{key}: must be {self.allowed(cfg)}, got {value!r}{reason}")


def _plain(value: Any) -> Any:
    """numpy scalars as Python ones (for comparisons and YAML)."""
    return value.item() if isinstance(value, np.generic) else value


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return str(int(value)) if value.is_integer() and abs(value) < 1e15 else f"{value:.6g}"
    return repr(value)


def _bounds_text(bounds: list[tuple[str, float, str]], each: bool) -> str:
    """`` in (0, 1]`` for two fixed bounds, else `` > 0 and <= 12 (road.lanes × road.lane_width)``."""
    if not bounds:
        return ""
    lead = ", each" if each else ""
    ops = [op for op, _, _ in bounds]
    if len(bounds) == 2 and not any(label for _, _, label in bounds) and ops[0][0] == ">" and ops[1][0] == "<":
        (lo_op, lo, _), (hi_op, hi, _) = bounds
        return (f"{lead} in {'[' if lo_op == '>=' else '('}{_show(lo)}, "
                f"{_show(hi)}{']' if hi_op == '<=' else ')'}")
    parts = [f"{op} {_show(limit)}" + (f" ({label})" if label else "") for op, limit, label in bounds]
    return lead + " " + " and ".join(parts)


def number(*, gt: Bound = None, ge: Bound = None, lt: Bound = None, le: Bound = None, null: bool = False,
           check: Check | None = None, derive: Derive | None = None, why: str = "", as_float: bool = True,
           from_text: bool = False) -> Spec:
    """A finite number (an int is accepted and returned as a float unless ``as_float=False``)."""
    return Spec("number", gt, ge, lt, le, null, check=check, derive=derive, why=why, as_float=as_float,
                from_text=from_text)


def integer(*, gt: Bound = None, ge: Bound = None, lt: Bound = None, le: Bound = None, null: bool = False,
            check: Check | None = None, why: str = "") -> Spec:
    """An integer (``True``/``False`` are not integers here)."""
    return Spec("int", gt, ge, lt, le, null, check=check, why=why)


def flag(*, check: Check | None = None) -> Spec:
    """``true`` or ``false``."""
    return Spec("bool", check=check)


def text(*, null: bool = False, check: Check | None = None) -> Spec:
    """A string."""
    return Spec("str", null=null, check=check)


def path(*, check: Check | None = None) -> Spec:
    """A non-empty file path, ``str`` or ``os.PathLike``; returned as a ``str``."""
    return Spec("path", check=check)


def choice(*options: Any, null: bool = False) -> Spec:
    """One of ``options`` (compared by value and type)."""
    return Spec("choice", null=null, choices=tuple(options))


def numbers(*, gt: Bound = None, ge: Bound = None, lt: Bound = None, le: Bound = None, min_len: int = 1,
            item: str = "number", check: Check | None = None, why: str = "", from_text: bool = False) -> Spec:
    """A list of at least ``min_len`` finite numbers (``item="int"``: integers), each within the
    bounds; a tuple or 1-D array is accepted and returned as a list. ``from_text``: elements
    such as ``"1e6"`` are read as numbers (YAML 1.1, and so ``--env-config K=[1e6]``, reads them
    as text)."""
    return Spec("list", gt, ge, lt, le, item=item, min_len=min_len, check=check, why=why, from_text=from_text)


def pair(*, gt: Bound = None, ge: Bound = None, lt: Bound = None, le: Bound = None,
         check: Check | None = None, why: str = "") -> Spec:
    """A range ``[low, high]``: two finite numbers with low <= high, both within the bounds."""
    return Spec("pair", gt, ge, lt, le, check=check, why=why)


def mapping(*, null: bool = False, check: Check | None = None) -> Spec:
    """A dict taken whole (not merged key by key: e.g. ``policy_kwargs``)."""
    return Spec("mapping", null=null, check=check)


def free(*, check: Check | None = None, derive: Derive | None = None) -> Spec:
    """Any value, replaced whole (the ``check`` hook vets it: e.g. a preset name or a dict)."""
    return Spec("any", check=check, derive=derive)


Schema = Mapping[str, Spec]
"""Dotted key -> spec; a ``*`` segment matches any name (``"presets.*.density"``)."""


def infer_spec(default: Any, *, loose_numbers: bool = False) -> Spec:
    """The spec a default implies: its kind, any sign. ``loose_numbers``: ints and floats stand
    for each other and keep their own type (for configs owned by others, e.g. highway-env's)."""
    if isinstance(default, (bool, np.bool_)):
        return flag()
    if isinstance(default, Integral) and not loose_numbers:
        return integer()
    if isinstance(default, Real):
        return number(as_float=not loose_numbers)
    if isinstance(default, str):
        return text()
    if isinstance(default, Mapping):
        return mapping()
    if isinstance(default, (list, tuple)):
        elems = [infer_spec(v, loose_numbers=loose_numbers).kind for v in default]
        if elems and set(elems) <= {"number", "int"}:
            item = "int" if set(elems) == {"int"} else "number"
            return replace(numbers(item=item), as_float=not loose_numbers)
        return Spec("list", item="any", min_len=0)
    return free()


def infer_schema(defaults: Mapping[str, Any], *, sections: bool = True,
                 loose_numbers: bool = False) -> dict[str, Spec]:
    """A schema read off the defaults' kinds (``sections=False``: nested dicts are taken whole)."""
    if not sections:
        return {key: infer_spec(value, loose_numbers=loose_numbers) for key, value in defaults.items()}
    return {dotted: infer_spec(get_key(defaults, dotted), loose_numbers=loose_numbers)
            for dotted, _ in _leaves(defaults, {})}


# --- resolve -----------------------------------------------------------------------------------

def get_key(cfg: Mapping[str, Any], dotted: str) -> Any:
    """``cfg["a"]["b"]`` for ``"a.b"``."""
    node: Any = cfg
    for part in dotted.split("."):
        node = node[part]
    return node


def _set_key(cfg: dict, dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    node = cfg
    for part in parents:
        node = node[part]
    node[last] = value


def spec_for(schema: Schema, dotted: str) -> Spec | None:
    """The spec of ``dotted``: an exact entry, else one whose ``*`` segments match."""
    if dotted in schema:
        return schema[dotted]
    parts = dotted.split(".")
    for pattern, spec in schema.items():
        pat = pattern.split(".")
        if "*" in pat and len(pat) == len(parts) and all(p in ("*", q) for p, q in zip(pat, parts, strict=True)):
            return spec
    return None


def schema_gaps(defaults: Mapping[str, Any], schema: Schema) -> tuple[list[str], list[str]]:
    """``(keys of the defaults without a spec, specs that match no key)``: both empty for a
    complete schema (each family's test asserts it)."""
    keys = [dotted for dotted, _ in _leaves(defaults, schema)]
    missing = [key for key in keys if spec_for(schema, key) is None]
    stale = [pattern for pattern in schema if not any(spec_for({pattern: schema[pattern]}, key) for key in keys)]
    return missing, stale


def _is_section(default: Any, spec: Spec | None) -> bool:
    return isinstance(default, Mapping) and spec is None


def _label(where: str, dotted: str) -> str:
    return f"{where}.{dotted}" if where else dotted


def _merge(out: dict, overrides: Any, schema: Schema, where: str, prefix: str, given: set[str]) -> None:
    """Merge ``overrides`` into the section ``out`` (a copy of the defaults) in place, noting the
    dotted keys the user set in ``given``."""
    if overrides is None:  # an empty YAML section
        return
    if not isinstance(overrides, Mapping):
        here = _label(where, prefix[:-1]) if prefix else (where or "config")
        keys = ", ".join(sorted(map(str, out)))
        raise ConfigError(f"{here}: must be a mapping (keys: {keys}), got {overrides!r}")
    for key, value in overrides.items():
        dotted = f"{prefix}{key}"
        if key not in out:
            known = ", ".join(sorted(map(str, out)))
            raise ConfigError(f"unknown key {_label(where, dotted)!r}; known keys here: {known}")
        if _is_section(out[key], spec_for(schema, dotted)):
            _merge(out[key], value, schema, where, dotted + ".", given)
        else:
            out[key] = value  # parsed (and copied) with its spec
            given.add(dotted)


def _leaves(defaults: Mapping[str, Any], schema: Schema, prefix: str = "") -> list[tuple[str, Spec]]:
    """Every leaf key of the defaults, in YAML order, with its spec (or the one its default implies)."""
    out = []
    for key, value in defaults.items():
        dotted = f"{prefix}{key}"
        spec = spec_for(schema, dotted)
        if _is_section(value, spec):
            out.extend(_leaves(value, schema, dotted + "."))
        else:
            out.append((dotted, spec or infer_spec(value)))
    return out


def resolve(defaults: Mapping[str, Any], overrides: Mapping[str, Any] | None, schema: Schema, *,
            where: str = "") -> dict[str, Any]:
    """``defaults`` with ``overrides`` merged in and every value checked against ``schema``.

    ``where`` prefixes the dotted keys in messages (``"traffic"`` gives ``traffic.idm.delta``).
    Raises :class:`ConfigError` naming the first unknown key or bad value. The defaults are not
    modified; the result shares nothing with them or with ``overrides``.
    """
    baseline = copy.deepcopy(dict(defaults))
    merged = copy.deepcopy(baseline)
    given: set[str] = set()
    _merge(merged, overrides, schema, where, "", given)
    leaves = _leaves(baseline, schema)
    # overrides are parsed against the user's value; defaults too (they are data, and may be wrong)
    for dotted, spec in leaves:
        _set_key(merged, dotted, spec.parse(get_key(merged, dotted), _label(where, dotted)))
    for dotted, spec in leaves:
        if spec.derive is not None and dotted not in given:
            _set_key(merged, dotted, spec.parse(spec.derive(merged, baseline), _label(where, dotted)))
    _relate_all(merged, dict(leaves), where)
    return merged


class _Reads(Mapping):
    """A read-only view of a config that notes the dotted keys read through it."""

    def __init__(self, cfg: Mapping[str, Any], seen: set[str], prefix: str = "") -> None:
        self._cfg, self._seen, self._prefix = cfg, seen, prefix

    def __getitem__(self, key: str) -> Any:
        value = self._cfg[key]
        dotted = f"{self._prefix}{key}"
        self._seen.add(dotted)
        return _Reads(value, self._seen, dotted + ".") if isinstance(value, Mapping) else value

    def __iter__(self):
        return iter(self._cfg)

    def __len__(self) -> int:
        return len(self._cfg)


def _reads(spec: Spec, value: Any, cfg: Mapping[str, Any]) -> set[str]:
    """The keys a spec's bounds and check read."""
    seen: set[str] = set()
    view = _Reads(cfg, seen)
    try:
        spec.bounds(view)
        if spec.check is not None and value is not None:
            spec.check(value, view)
    except ConfigError:  # raised again, in order, by relate
        pass
    return seen


def _relate_all(merged: dict, specs: dict[str, Spec], where: str) -> None:
    """Check every cross-key bound and rule, a key's after those of the keys it reads, so that
    a bad value is reported under its own key and not under a key computed from it."""
    done: set[str] = set()

    def visit(dotted: str, path: frozenset[str]) -> None:
        if dotted in done or dotted in path:
            return
        spec, value = specs[dotted], get_key(merged, dotted)
        reads = _reads(spec, value, merged)
        for dep in (key for key in specs if key in reads):
            visit(dep, path | {dotted})
        spec.relate(value, merged, _label(where, dotted))
        done.add(dotted)

    for dotted in specs:
        visit(dotted, frozenset())


def merge(defaults: Mapping[str, Any], overrides: Mapping[str, Any] | None, *, where: str = "config",
          free_keys: frozenset[str] = frozenset()) -> dict[str, Any]:
    """``resolve`` with the schema read off the defaults (kept for modules not yet on a schema).

    ``free_keys`` name entries whose value may change kind; the caller validates those itself.
    """
    schema = {key: free() for key in free_keys}
    return resolve(defaults, overrides, schema, where="" if where == "config" else where)
