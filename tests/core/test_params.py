"""core.params: per-field rules (bounds, choices, finite floats, regex, length) in from_dict."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from stages.core.errors import ParamsError
from stages.core.params import (
    Rule,
    at_least,
    check_value,
    choice,
    fraction,
    from_dict,
    load_section,
    load_yaml,
    param,
    pattern,
    positive,
)


@dataclass(frozen=True)
class Inner:
    """A nested section."""

    n: int = at_least(1, default=1)


@dataclass(frozen=True)
class Demo:
    """Every kind of rule once."""

    rate_hz: float = positive(10.0)
    workers: int = at_least(0, default=0)
    share: float = fraction(0.5)
    level: float = param(0.9, gt=0, lt=1)
    mode: str = choice("a", "b")
    regex: str = pattern("")
    k: tuple[float, ...] | None = param(None, gt=0, length=4)
    pair: tuple[float, float] = (1.0, 2.0)
    free: float = 0.5  # no rule: any finite number
    wild: float = param(0.0, finite=False)  # NaN and inf allowed
    inner: Inner = field(default_factory=Inner)


def err(data: dict, cls: type = Demo) -> str:
    with pytest.raises(ParamsError) as e:
        from_dict(cls, data, "p.yaml:demo")
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_defaults_load_and_every_rule_passes_them() -> None:
    d = from_dict(Demo, {}, "p.yaml:demo")
    assert d == Demo()
    assert d.rate_hz == 10.0 and d.mode == "a" and d.inner.n == 1


def test_good_values_are_kept() -> None:
    d = from_dict(Demo, {"rate_hz": 1, "workers": 3, "share": 1, "level": 0.5, "mode": "b",
                         "regex": "^p[0-9]+", "k": [500, 500, 320, 240], "wild": float("inf")},
                  "p.yaml:demo")  # fmt: skip
    assert (d.rate_hz, d.workers, d.share, d.mode, d.k) == (1.0, 3, 1.0, "b", (500, 500, 320, 240))
    assert isinstance(d.rate_hz, float) and d.wild == float("inf")


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ({"rate_hz": 0}, "p.yaml:demo.rate_hz: must be > 0, got 0"),
        ({"rate_hz": -100.0}, "p.yaml:demo.rate_hz: must be > 0, got -100"),
        ({"rate_hz": 1e-300 * 0}, "p.yaml:demo.rate_hz: must be > 0, got 0"),
        ({"workers": -1}, "p.yaml:demo.workers: must be >= 0, got -1"),
        ({"share": 1.5}, "p.yaml:demo.share: must be in [0, 1], got 1.5"),
        ({"share": -0.25}, "p.yaml:demo.share: must be in [0, 1], got -0.25"),
        ({"level": 1}, "p.yaml:demo.level: must be in (0, 1), got 1"),
        ({"level": 0}, "p.yaml:demo.level: must be in (0, 1), got 0"),
        ({"mode": "c"}, "p.yaml:demo.mode: must be one of a, b; got 'c'"),
        ({"k": [1, 2, 3]}, "p.yaml:demo.k: must have 4 values, got 3"),
        ({"k": [1, 2, 0, 4]}, "p.yaml:demo.k[2]: must be > 0, got 0"),
        ({"pair": [1.0]}, "p.yaml:demo.pair: expected 2 values, got 1"),
        ({"inner": {"n": 0}}, "p.yaml:demo.inner.n: must be >= 1, got 0"),
    ],
)
def test_out_of_range_names_the_key_and_the_rule(data: dict, expected: str) -> None:
    assert err(data) == expected


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
@pytest.mark.parametrize("key", ["rate_hz", "share", "level", "free"])
def test_every_float_must_be_finite_by_default(key: str, bad: float) -> None:
    assert err({key: bad}) == f"p.yaml:demo.{key}: must be a finite number, got {bad}"


def test_non_finite_inside_a_list_names_the_element() -> None:
    msg = err({"k": [1, 2, float("nan"), 4]})
    assert msg == "p.yaml:demo.k[2]: must be a finite number, got nan"


def test_a_field_may_allow_non_finite() -> None:
    d = from_dict(Demo, {"wild": float("nan")}, "p.yaml:demo")
    assert d.wild != d.wild  # NaN kept


def test_bad_regex_is_refused() -> None:
    msg = err({"regex": "p(0"})
    assert msg.startswith("p.yaml:demo.regex: not a valid regular expression (")


def test_unknown_missing_and_type_messages_keep_their_shape() -> None:
    assert err({"rate": 1, "zz": 2}) == "p.yaml:demo: unknown key(s) rate, zz"
    assert err({1: 2, "x": 3}) == "p.yaml:demo: unknown key(s) 1, x"  # mixed key types sort
    assert err({"rate_hz": "fast"}) == "p.yaml:demo.rate_hz: expected a number, got 'fast'"
    assert err({"workers": 1.5}) == "p.yaml:demo.workers: expected an integer, got 1.5"
    assert err({"workers": True}) == "p.yaml:demo.workers: expected an integer, got True"

    @dataclass(frozen=True)
    class Needs:
        """Required fields with rules."""

        lr: float = positive()
        epochs: int = at_least(1)

    assert err({}, Needs) == "p.yaml:demo: missing key(s) lr, epochs"
    assert err({"lr": 0.1, "epochs": 0}, Needs) == "p.yaml:demo.epochs: must be >= 1, got 0"


def test_a_section_that_is_not_a_mapping() -> None:
    assert err([1, 2]) == "p.yaml:demo: expected a mapping, got [1, 2]"  # type: ignore[arg-type]


def test_rule_bounds_in_words() -> None:
    assert Rule(gt=0).bounds() == "> 0"
    assert Rule(ge=1).bounds() == ">= 1"
    assert Rule(lt=1).bounds() == "< 1"
    assert Rule(le=2.5).bounds() == "<= 2.5"
    assert Rule(ge=0, lt=1).bounds() == "in [0, 1)"
    check_value(None, Rule(gt=0), "x")  # None (an optional left out) passes every rule


def write(tmp_path: Path, text: str | bytes) -> Path:
    p = tmp_path / "params.yaml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def test_invalid_yaml_is_one_line_with_line_and_column(tmp_path: Path) -> None:
    p = write(tmp_path, "glove:\n  hand: [right\n  actor: x\n")
    with pytest.raises(ParamsError) as e:
        load_yaml(p)
    assert str(e.value) == (f"{p}: not valid YAML (line 3, column 8: expected ',' or ']', "
                            "but got ':')")  # fmt: skip
    p = write(tmp_path, "a: 1\n\tb: 2\n")
    with pytest.raises(ParamsError) as e:
        load_yaml(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{p}: not valid YAML (line 2, column 1: ")


def test_not_utf8_not_a_mapping_and_unreadable(tmp_path: Path) -> None:
    with pytest.raises(ParamsError, match=r"not UTF-8 text \(byte 3\)$"):
        load_yaml(write(tmp_path, b"a: \xff\n"))
    with pytest.raises(ParamsError, match=r"top level must be a mapping$"):
        load_yaml(write(tmp_path, "- 1\n- 2\n"))
    with pytest.raises(ParamsError,
                       match=r"cannot read params file \(a folder, not a regular file\)$"):
        load_yaml(tmp_path)


def test_load_section_names_the_file_and_section(tmp_path: Path) -> None:
    p = write(tmp_path, "demo:\n  rate_hz: .nan\n")
    with pytest.raises(ParamsError) as e:
        load_section(Demo, "demo", p)
    assert str(e.value) == f"{p}:demo.rate_hz: must be a finite number, got nan"
    with pytest.raises(ParamsError, match=r"missing section 'other'$"):
        load_section(Demo, "other", p)


def test_a_key_given_twice_is_refused_with_its_position(tmp_path: Path) -> None:
    p = write(tmp_path, "glove:\n  output_rate_hz: 10\n  hand: right\n  output_rate_hz: 30\n")
    with pytest.raises(ParamsError) as e:
        load_yaml(p)
    assert str(e.value) == f"{p}: not valid YAML (line 4, column 3: duplicate key 'output_rate_hz')"
    p = write(tmp_path, "a: &x {p: 1}\nb:\n  <<: *x\n  q: 2\n")  # merge keys still work
    assert load_yaml(p) == {"a": {"p": 1}, "b": {"p": 1, "q": 2}}


def test_the_project_params_has_no_duplicate_keys(root: Path) -> None:
    assert "glove" in load_yaml(root / "params.yaml")


@dataclass(frozen=True)
class Heads:
    """A field that must divide another."""

    width: int = at_least(1, default=32)
    heads: int = at_least(1, default=4, divides="width")


def test_divides_names_both_fields() -> None:
    assert from_dict(Heads, {"heads": 8}, "p.yaml:t").heads == 8
    assert err({"heads": 3}, Heads) == "p.yaml:demo.heads: must divide width (32), got 3"
    assert err({"width": 30}, Heads) == "p.yaml:demo.heads: must divide width (30), got 4"
    assert err({"heads": 0}, Heads) == "p.yaml:demo.heads: must be >= 1, got 0"
