"""Priority selection of drive commands (the ackermann_mux rule), without ROS.

Each input has a name, a priority (higher wins) and a timeout [s]. At time t the
output is the latest command of the highest-priority input whose last command
arrived within its timeout (t - t_last <= timeout); equal priorities go to the
most recent. No live input -> None (the node then commands zero speed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class MuxInput:
    """One input of the multiplexer.

    Attributes:
        name: unique input name (e.g. "teleop").
        topic: topic it listens on.
        priority: higher wins [-].
        timeout: the input counts as live this long after its last command [s] (> 0).
    """

    name: str
    topic: str
    priority: int
    timeout: float

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("MuxInput.name must be non-empty")
        if not self.topic:
            raise ValueError(f"MuxInput.topic of {self.name!r} must be non-empty")
        if isinstance(self.priority, bool) or not isinstance(self.priority, int):
            raise ValueError(f"MuxInput.priority of {self.name!r} must be an int, got {self.priority!r}")
        t = self.timeout
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0.0:
            raise ValueError(f"MuxInput.timeout of {self.name!r} must be a finite number > 0, got {t!r}")


def make_inputs(names: Sequence[str], topics: Sequence[str], priorities: Sequence[int],
                timeouts: Sequence[float]) -> tuple[MuxInput, ...]:
    """Inputs from parallel lists (the node's parameters); ValueError on a mismatch."""
    n = len(names)
    if n == 0:
        raise ValueError("the mux needs at least one input")
    if not (len(topics) == len(priorities) == len(timeouts) == n):
        raise ValueError(
            f"input_names, input_topics, input_priorities, input_timeouts must have the same length, "
            f"got {n}, {len(topics)}, {len(priorities)}, {len(timeouts)}"
        )
    if len(set(names)) != n:
        raise ValueError(f"input names must be unique, got {list(names)}")
    if len(set(topics)) != n:
        raise ValueError(f"input topics must be unique, got {list(topics)}")
    return tuple(MuxInput(str(a), str(b), int(c), float(d)) for a, b, c, d in zip(names, topics, priorities, timeouts, strict=True))


class PriorityMux:
    """Latest command per input and the selection rule (one verb: `select`)."""

    def __init__(self, inputs: Sequence[MuxInput]) -> None:
        self.inputs = {i.name: i for i in inputs}
        if len(self.inputs) != len(inputs):
            raise ValueError("input names must be unique")
        self._last: dict[str, tuple[float, Any]] = {}

    def update(self, name: str, command: Any, t: float) -> None:
        """Record a command from input `name` received at time t [s]."""
        if name not in self.inputs:
            raise KeyError(name)
        self._last[name] = (float(t), command)

    def live(self, t: float) -> list[str]:
        """Names of the inputs that published within their timeout at time t [s]."""
        out = []
        for name, (t_last, _) in self._last.items():
            if t - t_last <= self.inputs[name].timeout:
                out.append(name)
        return out

    def select(self, t: float) -> tuple[str, Any] | None:
        """(input name, its latest command) that wins at time t [s], or None."""
        best: tuple[int, float, str] | None = None
        for name in self.live(t):
            key = (self.inputs[name].priority, self._last[name][0], name)
            if best is None or key[:2] > best[:2]:
                best = key
        if best is None:
            return None
        return best[2], self._last[best[2]][1]
