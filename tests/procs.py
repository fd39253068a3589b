"""Helpers of the tests that inject faults into a launched graph."""
import time
from pathlib import Path


def child_pid(parent: int, executable: str, timeout: float = 30.0, not_pid: int = 0) -> int:
    """The pid of the launcher's child running `executable` (from /proc, our own children
    only), other than `not_pid` (a respawned node's new process)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for task in Path(f"/proc/{parent}/task").iterdir():
            for pid in (task / "children").read_text().split():
                try:
                    cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                except OSError:
                    continue
                if int(pid) != not_pid and any(Path(c.decode()).name == executable
                                               for c in cmd[:2]):
                    return int(pid)
        time.sleep(0.05)
    raise AssertionError(f"no child {executable} of {parent}")
