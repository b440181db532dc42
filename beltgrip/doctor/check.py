"""One check's result and its line."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Check:
    """`name`: what was checked (`motors/finger_left: settings`); `detail`: what was found;
    `hint`: what to do about a failure."""

    name: str
    ok: bool
    detail: str
    hint: str = ""

    def line(self) -> str:
        mark = "ok  " if self.ok else "FAIL"
        tail = f"  -> {self.hint}" if (self.hint and not self.ok) else ""
        return f"[{mark}] {self.name}: {self.detail}{tail}"


def failed(checks: list[Check]) -> list[Check]:
    return [c for c in checks if not c.ok]
