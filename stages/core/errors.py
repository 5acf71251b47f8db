"""The reachcast error hierarchy: the CLI turns any of these into one `error:` line."""

from __future__ import annotations

import re

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def printable(text: str) -> str:
    """Escape control characters (newlines, ANSI escapes) so one message stays one line."""
    return _CONTROL.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


class ReachcastError(Exception):
    """Base class of every error reachcast raises on purpose (bad input, bad params)."""


class RecordingError(ReachcastError):
    """A recording cannot be opened or read."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class MissingRoleError(ReachcastError):
    """A stage needs a topic role the recording lacks."""

    def __init__(self, path: object, role: str, topic: str, available: list[str]) -> None:
        self.role = role
        self.topic = topic
        shown = ", ".join(sorted(available)) or "none"
        super().__init__(
            f"{path}: role '{role}' needs topic '{topic}', which is missing "
            f"(topics present: {shown})"
        )


class ParamsError(ReachcastError):
    """params.yaml is missing a key, has an unknown key, or a value of the wrong type."""


class SchemaError(ReachcastError):
    """A table does not match its schema; the message lists every mismatch."""

    def __init__(self, table: str, problems: list[str]) -> None:
        self.table = table
        self.problems = problems
        super().__init__(
            f"table '{table}' does not match schemas/{table}.yaml: " + "; ".join(problems)
        )


class AssetError(ReachcastError):
    """A model file is missing or its hash is wrong."""
