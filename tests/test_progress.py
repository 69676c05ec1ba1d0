"""Progress bars: plain log lines (no carriage-return frames) where stderr is not a terminal."""

from __future__ import annotations

import logging

from corpus_tools.core import progress


def test_a_log_file_gets_plain_lines_a_start_and_an_end(caplog, monkeypatch) -> None:
    monkeypatch.setattr(progress, "LOG_EVERY_S", 3600.0)  # no periodic line inside this short loop
    with caplog.at_level(logging.INFO, logger="corpus_tools.progress"):
        assert sum(progress.progress_bar(range(1000), desc="work", unit="item")) == sum(range(1000))
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines  # the start and the end, not one frame per item
    assert lines[0].startswith("work:") and "0/1000" in lines[0]
    assert "1000/1000" in lines[-1]
    assert not any("\r" in line or "\x1b" in line for line in lines)


def test_disabled_bars_log_nothing(caplog) -> None:
    with caplog.at_level(logging.INFO, logger="corpus_tools.progress"):
        assert list(progress.progress_bar(range(3), enabled=False, desc="x")) == [0, 1, 2]
    assert not caplog.records
