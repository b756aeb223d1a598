"""The README's Python example runs as written (its first ```python block)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.slow
def test_readme_python_example(tmp_path, monkeypatch, capsys):
    text = README.read_text(encoding="utf-8")
    block = re.search(r"```python\n(.*?)```", text, re.S)
    assert block, "README.md has no python example"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), namespace)
    assert namespace["report"].valid
    assert Path("block.vtu").exists() and Path("block.msh").exists()
    # The CRS travels through the Python API into the files (UTM 16N, from the box centre).
    from pyproj import CRS

    import terramesh as tm
    from terramesh.cli.main import main

    for name in ("block.vtu", "block.msh"):
        assert tm.read_mesh(name).crs == CRS.from_epsg(32616), name
    capsys.readouterr()
    assert main(["info", "block.vtu", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["crs"] == "EPSG:32616"


def test_readme_quick_start_has_two_commands():
    text = README.read_text(encoding="utf-8")
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    cmds = re.findall(r"^```(?:sh|bash)\n(.*?)```", quick, re.S | re.M)
    lines = [ln for c in cmds for ln in c.strip().splitlines() if ln.strip() and not ln.startswith("#")]
    assert lines == ["make demo", "make test"]
