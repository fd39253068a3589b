"""Progress bars that suit where they go: tqdm's live bar on a terminal; on a log file or a pipe
(a CI job, `collect-imitation > log`) one plain line per update at most every 30 s, where
tqdm's carriage returns would grow one line without end."""
from __future__ import annotations

import sys


class _Lines:
    """A text stream that turns tqdm's carriage-return refreshes into separate lines."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> int:
        text = text.replace("\r", "\n").replace("\x1b[A", "")
        lines = [ln.rstrip() for ln in text.split("\n") if ln.strip()]
        if lines:
            self.stream.write("\n".join(lines) + "\n")
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


def bar(iterable=None, file=None, **kwargs):
    """tqdm(iterable, **kwargs) on `file` (default stderr), in line mode off a terminal."""
    # tqdm is optional: a plain line where it is missing
    from tqdm import tqdm
    file = file or sys.stderr
    isatty = getattr(file, "isatty", None)
    if not (isatty and isatty()):
        kwargs = dict(kwargs, mininterval=max(30.0, kwargs.get("mininterval", 0.0)),
                      maxinterval=max(60.0, kwargs.get("maxinterval", 0.0)), ascii=True,
                      dynamic_ncols=False, ncols=100)
        file = _Lines(file)
    return tqdm(iterable, file=file, **kwargs)
