"""Path options: an empty path and a directory where a file belongs are refused by name.

``Path("")`` is the current directory, so an empty argument used to be taken for it
(``--results ''`` wrote into the working directory, ``--policy ''`` was "policy '.' is a
directory"). Every path option of every subcommand is found from the parsers themselves, so
an option added later is covered too.
"""

import argparse
import errno
import os
from pathlib import Path

import pytest

from snmm_swarm import arguments as types
from snmm_swarm.cli import build_parser, main
from snmm_swarm.train_arguments import _train_forest

#: The ``type=`` functions that take a path (or a name that may be one).
PATH_TYPES = {
    types.output_file,
    types.output_dir,
    types.figure_file,
    types.gif_file,
    types.path,
    types.input_file,
    types.forest_name,
    types.suite_policy,
    types.policy_name,
    _train_forest,
}


def _path_options():
    parser = build_parser()
    found = []
    for name, sub in parser.subcommands.items():
        positionals = [a for a in sub._actions if not a.option_strings and a.dest != "help"]
        for action in sub._actions:
            if action.type in PATH_TYPES:
                found.append((name, action, positionals))
    return found


def test_the_path_options_are_found():
    options = {
        (name, a.option_strings[0] if a.option_strings else a.metavar)
        for name, a, _ in _path_options()
    }
    for expected in [
        ("evaluate", "--policy"),
        ("evaluate", "--json"),
        ("evaluate", "--forest"),
        ("train", "--out"),
        ("train", "--resume"),
        ("train", "--forest"),
        ("train", "--tensorboard"),
        ("demo", "--results"),
        ("table-i", "--figures"),
        ("convert-policy", "IN"),
        ("convert-policy", "OUT"),
        ("benchmark", "--policy"),
        ("vlsr", "--gif"),
    ]:
        assert expected in options


def test_no_option_takes_a_bare_path():
    # type=Path would take "" for the current directory
    for name, sub in build_parser().subcommands.items():
        for action in sub._actions:
            assert action.type is not Path, (name, action.option_strings)


@pytest.mark.parametrize(
    "name, action, positionals",
    _path_options(),
    ids=[
        f"{n} {a.option_strings[0] if a.option_strings else a.metavar}"
        for n, a, _ in _path_options()
    ],
)
def test_an_empty_path_is_refused_naming_the_option(
    name, action, positionals, never_run, capsys, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    if action.option_strings:
        argv = [name, action.option_strings[0], ""]
        argv[1:1] = ["x.zip" for _ in positionals]  # the positionals (convert-policy's)
    else:
        argv = [name, *("" if p is action else "x.zip" for p in positionals)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    label = action.option_strings[0] if action.option_strings else action.metavar
    assert err.startswith(f"snmm-swarm {name}: error: argument {label}: empty path")
    assert err.count("\n") == 1 and never_run == []
    assert list(tmp_path.iterdir()) == []  # nothing written into the working directory


def test_a_directory_named_like_a_forest_file_is_a_directory(tmp_path, capsys, never_run):
    folder = tmp_path / "forest.json"
    folder.mkdir()
    for name in ("evaluate", "train", "plan", "ablation"):
        assert main([name, "--forest", str(folder)]) == 2
        err = capsys.readouterr().err
        assert f"argument --forest: {str(folder)!r} is a directory, not a forest .json" in err
        assert "does not exist" not in err
    missing = tmp_path / "missing.json"
    assert main(["evaluate", "--forest", str(missing)]) == 2
    assert f"forest file {str(missing)!r} does not exist" in capsys.readouterr().err


def test_a_directory_given_as_a_checkpoint_or_a_zip_is_a_directory(tmp_path, capsys, never_run):
    assert main(["train", "--resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"argument --resume: {str(tmp_path)!r} is a directory, not a file" in err
    out = tmp_path / "out.zip"
    pytest.importorskip("stable_baselines3")
    from snmm_swarm.convert_policy import convert_policy

    with pytest.raises(ValueError, match="is a directory, not a stable-baselines3 zip"):
        convert_policy(tmp_path, out, trust_pickle=True)


def test_the_library_checks_refuse_an_empty_string():
    from snmm_swarm.output import check_output_dir, check_output_file

    for check in (check_output_file, check_output_dir):
        with pytest.raises(ValueError, match=r"^empty path$"):
            check("")
    with pytest.raises(argparse.ArgumentTypeError, match="empty path"):
        types.path("")


# -- a full disk ------------------------------------------------------------------------


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EROFS])
def test_a_full_disk_names_the_file_and_leaves_it_unchanged(tmp_path, code):
    from snmm_swarm.output import write_atomic

    target = tmp_path / "results.json"
    target.write_text("previous")

    def full(tmp):
        tmp.write_text("half")
        raise OSError(code, os.strerror(code))

    with pytest.raises(OSError) as info:
        write_atomic(target, full)
    text = str(info.value)
    assert info.value.errno == code and "\n" not in text
    assert text == f"[Errno {code}] cannot write {str(target)!r}: {os.strerror(code)} " + (
        "(the file is unchanged)"
    )
    assert info.value.__cause__ is None and info.value.__suppress_context__
    assert target.read_text() == "previous" and sorted(tmp_path.iterdir()) == [target]


def test_a_full_disk_when_the_temporary_file_is_made_names_the_file(tmp_path, monkeypatch):
    import tempfile

    from snmm_swarm.output import write_atomic

    def full(**kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(tempfile, "mkstemp", full)
    with pytest.raises(OSError, match=r"cannot write .*out\.json.*No space left on device"):
        write_atomic(tmp_path / "out.json", lambda tmp: tmp.write_text("x"))


def test_the_command_reports_a_full_disk_in_one_line(tmp_path, monkeypatch, capsys):
    from matplotlib.figure import Figure

    def full(self, fname, **kwargs):
        Path(fname).write_bytes(b"half a png")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", full)
    figure = tmp_path / "plan.png"
    assert main(["plan", "--quiet", "--figure", str(figure)]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"snmm-swarm plan: error: [Errno {errno.ENOSPC}] cannot write {str(figure)!r}: No space "
        "left on device (the file is unchanged)\n"
    )
    assert list(tmp_path.iterdir()) == []  # the temporary file removed
