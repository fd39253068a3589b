"""Progress written to a log file is lines, not one line that grows with every refresh."""
import io

from engine_common.progress import bar


def test_off_a_terminal_each_refresh_is_its_own_short_line():
    log = io.StringIO()           # not a TTY, as a log file or a pipe
    b = bar(total=1000, desc="collect", file=log, mininterval=0.0)
    for _ in range(1000):
        b.update(1)
    b.close()
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert 1 <= len(lines) <= 5 and max(map(len, lines)) <= 100    # every 30 s at most
    assert lines[-1].startswith("collect: 100%")
