"""The linter is part of the test suite, with ament_flake8's settings from setup.cfg."""

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parent.parent
CHECKED = ['beck_monitor', 'test', 'bench', 'launch', 'setup.py']


def test_flake8_finds_no_style_errors():
    targets = [name for name in CHECKED if (ROOT / name).exists()]
    result = subprocess.run(
        [sys.executable, '-m', 'flake8', *targets],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, f'flake8 found problems:\n{result.stdout}'
