"""Command-line options shared by the commands: --set overrides and loading a scenario with
them (warnings on stderr)."""

from __future__ import annotations

import sys

from cosim.errors import ScenarioError

__all__ = ["parse_sets", "load_scenario", "add_set"]


def parse_sets(items):
    """['arm1.kappa=0.9', 'arm1.xi=[20,0,0,0,0,0]'] -> {'arm1.kappa': 0.9, ...}."""
    from cosim.scenario import parse_value
    out = {}
    for it in items or ():
        key, eq, text = it.partition("=")
        if not eq or not key.strip():
            raise ScenarioError("--set", it, "INSTANCE.VARIABLE=VALUE")
        out[key.strip()] = parse_value(text.strip())
    return out


def load_scenario(path, sets=()):
    """Scenario.load(path).with_values(--set items); raises ScenarioError."""
    from cosim.scenario import Scenario
    sc = Scenario.load(path)
    values = parse_sets(sets)
    sc = sc.with_values(values) if values else sc
    for w in sc.warnings:
        print(f"rifi: warning: {sc.path}: {w}", file=sys.stderr)
    return sc


def add_set(p):
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VARIABLE=VALUE",
                   help="override a parameter or input start value (TOML value), repeatable; "
                        "also step_size=, stop_time=, algorithm=, log.compression=(lz4|zstd|none)")
