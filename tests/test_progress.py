"""Progress bars: tqdm on a terminal, plain periodic lines elsewhere."""

import io
import time

from experiments.progress import LineWriter, progress


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_not_a_terminal_gives_plain_lines():
    buf = io.StringIO()
    for _ in progress(range(30), desc="work", file=buf, interval=0.02):
        time.sleep(0.002)
    bar = progress(total=5, desc="nested", file=buf, interval=0.02, leave=False, position=2)
    for _ in range(5):
        bar.update(1)
    bar.close()
    text = buf.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    assert all(line.startswith(("work:", "nested:")) for line in lines)
    assert lines[-1].startswith("nested: 100%") and "5/5" in lines[-1]
    assert any(line.startswith("work: 100%") and "30/30" in line for line in lines)
    # far fewer lines than updates: one per interval plus the first and the last
    assert len([line for line in lines if line.startswith("work:")]) < 30


def test_terminal_keeps_the_redrawn_bar():
    buf = _Tty()
    for _ in progress(range(3), desc="t", file=buf, mininterval=0):
        pass
    assert "\r" in buf.getvalue()


def test_line_writer_drops_control_sequences():
    buf = io.StringIO()
    LineWriter(buf).write("\r a 1/2 \x1b[A\r\n b 2/2 \n")
    assert buf.getvalue() == "a 1/2\nb 2/2\n"
