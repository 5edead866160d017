"""Locating and reading the package's YAML files (source checkout, pip or colcon install)."""

import os
from dataclasses import fields
from pathlib import Path

import yaml

from quad_fntsmc.errors import ConfigError

ENV_CONFIG_DIR = 'QUAD_FNTSMC_CONFIG_DIR'
_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
"""libyaml's safe loader when PyYAML has it (same values, ten times faster: a controller reads
its gain file several times while it is built), else the pure-Python one."""


def config_dirs():
    """Candidate config folders, most specific first.

    ``$QUAD_FNTSMC_CONFIG_DIR``, the source tree's ``config/``, then ``<prefix>/share/quad_fntsmc/
    config`` of the install this module lives in (pip into a venv, or a colcon install space).
    """
    here = Path(__file__).resolve()
    dirs = []
    if os.environ.get(ENV_CONFIG_DIR):
        dirs.append(Path(os.environ[ENV_CONFIG_DIR]))
    dirs.append(here.parents[2] / 'config')
    if len(here.parents) > 5:
        dirs.append(here.parents[5] / 'share' / 'quad_fntsmc' / 'config')
    return dirs


def find_config_file(name):
    """Path of the config file ``name`` (e.g. ``gains_fntsmc.yaml``); ConfigError if absent."""
    for d in config_dirs():
        p = d / name
        if p.is_file():
            return p
    msg = f'config file {name!r} not found in: {", ".join(str(d) for d in config_dirs())}'
    raise ConfigError(msg)


def load_yaml(path):
    """Parse a YAML file into a mapping; ConfigError naming the file (and line) if it is bad."""
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        msg = f'{path}: cannot read ({exc.strerror})'
        raise ConfigError(msg) from None
    try:
        data = yaml.load(text, Loader=_LOADER)     # a safe loader (no Python objects)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' line {mark.line + 1}' if mark is not None else ''
        msg = f'{path}:{where} invalid YAML: {getattr(exc, "problem", exc)}'
        raise ConfigError(msg) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        msg = f'{path}: expected a mapping at the top level, got {type(data).__name__}'
        raise ConfigError(msg)
    return data


def dataclass_from_mapping(cls, values):
    """``cls(**values)`` for a validated frozen dataclass; unknown keys raise ConfigError."""
    values = dict(values or {})
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        msg = f'{cls.__name__}: unknown field(s) {unknown}; known: {sorted(known)}'
        raise ConfigError(msg)
    return cls(**values)
