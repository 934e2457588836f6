"""Every Python block of the README and of docs/ runs as written.

The blocks run in a fresh folder that holds what the text before them makes: the shipped
scenarios (a link), `runs/single_arm_step.mcap` and `run.mcap` (`rifi run`), and
`dual_arm_step.ssp` with its events file (`rifi export-ssp`, as the README and docs/fmus.md
say). A block that fails names its file and line."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _blocks():
    out = []
    for page in PAGES:
        text = page.read_text()
        for m in BLOCK.finditer(text):
            line = text[:m.start()].count("\n") + 1
            out.append(pytest.param(page, line, m.group(1), id=f"{page.name}:{line}"))
    return out


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("docs")
    (d / "scenarios").symlink_to(ROOT / "scenarios")
    rifi = [sys.executable, "-m", "cosim.cli"]
    for cmd in (["run", "scenarios/single_arm_step.toml", "-o", "runs/single_arm_step.mcap", "--quiet"],
                ["export-ssp", "scenarios/dual_arm_step.toml", "-o", "dual_arm_step.ssp"]):
        p = subprocess.run(rifi + cmd, cwd=d, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
    (d / "run.mcap").write_bytes((d / "runs" / "single_arm_step.mcap").read_bytes())
    return d


def test_every_page_has_been_searched():
    """The pages with Python blocks are found (a renamed fence would hide them all)."""
    assert len(_blocks()) >= 5


@pytest.mark.parametrize("page,line,code", _blocks())
def test_python_block_runs(folder, page, line, code):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", code], cwd=folder, capture_output=True, text=True,
                       timeout=300, env=env)
    assert p.returncode == 0, f"{page.name}:{line}:\n{p.stderr[-2000:]}"
