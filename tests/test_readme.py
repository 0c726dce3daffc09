"""The README's Python examples run as written (the front door must stay true)."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_python_examples_run(tmp_path, monkeypatch):
    blocks = _python_blocks()
    assert len(blocks) >= 3
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)
    # The quick start's claims: the fitted model is a model of the data, the obstacle is
    # empty, the plan reached the goal, and the episode ended with a frame drawn.
    assert np.isneginf(namespace["model"].score_samples([[10.0, 9.0]])).all()
    assert (tmp_path / "snmm.json").exists()
    assert namespace["plan"].converged
    assert namespace["frame"].ndim == 3 and namespace["frame"].shape[2] == 3
