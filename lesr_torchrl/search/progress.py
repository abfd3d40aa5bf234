"""The search's progress view: a rich live table on a terminal, log lines otherwise."""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from typing import Any

from lesr_torchrl.results import CandidateResult

__all__ = ["ProgressHook", "ProgressView"]

_log = logging.getLogger(__name__)

# Called with (key, info) for every training event: key "iter_0/cand_1" or
# "final/best_seed0", info the trainer's progress dict.
ProgressHook = Callable[[str, dict[str, Any]], None]


class ProgressView:
    """A rich live table on a terminal, plain log lines otherwise."""

    def __init__(self, hook: ProgressHook | None, console: Any = None) -> None:
        self.hook = hook
        self.rows: dict[str, dict[str, Any]] = {}
        self.title = ""
        self._live = None
        self._last_log = 0.0
        from rich.console import Console

        self.console = console or Console(stderr=True)
        # LESR_PLAIN_PROGRESS=1 forces the log lines on a terminal too.
        self.live_enabled = self.console.is_terminal and not os.environ.get("LESR_PLAIN_PROGRESS")

    def __enter__(self) -> ProgressView:
        if self.live_enabled:
            from rich.live import Live

            self._live = Live(self._table(), console=self.console, refresh_per_second=2)
            self._live.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._live is not None:
            self._live.__exit__(*exc)
            self._live = None

    def stage(self, title: str) -> None:
        self.title = title
        _log.info("%s", title)
        self._refresh()

    def add(self, key: str, total: int) -> None:
        self.rows[key] = {"steps": 0, "total": total, "score": None, "status": "queued"}
        self._refresh()

    def update(self, key: str, info: dict[str, Any]) -> None:
        row = self.rows.setdefault(key, {"steps": 0, "total": 0, "score": None, "status": ""})
        now = time.monotonic()
        if info.get("event") in ("started", "submitted"):
            row.update(status="running", t0=now, pid=info.get("pid"))
        steps = info.get("steps")
        if steps is not None:
            row["steps"] = int(steps)
            t0 = row.get("t0", now)
            row["sps"] = info.get("sps") or row["steps"] / max(now - t0, 1e-9)
        if info.get("total"):
            row["total"] = int(info["total"])
        score = info.get("score")
        if isinstance(score, int | float) and math.isfinite(score):
            row["score"] = score
        if self.hook is not None:
            self.hook(key, info)
        self._refresh()

    def done(self, key: str, result: CandidateResult) -> None:
        row = self.rows.setdefault(key, {"total": 0})
        row.update(status=result.status, score=result.score, steps=result.steps or row.get("steps"))
        _log.info(
            "%s: %s, score %.4g, %.0f s", key, result.status, result.score, result.wall_time_s
        )
        if self.hook is not None:
            self.hook(key, {"event": "finished", "status": result.status, "score": result.score})
        self._refresh()

    def _refresh(self) -> None:
        if self._live is not None:
            self._live.update(self._table())
            return
        now = time.monotonic()
        if now - self._last_log >= 30 and any(
            r.get("status") == "running" for r in self.rows.values()
        ):
            self._last_log = now
            for key, r in self.rows.items():
                if r.get("status") == "running":
                    _log.info(
                        "%s: %s/%s steps, %.0f steps/s",
                        key,
                        r.get("steps"),
                        r.get("total"),
                        r.get("sps", 0),
                    )

    def _table(self):
        from rich.table import Table

        table = Table(title=self.title, expand=False)
        for col in ("candidate", "status", "steps", "steps/s", "ETA", "last score"):
            table.add_column(col)
        for key, r in self.rows.items():
            sps = r.get("sps") or 0.0
            total, steps = r.get("total") or 0, r.get("steps") or 0
            eta = (
                f"{(total - steps) / sps:.0f} s" if sps > 0 and r.get("status") == "running" else ""
            )
            score = r.get("score")
            table.add_row(
                key,
                str(r.get("status", "")),
                f"{steps}/{total}",
                f"{sps:.0f}" if sps else "",
                eta,
                f"{score:.4g}" if isinstance(score, int | float) else "",
            )
        return table
