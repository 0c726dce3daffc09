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


def _shell_commands() -> list[list[str]]:
    """The ``snmm-swarm`` command lines of the README's sh blocks, split into words."""
    import shlex

    commands = []
    for block in re.findall(r"```sh\n(.*?)```", README.read_text(), flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] == "snmm-swarm":
                commands.append(words[1:])
    return commands


def test_readme_commands_parse(tmp_path, monkeypatch):
    """Every ``snmm-swarm ...`` line in the README names a subcommand and options that exist."""
    from snmm_swarm.cli import SUBCOMMANDS, build_parser

    monkeypatch.chdir(tmp_path)
    commands = _shell_commands()
    assert {argv[0] for argv in commands} >= {"experiment-a", "plan", "table-i", "evaluate"}
    parser = build_parser()
    for argv in commands:
        if "--policy" in argv:  # a policy file the README's train line writes first
            policy = Path(argv[argv.index("--policy") + 1])
            if policy.suffix == ".zip":
                policy.parent.mkdir(parents=True, exist_ok=True)
                policy.touch()
            elif len(policy.parts) > 1:  # an RLlib checkpoint directory
                policy.mkdir(parents=True, exist_ok=True)
        args = parser.parse_args(argv)  # a bad line exits here with status 2
        assert args.command in SUBCOMMANDS
    listed = re.findall(r"^\| `snmm-swarm ([a-z-]+)` \|", README.read_text(), flags=re.M)
    assert listed == list(SUBCOMMANDS)
