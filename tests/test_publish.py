"""Publishing renames: a failed final rename puts the previous output back, and every publishing
rename is followed by an fsync of the parent folder (so a reported publication survives a power cut)."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from corpus_tools.core import tables
from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import atomic_write_text, staged_dir


def publish(out: Path, text: str) -> None:
    with staged_dir(out, "test-stage") as tmp:
        (tmp / "a.txt").write_text(text, encoding="utf-8")


def test_a_failed_final_rename_puts_the_previous_output_back(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "out"
    publish(out, "first")
    real = os.replace

    def failing(src: str | Path, dst: str | Path) -> None:
        if Path(dst) == out and ".stage-" in Path(src).name:
            raise OSError(errno.EIO, "injected", str(src))
        real(src, dst)

    monkeypatch.setattr(tables.os, "replace", failing)
    with pytest.raises(InputError, match="out"):
        publish(out, "second")
    assert (out / "a.txt").read_text(encoding="utf-8") == "first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary or hidden old copy left


def test_publishing_renames_fsync_the_parent_folder(tmp_path: Path, monkeypatch) -> None:
    synced: list[Path] = []
    real = tables.fsync_dir
    monkeypatch.setattr(tables, "fsync_dir", lambda p: (synced.append(Path(p)), real(p))[1])
    atomic_write_text("x", tmp_path / "f.txt")
    assert synced[-1] == tmp_path
    publish(tmp_path / "out", "first")
    assert synced[-1] == tmp_path
    publish(tmp_path / "out", "second")  # replacing a published folder
    assert synced[-1] == tmp_path
