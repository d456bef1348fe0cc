"""Native stderr chatter filtered at the file-descriptor level."""

from __future__ import annotations

import os

import pytest

from retarget_framework import native_output
from retarget_framework.native_output import filtered_stderr


def _noise(line: str) -> bool:
    return line.startswith("W0000")


def test_dropped_lines_vanish_and_everything_else_passes_in_order(capfd) -> None:
    with filtered_stderr(_noise):
        os.write(2, b"W0000 00:00:1 feedback manager\nkeep me\n\rbar 1%\rbar 2%")
        os.write(2, b"\nW0000 00:00:2 more\nE0000 a real error\nend")
    err = capfd.readouterr().err
    assert "W0000" not in err
    assert err == "keep me\n\rbar 1%\rbar 2%\nE0000 a real error\nend"
    os.write(2, b"W0000 after the block\n")  # fd 2 is restored
    assert capfd.readouterr().err == "W0000 after the block\n"


def test_verbose_shows_everything(capfd) -> None:
    native_output.set_quiet(False)
    try:
        with filtered_stderr(_noise):
            os.write(2, b"W0000 shown\n")
    finally:
        native_output.set_quiet(True)
    assert capfd.readouterr().err == "W0000 shown\n"


def test_the_descriptor_is_restored_when_the_block_raises(capfd) -> None:
    with pytest.raises(RuntimeError), filtered_stderr(_noise):
        os.write(2, b"W0000 dropped\nkept\n")
        raise RuntimeError("boom")
    os.write(2, b"restored\n")
    assert capfd.readouterr().err == "kept\nrestored\n"
