"""What the goal tests share."""

from __future__ import annotations


class Clock:
    """Unix time that moves only when told to."""

    def __init__(self, t: float = 1.7e9) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t
