"""The preview-side commands (`check`, `preview`, `weights`) run as controller.cli.main runs them, but with
ConfigError let through for the tests to read."""

from __future__ import annotations

import argparse

import pytest

from controller.cli.check import add_check_parser
from controller.cli.preview import add_preview_parser
from controller.cli.weights import add_weights_parser
from kinematics import ConfigError


def run(*argv) -> int:
    parser = argparse.ArgumentParser(prog="puppetrig")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (add_check_parser, add_preview_parser, add_weights_parser):
        add(sub)
    args = parser.parse_args([str(a) for a in argv])
    return args.func(args)


def one_line_error(*argv) -> str:
    """The one ConfigError line a bad command gives (a single problem, a single line)."""
    with pytest.raises(ConfigError) as err:
        run(*argv)
    assert len(err.value.problems) == 1 and "\n" not in err.value.problems[0]
    return err.value.problems[0]
