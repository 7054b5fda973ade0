"""``grimgep --version`` / ``-V``: the installed distribution's version, exit status 0."""

from __future__ import annotations

from importlib import metadata

import pytest

from grimgep import cli


@pytest.mark.parametrize("flag", ["--version", "-V"])
def test_version_flag_prints_the_installed_version(flag, capsys):
    assert cli.main([flag]) is None  # returns: the entry point's exit status is 0
    out = capsys.readouterr()
    assert out.out == f"grimgep {metadata.version('grimgep')}\n"
    assert out.err == ""


def test_top_level_help_names_version(capsys):
    cli.main(["--help"])
    assert "grimgep --version" in capsys.readouterr().out


def test_an_unknown_flag_still_fails(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--versio"])
    assert e.value.code == 2
    assert "unknown command '--versio'" in capsys.readouterr().err
