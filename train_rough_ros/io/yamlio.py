"""YAML loading with YAML 1.2 numbers (``4.1e5`` is a float, not the string PyYAML makes)."""
from pathlib import Path
import re

import yaml

from ..errors import UserError


class _Loader(yaml.SafeLoader):
    """SafeLoader that also resolves ``1e9``-style scalars as floats (YAML 1.2 core schema)."""


# PyYAML (YAML 1.1) wants a dot and a signed exponent; YAML 1.2 also accepts 1e9 and 4.1e5.
_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^(?:[-+]?(?:\.[0-9]+|[0-9]+\.[0-9]*|[0-9]+)[eE][-+]?[0-9]+)$'''),
    list('-+0123456789.'))


def load_yaml(path) -> dict:
    """Load a YAML mapping from ``path``; a missing or malformed file is a UserError."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f'{path}: file not found')
    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.load(stream, Loader=_Loader)  # noqa: S506 - SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' (line {mark.line + 1})' if mark is not None else ''
        raise UserError(f'{path}: not valid YAML{where}') from None
    if not isinstance(data, dict):
        raise UserError(f'{path}: expected a mapping at the top level')
    return data


def dump_yaml(data: dict, path) -> None:
    """Write ``data`` as block-style YAML."""
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump(data, stream, sort_keys=False)
