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


def verdict_line(checks: list[Check]) -> str:
    """The last line of every command: PASS, or FAIL with every failed check, its value
    and its limit, worded so that it cannot be read as a pass."""
    failed = [check for check in checks if not check.passed]
    if not failed:
        return f"PASS: all {len(checks)} checks passed"
    parts = []
    for check in failed:
        if check.unit == "" and check.value in (0.0, 1.0):  # a yes/no requirement
            parts.append(f"{check.name}: NO ({check.detail})" if check.detail else f"{check.name}: NO")
        elif check.value is None:
            parts.append(f"{check.name}: not computable ({check.detail})")
        else:
            parts.append(f"{check.name} = {check.value:.4g} {check.unit}, limit {check.comparison} {check.limit:.4g}".replace(
                "  ", " "))
    return f"FAIL: {len(failed)} of {len(checks)} checks failed: " + "; ".join(parts)
