"""Progress of a run: a tqdm bar on a terminal, a log line every ``output.log_every_s``
wall seconds otherwise, nothing when quiet."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

__all__ = ["Progress"]


@dataclass
class Progress:
    """tqdm on a TTY, periodic log lines otherwise, nothing when quiet."""

    t_end: float
    t0: float
    quiet: bool
    log_every_s: float
    stream: object = None
    bar: object = None
    _last_log: float = 0.0
    _last_post: float = 0.0
    _wall0: float = field(default_factory=time.perf_counter)
    _step0: int = 0

    def __post_init__(self):
        self.stream = self.stream or sys.stdout
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        if not self.quiet and tty:
            import shutil as _sh

            from tqdm import tqdm
            size = _sh.get_terminal_size((100, 24))
            # a pty without a size reports 0 x 0; tqdm then hides the bar (nrows = 0)
            cols, rows = size.columns or 100, size.lines or 24
            self.bar = tqdm(total=self.t_end, initial=self.t0, unit="t", file=self.stream,
                            bar_format="{desc}{percentage:3.0f}%|{bar}| t = {n:.3f}/{total:g} "
                                       "[{elapsed}<{remaining}{postfix}]",
                            ncols=max(cols, 60), nrows=max(rows, 2), leave=True, desc="simulating ")
        self._last_log = time.perf_counter()

    def start(self, step: int):
        self._step0 = step
        self._wall0 = time.perf_counter()

    def update(self, t: float, step: int):
        now = time.perf_counter()
        if self.bar is not None:
            if now - self._last_post > 0.25:
                rate = (step - self._step0) / max(now - self._wall0, 1e-9)
                self.bar.n = min(t, self.t_end)
                self.bar.set_postfix_str(f"{rate:.0f} steps/s, step {step}", refresh=False)
                self.bar.refresh()
                self._last_post = now
        elif not self.quiet and now - self._last_log >= self.log_every_s:
            self._last_log = now
            self.log(self.line(t, step))

    def line(self, t, step):
        el = time.perf_counter() - self._wall0
        rate = (step - self._step0) / max(el, 1e-9)
        frac = (t - self.t0) / max(self.t_end - self.t0, 1e-300)
        eta = el * (1 - frac) / frac if frac > 0 else float("nan")
        return (f"t = {t:.4g} / {self.t_end:g}  step {step}  {rate:.0f} steps/s  "
                f"elapsed {el:.0f} s  ETA {eta:.0f} s")

    def log(self, text: str):
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def close(self, t, step):
        if self.bar is not None:
            rate = (step - self._step0) / max(time.perf_counter() - self._wall0, 1e-9)
            self.bar.set_postfix_str(f"{rate:.0f} steps/s, step {step}", refresh=False)
            self.bar.n = min(t, self.t_end)
            self.bar.refresh()
            self.bar.close()
