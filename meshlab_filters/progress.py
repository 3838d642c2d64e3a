"""One progress display for every long loop of the package.

Use :func:`progress_bar` wherever work runs over frames, pairs or sequences,
instead of setting up tqdm by hand::

    from meshlab_filters.progress import progress_bar

    for frame in progress_bar(frames, desc="track", enabled=progress):
        ...

    with progress_bar(total=len(todo), desc="track", enabled=progress) as bar:
        for fut in as_completed(futures):
            ...
            bar.update(1)

What it shows depends on where standard error goes:

- on a terminal, a tqdm bar on stderr; while the bar is shown, log records
  that would go to the console (handlers of the root and ``meshlab_filters``
  loggers writing to stdout/stderr) are written with ``tqdm.write`` so that they
  appear above the bar instead of breaking into it;
- otherwise (a file, a pipe, a CI log), one INFO log line per step on the
  ``meshlab_filters.progress`` logger (``track: 3/20 frames, 2.1 s, ~12 s
  left``); for more than 30 steps one per 10 steps (per 20, 30, ... beyond
  300 steps, so that a display writes at most about 30 lines), but never more
  than one a second (:data:`MIN_LINE_SECONDS`: a fast phase is one line), and
  always one for the last step.  Without a logging handler configured (a library user) these
  lines are not shown.

``enabled=False`` shows nothing; ``True`` and ``None`` (the default) both show
progress as above (``None`` is the value the library functions pass when the
caller did not choose).
"""
from __future__ import annotations

import logging
import sys
import time
from typing import Iterable, Iterator

__all__ = ["progress_bar", "Progress"]

log = logging.getLogger("meshlab_filters.progress")

#: a run with more steps than this reports one line per ``LINE_EVERY_LONG`` steps without a terminal
#: (a multiple of it beyond ``LONG_RUN * LINE_EVERY_LONG`` steps).
LONG_RUN = 30
LINE_EVERY_LONG = 10
#: without a terminal, at most one progress line per this many seconds (the last step always has its line).
MIN_LINE_SECONDS = 1.0


def line_interval(total: int | None) -> int:
    """Steps between two progress lines without a terminal: 1 up to :data:`LONG_RUN` steps, then 10, 20, ..."""
    if not total or total <= LONG_RUN:
        return 1
    return LINE_EVERY_LONG * -(-int(total) // (LONG_RUN * LINE_EVERY_LONG))


def _stderr_is_terminal() -> bool:
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):  # closed or replaced stream
        return False


class _TqdmWriteHandler(logging.StreamHandler):
    """A console handler that writes with ``tqdm.write`` so that it does not break a bar."""

    def emit(self, record):
        from tqdm import tqdm

        try:
            tqdm.write(self.format(record), file=self.stream)
            self.flush()
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception:
            self.handleError(record)


def _is_console_handler(handler: logging.Handler) -> bool:
    return (isinstance(handler, logging.StreamHandler) and not isinstance(handler, _TqdmWriteHandler)
            and getattr(handler, "stream", None) in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__))


class _LoggingToTqdm:
    """Swap console handlers of a few loggers for :class:`_TqdmWriteHandler`; undo on :meth:`restore`."""

    def __init__(self, loggers):
        self._saved = []
        for logger in loggers:
            if not any(_is_console_handler(h) for h in logger.handlers):
                continue
            old = list(logger.handlers)
            new = []
            for h in old:
                if _is_console_handler(h):
                    t = _TqdmWriteHandler(h.stream)
                    t.setFormatter(h.formatter)
                    t.setLevel(h.level)
                    for f in h.filters:
                        t.addFilter(f)
                    new.append(t)
                else:
                    new.append(h)
            logger.handlers = new
            self._saved.append((logger, old))

    def restore(self) -> None:
        for logger, old in reversed(self._saved):
            logger.handlers = old
        self._saved = []


class Progress:
    """What :func:`progress_bar` returns: iterate it, or call :meth:`update`; :meth:`close` when done.

    Also a context manager (closes on exit).  ``n`` is the number of steps done.
    """

    def __init__(self, iterable, total, desc, unit, mode):
        self.iterable = iterable
        if total is None and iterable is not None:
            try:
                total = len(iterable)
            except TypeError:
                total = None
        self.total = total
        self.desc = desc
        self.unit = unit
        self.mode = mode  # "bar", "lines" or "off"
        self.n = 0
        self._closed = False
        self._t0 = self._last_line = time.perf_counter()
        self._bar = None
        self._redirect = None
        self._every = line_interval(total)
        if mode == "bar":
            from tqdm import tqdm

            self._redirect = _LoggingToTqdm([logging.getLogger(), logging.getLogger("meshlab_filters")])
            self._bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True)

    def __iter__(self) -> Iterator:
        if self.iterable is None:
            raise TypeError("this progress display was made without an iterable; call update() instead")
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __len__(self) -> int:
        return int(self.total or 0)

    def update(self, n: int = 1) -> None:
        """Count ``n`` more steps done."""
        if self._closed or n <= 0:
            return
        before = self.n
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
        elif self.mode == "lines":
            last = self.total is not None and self.n >= self.total
            boundary = self.n // self._every > before // self._every
            if last or (boundary and time.perf_counter() - self._last_line >= MIN_LINE_SECONDS):
                self._log_line()

    def _log_line(self) -> None:
        self._last_line = time.perf_counter()
        elapsed = self._last_line - self._t0
        count = self.total if self.total else self.n
        unit = self.unit if count == 1 or self.unit.endswith("s") else self.unit + "s"
        if self.total:
            left = ""
            if 0 < self.n < self.total:
                left = f", ~{elapsed / self.n * (self.total - self.n):.0f} s left"
            log.info("%s: %d/%d %s, %.1f s%s", self.desc, self.n, self.total, unit, elapsed, left)
        else:
            log.info("%s: %d %s, %.1f s", self.desc, self.n, unit, elapsed)

    def close(self) -> None:
        """End the display (idempotent); console logging goes back to normal."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._bar is not None:
                self._bar.close()
        finally:
            if self._redirect is not None:
                self._redirect.restore()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # a generator left half-way (break) must not leave logging redirected
        try:
            self.close()
        except Exception:
            pass


def progress_bar(iterable: Iterable | None = None, *, total: int | None = None, desc: str, unit: str = "frame",
                 enabled: bool | None = None) -> Progress:
    """Progress over ``iterable`` (or ``total`` steps counted with ``update``).

    Parameters
    ----------
    iterable : iterable, optional
        Items to iterate over; the display advances after each one and closes
        at the end.  Without it, call ``update(n)`` and ``close()`` (or use the
        result as a context manager).
    total : int, optional
        Number of steps (default: ``len(iterable)`` when it has one).
    desc : str
        Short label shown before the count (``"track"``, ``"register"``).
    unit : str
        What a step is (``"frame"``, ``"pair"``, ``"seq"``).
    enabled : bool, optional
        ``False`` shows nothing.  ``True`` or ``None``: a tqdm bar on stderr when
        stderr is a terminal (console logging is routed through ``tqdm.write``
        while it is shown), else one INFO log line per step (per 10 steps for
        runs of more than 30, see :func:`line_interval`; at most one a
        second, and one for the last step).

    Returns
    -------
    Progress
        Usable like a tqdm bar: iteration, ``update(n)``, ``close()``, ``with``.
    """
    if enabled is False:
        mode = "off"
    else:
        mode = "bar" if _stderr_is_terminal() else "lines"
    return Progress(iterable, total, desc, unit, mode)
