"""Progress bar over simulated time (tqdm), for :meth:`Simulation.run`'s ``on_step`` hook.

The bar counts simulated time (``T`` for a Case), shows the rate in simulated time per wall
second and the ETA, and the latest BDF step size ``h`` and order in its postfix. It writes to
standard error and is silent when that is not a terminal (``enabled=None``).
"""

from __future__ import annotations

import sys
from types import TracebackType
from typing import IO, Any

from tqdm import tqdm

__all__ = ["RunProgress"]

_FORMAT = (
    "{desc}: {percentage:3.0f}%|{bar}| t = {n:.4g}/{total:.4g} {unit} "
    "[{elapsed}<{remaining}, {rate_fmt}{postfix}]"
)


class RunProgress:
    """A tqdm bar from ``t_start`` to ``t_end`` (time units ``unit``).

    ``enabled=None`` shows it only when ``file`` (default ``sys.stderr``) is a terminal;
    ``True``/``False`` force it. Use :meth:`on_step` as ``Simulation.run(on_step=...)``.
    """

    def __init__(
        self,
        t_start: float,
        t_end: float,
        *,
        enabled: bool | None = None,
        desc: str = "fiberrs",
        unit: str = "T",
        file: IO[str] | None = None,
    ) -> None:
        self.t_end = float(t_end)
        self.bar = tqdm(
            total=self.t_end,
            initial=float(t_start),
            desc=desc,
            unit=unit,
            bar_format=_FORMAT,
            file=file if file is not None else sys.stderr,
            disable=None if enabled is None else not enabled,
            dynamic_ncols=True,
            mininterval=0.25,
            smoothing=0.1,
            leave=True,
        )

    def on_step(self, solver: Any) -> None:
        """Advance to ``solver.t``; postfix ``h`` (step size, time units) and BDF ``order``."""
        bar = self.bar
        if bar.disable:
            return
        t = min(float(solver.t), self.t_end)
        bar.set_postfix_str(f"h={float(solver.h_abs):.2e} order={int(solver.order)}", refresh=False)
        bar.update(t - bar.n)

    def close(self) -> None:
        """Close the bar (leaves its last state on the terminal)."""
        self.bar.close()

    def __enter__(self) -> RunProgress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
