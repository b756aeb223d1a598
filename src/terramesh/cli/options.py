"""Options shared by the commands, and the ``terramesh mesh`` flags derived from
:class:`~terramesh.config.MeshConfig` (each flag is declared once, as field metadata there)."""

from __future__ import annotations

import argparse
import dataclasses

from terramesh.config import MeshConfig
from terramesh.errors import InputError


class UsageError(Exception):
    """A command line argparse refused (reported with exit code 2, never by argparse's exit)."""


class Parser(argparse.ArgumentParser):
    def error(self, message):  # never exit from inside argparse: main() decides
        raise UsageError(f"expected valid arguments for '{self.prog}', found: {message} (see {self.prog} --help)")


def _flag_fields():
    return [f for f in dataclasses.fields(MeshConfig) if "cli" in f.metadata]


def add_config_flags(p: argparse.ArgumentParser) -> None:
    """One argument per :class:`MeshConfig` field with ``cli`` metadata, default None (so a
    TOML value is overridden only by a flag actually given)."""
    for f in _flag_fields():
        cli = dict(f.metadata["cli"])
        cli.pop("parse", None)
        flag = cli.pop("flag", "--" + f.name.replace("_", "-"))
        if flag == f.name:  # positional
            p.add_argument(f.name, default=None, **cli)
        else:
            p.add_argument(*flag.split("/"), dest=f.name, default=None, **cli)


def _named_numbers(items: list[str] | None, flag: str, unit: str) -> dict | None:
    """``["NAME=V", ...]`` -> ``{NAME: V}``; a malformed item is an InputError."""
    if not items:
        return None
    out = {}
    for item in items:
        name, sep, v = item.rpartition("=")
        try:
            out[name] = float(v)
        except ValueError:
            name = ""
        if not sep or not name:
            raise InputError(f"expected {flag} NAME={unit}, found {item!r}")
    return out


def parse_dips(items: list[str] | None) -> dict | None:
    """``["NAME=DEG", ...]`` -> ``{NAME: DEG}``; a malformed item is an InputError."""
    return _named_numbers(items, "--dip", "DEGREES")


def parse_throws(items: list[str] | None) -> dict | None:
    """``["NAME=M", ...]`` -> ``{NAME: M}``; a malformed item is an InputError."""
    return _named_numbers(items, "--throw", "METRES")


def parse_layer_args(items: list[str] | None) -> tuple | None:
    """``["NAME=BASE", ...]`` -> the checked layer list (terramesh.input.horizons)."""
    from terramesh.input.horizons import parse_cli_layer, parse_layers

    return parse_layers([parse_cli_layer(t) for t in items]) if items else None


_PARSERS = {"dips": parse_dips, "throws": parse_throws, "layers": parse_layer_args}


def config_overrides(args: argparse.Namespace) -> dict:
    """The :class:`MeshConfig` values given on the command line (None = not given)."""
    out = {}
    for f in _flag_fields():
        v = getattr(args, f.name)
        parse = f.metadata["cli"].get("parse")
        out[f.name] = _PARSERS[parse](v) if parse else v
    return out


def add_common(p: argparse.ArgumentParser, *, json: bool = True) -> None:
    """``-q``, ``-v`` and (for commands that print a summary) ``--json``."""
    p.add_argument("-q", "--quiet", action="store_true", help="no progress, no summary")
    p.add_argument("-v", "--verbose", action="count", default=0, help="log stage details (-vv for debug)")
    if json:
        p.add_argument("--json", action="store_true", help="print the summary as JSON")


def add_overwrite(p: argparse.ArgumentParser, what: str = "outputs") -> None:
    p.add_argument("--overwrite", action="store_true", help=f"replace existing {what}")


def add_no_report(p: argparse.ArgumentParser) -> None:
    """The report's options: ``--no-report`` and ``--vertical-exaggeration``."""
    p.add_argument("--no-report", action="store_true", help="no figures / HTML report (default: OUT_report/)")
    add_exaggeration(p)


def check_exaggeration(args) -> None:
    """Refuse a bad ``--vertical-exaggeration`` before any work (the report comes last)."""
    import math

    ve = getattr(args, "vertical_exaggeration", None)
    if ve is not None and not (math.isfinite(ve) and ve > 0):
        raise InputError(f"expected a positive --vertical-exaggeration, found {ve}")


def add_exaggeration(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--vertical-exaggeration",
        type=float,
        metavar="X",
        help="vertical exaggeration of the report's 3D block and sections (default: chosen per figure, stated on it)",
    )
