"""The README's Python examples run as written."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_example_runs(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if "frame.png" in code:  # the examples read a user's frame: give them a synthetic one
        from kalicalib.files import write_image
        from kalicalib.synthetic import SyntheticFrames

        write_image(tmp_path / "frame.png", SyntheticFrames(1, seed=5)[0].image)
    exec(compile(code, str(README), "exec"), {})
