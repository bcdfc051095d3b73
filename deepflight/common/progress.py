"""The one progress bar (tqdm on stderr) behind `eval`, `train` and the video writer.

On a terminal it redraws ten times a second. When stderr is a file or a pipe (a run under
nohup, a CI log) it writes one line every ``LOG_INTERVAL_S`` seconds instead of a carriage-
return redraw every 0.1 s, which turned a two-hour training log into megabytes of bar.
"""
import sys

LOG_INTERVAL_S = 30.0  # seconds between a bar's lines when stderr is not a terminal


def progress(total: int, desc: str, unit: str, initial: int = 0, **kwargs):
    from tqdm import tqdm

    interactive = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    return tqdm(total=total, initial=initial, desc=desc, unit=unit, dynamic_ncols=interactive,
                mininterval=0.1 if interactive else LOG_INTERVAL_S, **kwargs)
