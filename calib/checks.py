"""Validation checks: the pass/fail verdicts every command reports.

A command exits 0 when all its checks pass and 1 when any fails (the data were fine, the
sensor or calibration is not); input problems never get this far (exit 2).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Check:
    """One verdict: `value` compared with `limit` (value <= limit unless comparison is '>=')."""

    name: str
    value: float | None
    limit: float
    unit: str
    passed: bool
    detail: str = ""
    comparison: str = "<="

    def summary(self) -> dict:
        return {
            "name": self.name,
            "value": self.value,
            "comparison": self.comparison,
            "limit": self.limit,
            "unit": self.unit,
            "pass": self.passed,
            "detail": self.detail,
        }


def all_passed(checks: list[Check]) -> bool:
    return all(check.passed for check in checks)


def exit_code(checks: list[Check]) -> int:
    """0 when every check passed, 1 otherwise."""
    return 0 if all_passed(checks) else 1
