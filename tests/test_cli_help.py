"""``--help`` of every sub-command documents every option and shows its default."""

import argparse

import pytest

from ptp_drake.cli.main import build_parser


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


SUBCOMMANDS = _subcommands()


def test_the_five_commands_are_there():
    assert {"simulate", "stability", "table2", "maps", "reproduce"} <= set(SUBCOMMANDS)


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_help_shows_every_default(name):
    p = SUBCOMMANDS[name]
    text = " ".join(p.format_help().split())  # argparse wraps lines
    for a in p._actions:
        if not a.option_strings or isinstance(a, argparse._HelpAction):
            continue
        assert a.help, f"{name} {a.option_strings[0]}: no help text"
        if a.default is None or a.default is False or a.default is argparse.SUPPRESS:
            continue
        if isinstance(a.default, (list, tuple)):
            shown = " ".join(f"{float(v):g}" if isinstance(v, float) else str(v) for v in a.default)
        else:
            shown = str(a.default)
        assert f"(default: {shown})" in text, (name, a.option_strings[0])


def test_maps_angles_are_described_as_swept():
    text = " ".join(SUBCOMMANDS["maps"].format_help().split())
    assert "[-89, 89] deg" in text and "(-90, 90)" not in text
