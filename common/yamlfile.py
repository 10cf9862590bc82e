"""Typed YAML input files (robot descriptions, controller parameters): read, parse, decode.

One door for a YAML file a user hands us: a size limit, PyYAML's safe loader taught one
thing of YAML 1.2 (``5e-2``, ``1e3``, ``1.0e3``: exponents without a dot or a sign are
floats, where YAML 1.1 reads them as strings), and msgspec's typed conversion. Every failure
is one ``WallsimError`` line naming the file; a nesting bomb is refused, not a traceback.
"""

from __future__ import annotations

import datetime
import re
from pathlib import Path

import msgspec
import yaml

from common.errors import WallsimError
from common.wire import clip

MAX_FILE_BYTES = 1024 * 1024  # a description or parameter file is a few hundred bytes

_Base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Loader(_Base):  # type: ignore[misc, valid-type]
    """SafeLoader, plus YAML 1.2's floats that YAML 1.1 leaves as strings."""


_Loader.yaml_implicit_resolvers = {k: list(v) for k, v in
                                   _Base.yaml_implicit_resolvers.items()}
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def read_file(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise WallsimError(path, f"{size} bytes: more than {max_bytes} for this kind of file")
        return path.read_bytes()
    except FileNotFoundError:
        raise WallsimError(path, "no such file") from None
    except IsADirectoryError:
        raise WallsimError(path, "is a directory, not a file") from None
    except OSError as exc:
        raise WallsimError(path, exc.strerror or str(exc)) from None
    except ValueError as exc:  # e.g. an embedded NUL in the name
        raise WallsimError(repr(str(path))[:100], str(exc)) from None


def decode_yaml(data: bytes, kind: type, source: str | Path):
    """YAML text decoded as ``kind`` (a msgspec Struct): raises WallsimError(source, ...)."""
    try:
        document = yaml.load(data, Loader=_Loader)
    except RecursionError:
        raise WallsimError(source, "invalid YAML: nested too deeply") from None
    except (yaml.YAMLError, ValueError, LookupError, AttributeError) as exc:
        raise WallsimError(source, clip(f"invalid YAML: {exc}")) from None
    try:
        return msgspec.convert(document, kind, str_keys=True,
                               builtin_types=(datetime.datetime, datetime.date))
    except RecursionError:
        raise WallsimError(source, "nested too deeply") from None
    except msgspec.ValidationError as exc:
        raise WallsimError(source, clip(str(exc))) from None


def load_yaml_file(path: str | Path, kind: type):
    """``read_file`` and ``decode_yaml``."""
    return decode_yaml(read_file(path), kind, path)
