"""The ``vgd`` entry point: ``--help`` and ``--version`` load no heavy library; each command's own
arguments are still there."""

from __future__ import annotations

import subprocess
import sys

import pytest

from vgd_ros.cli.main import COMMANDS, main

#: Libraries that take seconds to import; a fresh interpreter shows which ones an action loaded.
_HEAVY = ("rclpy", "numba", "cv2", "scipy")
_LOADED_AFTER = """
import sys
from vgd_ros.cli.main import main
try:
    main({argv!r})
except SystemExit:
    pass
print(sorted(name for name in {heavy!r} if name in sys.modules))
"""


def _heavy_modules_after(argv: list[str]) -> str:
    code = _LOADED_AFTER.format(argv=argv, heavy=_HEAVY)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize("argv", [["--help"], ["--version"], []])
def test_help_and_version_import_no_heavy_library(argv):
    assert _heavy_modules_after(argv) == "[]"


def test_a_command_imports_what_it_needs():
    # The check above can fail: `graph --help` loads rclpy through the graph command's module.
    assert "rclpy" in _heavy_modules_after(["graph", "--help"])


def test_top_level_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for name, (_, help_line) in COMMANDS.items():
        assert name in out
        assert help_line.split()[0] in out


@pytest.mark.parametrize("name", list(COMMANDS))
def test_each_command_has_its_own_arguments(name, capsys):
    with pytest.raises(SystemExit) as stop:
        main([name, "--help"])
    assert stop.value.code == 0
    assert f"usage: vgd {name} [-h]" in capsys.readouterr().out
