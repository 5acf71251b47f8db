"""Load params.yaml sections into frozen dataclasses; unknown, missing or impossible values: errors.

A field states what it may hold through its metadata, declared with the helpers below:

    rate_hz: float = positive(100.0)        # > 0
    workers: int = at_least(0, 0)           # >= 0
    share: float = fraction(0.2)            # in [0, 1]
    hand: str = choice("right", "left")     # one of these (the first is the default)

`from_dict` checks every field of every section against its rule; every float must be finite unless
its rule says `finite=False`. Each error names the full key, e.g.
`params.yaml:glove.output_rate_hz: must be > 0, got 0`.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from stages.core.errors import ParamsError
from stages.core.reading import PARAMS_LIMIT, Unreadable, read_small

T = TypeVar("T")

DEFAULT_PARAMS = Path("params.yaml")
INT64_MAX = 2**63 - 1
RULE = "reachcast.rule"  # the dataclass field metadata key that holds a field's Rule
_MISSING: Any = dataclasses.MISSING


@dataclasses.dataclass(frozen=True)
class Rule:
    """What a params value may be; a tuple or list value applies it to each element."""

    gt: float | None = None  # exclusive lower bound
    ge: float | None = None  # inclusive lower bound
    lt: float | None = None  # exclusive upper bound
    le: float | None = None  # inclusive upper bound
    choices: tuple[Any, ...] | None = None  # the allowed values
    finite: bool = True  # reject NaN and +-inf
    regex: bool = False  # a string that must compile with re.compile
    length: int | None = None  # a tuple or list of exactly this many values
    divides: str | None = None  # an int that must divide this other field of the same section

    def bounds(self) -> str:
        """Return the allowed range in words: '> 0', '>= 1', 'in [0, 1)'."""
        lo = (f"[{_show(self.ge)}" if self.ge is not None else
              f"({_show(self.gt)}" if self.gt is not None else None)
        hi = (f"{_show(self.le)}]" if self.le is not None else
              f"{_show(self.lt)})" if self.lt is not None else None)
        if lo and hi:
            return f"in {lo}, {hi}"
        if lo:
            return (">= " if lo[0] == "[" else "> ") + lo[1:]
        if hi:
            return ("<= " if hi[-1] == "]" else "< ") + hi[:-1]
        return "any number"


def param(
    default: Any = _MISSING,
    *,
    default_factory: Callable[[], Any] | Any = _MISSING,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[Any, ...] | None = None,
    finite: bool = True,
    regex: bool = False,
    length: int | None = None,
    divides: str | None = None,
) -> Any:
    """Declare a dataclass field with a Rule (no default: the key is required)."""
    rule = Rule(gt=gt, ge=ge, lt=lt, le=le, choices=choices, finite=finite, regex=regex,
                length=length, divides=divides)
    return dataclasses.field(default=default, default_factory=default_factory,
                             metadata={RULE: rule})


def positive(default: Any = _MISSING, **kw: Any) -> Any:
    """Declare a field that must be > 0."""
    return param(default, gt=0, **kw)


def at_least(lo: float, default: Any = _MISSING, **kw: Any) -> Any:
    """Declare a field that must be >= lo."""
    return param(default, ge=lo, **kw)


def fraction(default: Any = _MISSING, **kw: Any) -> Any:
    """Declare a field that must lie in [0, 1] (narrow it with gt/lt)."""
    kw.setdefault("ge", None if "gt" in kw else 0)
    kw.setdefault("le", None if "lt" in kw else 1)
    return param(default, **kw)


def choice(*options: Any, default: Any = None, **kw: Any) -> Any:
    """Declare a field that must be one of `options`; its default is the first unless given."""
    return param(options[0] if default is None else default, choices=options, **kw)


def pattern(default: Any = _MISSING, **kw: Any) -> Any:
    """Declare a string field that must be a valid regular expression."""
    return param(default, regex=True, **kw)


def _show(v: Any) -> str:
    """Return a value as the error shows it: 0 for 0.0, nan, 'text' quoted."""
    if isinstance(v, float):
        return str(int(v)) if v.is_integer() else repr(v)
    return repr(v) if isinstance(v, str) else str(v)


def _one_line(text: str) -> str:
    """Return text with every run of whitespace (newlines included) as one space."""
    return " ".join(str(text).split())


MAX_INT_DIGITS = 32  # an integer param past 32 digits is a typo or an attack, never a setting


MAX_VALUES = 100_000  # values in the file once every alias is expanded (the project's: ~1,500)


class _UniqueKeyLoader(yaml.SafeLoader):
    """A SafeLoader that refuses a key given twice in one mapping (YAML keeps the last silently)
    and an integer too long to be a setting (Python refuses to parse one of over 4,300 digits).
    """

    def construct_yaml_int(self, node: yaml.ScalarNode) -> Any:
        digits = sum(c.isdigit() for c in str(node.value))
        if digits > MAX_INT_DIGITS:
            raise yaml.constructor.ConstructorError(
                None, None, f"an integer of {digits} digits is out of range "
                f"(at most {MAX_INT_DIGITS})", node.start_mark)
        return super().construct_yaml_int(node)

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=deep)
            if not isinstance(key, typing.Hashable):
                continue  # the base class refuses it
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {_one_line(repr(key))}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor("tag:yaml.org,2002:int", _UniqueKeyLoader.construct_yaml_int)


def load_yaml(path: str | Path = DEFAULT_PARAMS) -> dict[str, Any]:
    """Read a params file into a dict."""
    p = Path(path)
    try:
        raw = read_small(p, PARAMS_LIMIT)  # a FIFO, /dev/zero or a symlink loop: one error
    except Unreadable as err:
        raise ParamsError(f"{p}: cannot read params file ({err})") from err
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ParamsError(f"{p}: not UTF-8 text (byte {err.start})") from err
    try:
        loader = _UniqueKeyLoader(text)  # a SafeLoader: no tag runs code
        try:
            data = loader.get_single_data() or {}
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        problem = _one_line(err.problem or err.context or "syntax error")
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise ParamsError(f"{p}: not valid YAML ({where}{problem})") from err
    except (yaml.YAMLError, RecursionError) as err:
        raise ParamsError(f"{p}: not valid YAML ({_one_line(str(err)) or 'too deeply nested'})"
                          ) from err
    if not isinstance(data, dict):
        raise ParamsError(f"{p}: top level must be a mapping")
    size = _expanded_size(data, {}, set())
    if size is None:
        raise ParamsError(f"{p}: an alias (*name) refers to the value that holds it")
    if size > MAX_VALUES:  # a 1 KB "billion laughs" file expands to gigabytes once walked
        raise ParamsError(f"{p}: expands to {size:.3g} values through its aliases (*name), over "
                          f"the {MAX_VALUES} a params file may hold")
    return data


def _expanded_size(obj: Any, memo: dict[int, int], active: set[int]) -> int | None:
    """Return how many values obj holds with every shared (aliased) part counted each time it
    appears, in time linear in the distinct parts; None for a part that contains itself."""
    if not isinstance(obj, dict | list):
        return 1
    key = id(obj)
    if key in memo:
        return memo[key]
    if key in active:
        return None
    active.add(key)
    total = 1
    for child in (obj.values() if isinstance(obj, dict) else obj):
        n = _expanded_size(child, memo, active)
        if n is None:
            return None
        total += n
    active.discard(key)
    memo[key] = total
    return total


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise ParamsError(f"{where}: expected a mapping")
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ParamsError as err:
                errors.append(str(err))
        raise ParamsError(errors[0] if errors else f"{where}: bad value {value!r}")
    if origin in (tuple, list):
        if not isinstance(value, list | tuple):
            raise ParamsError(f"{where}: expected a list, got {value!r}")
        fixed = origin is tuple and len(args) > 1 and Ellipsis not in args
        if fixed and len(value) != len(args):
            raise ParamsError(f"{where}: expected {len(args)} values, got {len(value)}")
        inner = [args[i] if fixed else (args[0] if args else Any) for i in range(len(value))]
        items = [_coerce(v, inner[i], f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ParamsError(f"{where}: expected a mapping, got {value!r}")
        _kt, vt = args if args else (Any, Any)
        return {k: _coerce(v, vt, f"{where}.{k}") for k, v in value.items()}
    if tp is Any:
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamsError(f"{where}: expected a number, got {_one_line(repr(value))[:80]}")
        try:
            return float(value)
        except OverflowError as err:  # an int past 1.8e308
            raise ParamsError(f"{where}: out of range, got an integer of "
                              f"{len(str(abs(value)))} digits") from err
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamsError(f"{where}: expected an integer, got {_one_line(repr(value))[:80]}")
        if abs(value) > INT64_MAX:  # numpy, torch and Parquet hold at most 64 bits
            raise ParamsError(f"{where}: out of range (at most 2^63 - 1), got an integer of "
                              f"{len(str(abs(value)))} digits")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ParamsError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def _check_finite(value: Any, where: str) -> None:
    """Raise ParamsError naming the first NaN or infinite float anywhere in value."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ParamsError(f"{where}: must be a finite number, got {_show(value)}")
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_finite(v, f"{where}[{i}]")
    elif isinstance(value, dict):
        for k, v in value.items():
            _check_finite(v, f"{where}.{k}")


def _check_one(value: Any, rule: Rule, where: str) -> None:
    """Check one scalar against the rule's choices, bounds and regex."""
    if rule.choices is not None and value not in rule.choices:
        options = ", ".join(str(c) for c in rule.choices)
        raise ParamsError(f"{where}: must be one of {options}; got {_show(value)}")
    if isinstance(value, int | float) and not isinstance(value, bool):
        if isinstance(value, float) and math.isnan(value):
            return  # finite=False lets NaN through; no bound applies to it
        bad = ((rule.gt is not None and not value > rule.gt)
               or (rule.ge is not None and not value >= rule.ge)
               or (rule.lt is not None and not value < rule.lt)
               or (rule.le is not None and not value <= rule.le))
        if bad:
            raise ParamsError(f"{where}: must be {rule.bounds()}, got {_show(value)}")
    if rule.regex and isinstance(value, str):
        try:
            re.compile(value)
        except re.error as err:
            raise ParamsError(f"{where}: not a valid regular expression ({err})") from err


def check_value(value: Any, rule: Rule, where: str, section: Any = None) -> None:
    """Raise ParamsError naming `where` if value breaks the rule (None always passes)."""
    if rule.finite:
        _check_finite(value, where)
    if value is None:
        return
    if rule.divides is not None and section is not None:
        other = getattr(section, rule.divides)
        if isinstance(value, int) and value > 0 and isinstance(other, int) and other % value:
            raise ParamsError(f"{where}: must divide {rule.divides} ({other}), got {value}")
    if isinstance(value, list | tuple):
        if rule.length is not None and len(value) != rule.length:
            raise ParamsError(f"{where}: must have {rule.length} values, got {len(value)}")
        for i, v in enumerate(value):
            _check_one(v, rule, f"{where}[{i}]")
        return
    _check_one(value, rule, where)


def rule_of(f: dataclasses.Field[Any]) -> Rule:
    """Return a dataclass field's Rule (the default: finite floats, nothing else)."""
    got = f.metadata.get(RULE)
    return got if isinstance(got, Rule) else Rule()


def check(obj: Any, where: str) -> None:
    """Check every field of params dataclass `obj` against its rule; raise on the first break."""
    for f in dataclasses.fields(obj):
        check_value(getattr(obj, f.name), rule_of(f), f"{where}.{f.name}", obj)


def from_dict(cls: type[T], data: dict[str, Any], where: str) -> T:
    """Build dataclass `cls` from `data`, naming every unknown or missing key and bad value."""
    if not isinstance(data, dict):
        raise ParamsError(f"{where}: expected a mapping, got {_one_line(repr(data))}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    hints = typing.get_type_hints(cls)
    unknown = sorted(str(k) for k in set(data) - set(fields))
    if unknown:
        raise ParamsError(f"{where}: unknown key(s) {_one_line(', '.join(unknown))}")
    kwargs: dict[str, Any] = {}
    missing = []
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _coerce(data[name], hints[name], f"{where}.{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            missing.append(name)
    if missing:
        raise ParamsError(f"{where}: missing key(s) {', '.join(missing)}")
    obj = cls(**kwargs)
    check(obj, where)
    return obj


def load_section(cls: type[T], section: str, path: str | Path = DEFAULT_PARAMS) -> T:
    """Load one top-level section of the params file into `cls`."""
    data = load_yaml(path)
    if section not in data:
        raise ParamsError(f"{path}: missing section '{section}'")
    return from_dict(cls, data[section] or {}, f"{path}:{section}")
