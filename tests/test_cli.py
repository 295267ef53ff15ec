from __future__ import annotations

from radcal.cli import main
from radcal.commands import COMMAND_MODULES


def test_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in COMMAND_MODULES:
        assert name.replace("_", "-") in out


def test_unknown_command_is_a_usage_error_with_exit_2(capsys):
    assert main(["no-such-command"]) == 2
    assert "No such command 'no-such-command'" in capsys.readouterr().err
