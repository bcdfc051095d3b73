"""The progress bar: redrawn on a terminal, a line every LOG_INTERVAL_S seconds in a log."""
import io
import subprocess
import sys
import time

from deepflight.common import progress as progress_module


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_bar_into_a_log_writes_its_start_and_end_but_not_every_redraw(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    bar = progress_module.progress(200, "episodes", "ep")
    for _ in range(200):
        bar.update(1)
        time.sleep(0.001)  # 0.2 s in all: two redraws on a terminal
    bar.close()
    lines = [x for x in log.getvalue().replace("\r", "\n").splitlines() if x.strip()]
    assert bar.mininterval == progress_module.LOG_INTERVAL_S
    assert len(lines) == 2 and "0/200" in lines[0] and "200/200" in lines[-1], lines


def test_a_bar_on_a_terminal_redraws_ten_times_a_second(monkeypatch):
    monkeypatch.setattr(sys, "stderr", _Terminal())
    bar = progress_module.progress(10, "train[fast]", "step", initial=4)
    assert bar.mininterval == 0.1 and bar.n == 4
    bar.close()


def test_an_evaluation_logged_to_a_file_holds_its_bars_first_and_last_state(tmp_path):
    """What `deepflight eval` writes to a redirected stderr: the bar's first and last state."""
    err = tmp_path / "err.log"
    with open(err, "w") as f:
        res = subprocess.run([sys.executable, "-m", "deepflight.cli", "eval", "--policy", "straight",
                              "--episodes", "3", "--seed", "1000000"], stdout=subprocess.PIPE, stderr=f, text=True)
    assert res.returncode == 0
    bars = [x for x in err.read_text().replace("\r", "\n").splitlines() if "ep/s" in x or "/3 [" in x]
    assert 1 <= len(bars) <= 3 and "3/3" in bars[-1], bars
