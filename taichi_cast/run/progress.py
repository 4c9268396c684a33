"""The progress line of a run: the stage, the simulated time, the wall time, and an estimate of
the time left only where one can be made.

A run's end is rarely its end time (a cap, 7200 s for a part): it ends when the melt is at rest
and then all solid, so a bar over end_time predicted hours for a run of minutes. The line shows
what is known instead:

    flow 2.03 s simulated, filled 45 % | 4:30 wall
    heat only 412 s simulated, 63 % solid, about 3 min left | 9:12 wall

The flow stage gives no estimate (when the melt comes to rest is what the run finds out); the
heat-only stage extrapolates the solid fraction's rate over its last frames (wall seconds per
unit of solid fraction), which is what sets its end when the run goes on until all is solid.
"""
from __future__ import annotations

import sys

# the frames over which the heat-only stage's rate is taken
RATE_WINDOW = 4


def remaining_wall_s(history: list[tuple[float, float]], window: int = RATE_WINDOW) -> float | None:
    """Wall seconds left until the solid fraction reaches 1, from [(wall s, solid fraction)] of
    the heat-only stage's frames, or None where its rate is not yet measurable."""
    if len(history) < 2:
        return None
    (w0, f0), (w1, f1) = history[max(0, len(history) - window)], history[-1]
    if f1 <= f0 or w1 <= w0:
        return None
    return (1.0 - f1) * (w1 - w0) / (f1 - f0)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


class Progress:
    """The progress line on stderr (a tqdm bar without a total: it counts simulated seconds)."""

    def __init__(self, solidifies: bool, pour: bool):
        from tqdm import tqdm
        self.solidifies, self.pour = solidifies, pour
        self.stage, self.fill, self.solid = "flow", None, None
        self._heat_frames: list[tuple[float, float]] = []
        # a log file (not a terminal) gets a line every 10 s instead of a redraw every 0.1 s
        # miniters=0: every call may redraw, at most once per mininterval
        self.bar = tqdm(total=None, unit="s", desc="starting", bar_format="{desc} | {elapsed} wall",
                        file=sys.stderr, miniters=0,
                        mininterval=0.1 if sys.stderr.isatty() else 10.0)

    def describe(self, t: float) -> str:
        name = "heat only" if self.stage == "heat" else "flow"
        parts = [f"{name} {t:.4g} s simulated"]
        if self.pour and self.stage == "flow" and self.fill is not None:
            parts.append(f"filled {100 * self.fill:.0f} %")
        if self.solid is not None and self.solid > 0:
            parts.append(f"{100 * self.solid:.0f} % solid")
        if self.stage == "heat" and self.solidifies and (self.solid or 0.0) < 0.995:
            left = remaining_wall_s(self._heat_frames)
            if left is not None:
                parts.append(f"about {_duration(left)} left")
        return ", ".join(parts)

    def step(self, t: float):
        """Between steps (every few dozen): the simulated time; tqdm redraws at its interval."""
        self.bar.set_description_str(self.describe(t), refresh=False)
        self.bar.update(max(0.0, t - self.bar.n))

    def frame(self, t: float, stage: str, fill: float | None, solid: float | None, wall: float):
        """At each frame: the stage, the fill and the mean solid fraction of the melt."""
        if stage != self.stage:
            self._heat_frames = []
        self.stage, self.fill, self.solid = stage, fill, solid
        if stage == "heat" and solid is not None:
            self._heat_frames.append((wall, solid))
        self.step(t)

    def close(self):
        self.bar.close()
