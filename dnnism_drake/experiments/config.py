"""Config dataclasses to and from YAML (``pydrake.common.yaml``), with dotted overrides.

Conventions for every experiment config:

* a ``@dataclasses.dataclass`` whose fields all have defaults (``yaml_load_typed`` starts
  from the default object);
* a ``duration: float`` field in seconds (``--duration`` sets it);
* an optional ``validate(self)`` method that raises :class:`ConfigError` naming the
  field, the value and what is allowed. :func:`validate_config` calls it on the config
  and on every nested dataclass.
* every parameter the dissertation omits is a named field whose docstring line gives
  the reason for its default.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

from dnnism_drake.errors import ConfigError


def _yaml():
    from pydrake.common import yaml  # lazy: keep `import dnnism_drake` light

    return yaml


def _clean_drake_message(err: Exception) -> str:
    text = str(err).strip().splitlines()[0] if str(err).strip() else repr(err)
    return re.sub(r"\s+", " ", text)


# pydrake.common.yaml raises these on a value of the wrong type (ValueError: "could not
# convert string to float", TypeError: "'float' object is not iterable", AssertionError: a
# scalar given for a nested dataclass), besides RuntimeError.
_YAML_ERRORS = (RuntimeError, ValueError, TypeError, AssertionError)


def _check_schema(schema) -> None:
    """pydrake.common.yaml reads ``field.type`` literally: string annotations (from
    ``from __future__ import annotations``) make it misread every field."""
    for f in dataclasses.fields(schema):
        if isinstance(f.type, str):
            raise TypeError(f"{schema.__name__}.{f.name}: the annotation is the string {f.type!r}; config "
                            "dataclasses must not use `from __future__ import annotations` "
                            "(pydrake.common.yaml needs real types)")
        if isinstance(f.type, type) and dataclasses.is_dataclass(f.type):
            _check_schema(f.type)


def _field_type(config, dotted: str) -> str:
    obj, ftype = config, None
    for part in dotted.split("."):
        ftype = {f.name: f.type for f in dataclasses.fields(obj)}[part]
        obj = getattr(obj, part)
    return getattr(ftype, "__name__", None) if isinstance(ftype, type) else str(ftype)


def _yaml_syntax_message(err) -> str:
    """One line for a PyYAML syntax error: the problem and where (line/column, or byte position)."""
    mark, problem = getattr(err, "problem_mark", None), getattr(err, "problem", None)
    if problem and mark is not None:
        return f"{problem} (line {mark.line + 1}, column {mark.column + 1})"
    first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    pos = getattr(err, "position", None)
    return f"{first} (position {pos})" if pos is not None else first


def _culprit(schema, raw, kwargs):
    """The first top-level field of ``raw`` (a parsed YAML mapping) whose value alone does not
    load, as ``(key, value, error)``; None when no single field is to blame."""
    import yaml as pyyaml

    if not isinstance(raw, dict):
        return None
    names = {f.name for f in dataclasses.fields(schema)}
    for key, value in raw.items():
        if key not in names:
            continue
        try:
            _yaml().yaml_load_typed(data=pyyaml.safe_dump({key: value}), **kwargs)
        except _YAML_ERRORS as err:
            return key, value, err
    return None


def load_config(schema, *, filename: str | Path | None = None, data: str | None = None,
                child_name: str | None = None, defaults=None):
    """Loads a config of type ``schema`` from a YAML file or string (typed, strict)."""
    yaml = _yaml()
    _check_schema(schema)
    if filename is not None and Path(filename).is_dir():
        raise ConfigError(f"config file {str(filename)!r} is a folder; give --config a YAML file")
    if filename is not None and not Path(filename).is_file():
        raise ConfigError(f"config file {str(filename)!r} does not exist")
    import yaml as pyyaml  # pydrake.common.yaml parses with PyYAML and lets its syntax errors through

    source = f"config file {str(filename)!r}" if filename is not None else "the config text"
    kwargs = dict(schema=schema, child_name=child_name)
    if defaults is not None:
        kwargs["defaults"] = defaults
    try:
        if filename is not None:
            cfg = yaml.yaml_load_typed(filename=str(filename), **kwargs)
        else:
            cfg = yaml.yaml_load_typed(data=data or "{}", **kwargs)
    except pyyaml.YAMLError as err:
        raise ConfigError(f"{source} is not valid YAML: {_yaml_syntax_message(err)}") from None
    except _YAML_ERRORS as err:
        text = Path(filename).read_text() if filename is not None else (data or "{}")
        found = _culprit(schema, pyyaml.safe_load(text), kwargs)
        if found is not None:
            key, value, cause = found
            raise ConfigError(f"{schema.__name__}.{key}={value!r} in {source}: expected "
                              f"{_field_type(schema(), key)} ({_clean_drake_message(cause)})") from None
        raise ConfigError(f"{schema.__name__}: {_clean_drake_message(err)}") from None
    validate_config(cfg)
    return cfg


def dump_config(config) -> str:
    """Returns the fully resolved config as YAML text."""
    return _yaml().yaml_dump_typed(config)


def _field_names(obj) -> list[str]:
    return [f.name for f in dataclasses.fields(obj)]


def _resolve(config, dotted: str):
    """Checks that the dotted path names a field; returns the current value."""
    obj = config
    parts = dotted.split(".")
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(obj):
            prefix = ".".join(parts[:i])
            raise ConfigError(f"unknown field {dotted!r}: {prefix!r} has no sub-fields")
        names = _field_names(obj)
        if part not in names:
            where = ".".join(parts[:i]) or type(config).__name__
            raise ConfigError(f"unknown field {dotted!r}: {where} has fields {names}")
        obj = getattr(obj, part)
    return obj


def apply_overrides(config, overrides: list[str]):
    """Returns a copy of ``config`` with ``dotted.key=value`` overrides applied.

    Values are YAML scalars or flow collections (``rho=0.5``, ``x0=[0, 0]``,
    ``net={width: 8}``). Unknown fields and wrong types raise ConfigError.
    """
    _check_schema(type(config))
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like dotted.key=value")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"override {item!r} has an empty key")
        target = _resolve(config, key)
        if dataclasses.is_dataclass(target) and not value.strip().startswith(("{", "!", "null", "~")):
            names = _field_names(target)
            more = ", ..." if len(names) > 2 else ""
            raise ConfigError(f"bad value in --set {item}: {key} is a section ({type(target).__name__}); set one of "
                              f"its fields ({', '.join(f'{key}.{n}=...' for n in names[:2])}{more}) or give a "
                              f"mapping {{{', '.join(f'{n}: ...' for n in names[:2])}{more}}}")
        parts = key.split(".")
        text = ""
        for depth, part in enumerate(parts[:-1]):
            text += "  " * depth + f"{part}:\n"
        text += "  " * (len(parts) - 1) + f"{parts[-1]}: {value}\n"
        try:
            config = _yaml().yaml_load_typed(schema=type(config), data=text, defaults=config)
        except _YAML_ERRORS as err:
            raise ConfigError(f"bad value in --set {item}: expected {_field_type(config, key)} "
                              f"({_clean_drake_message(err)})") from None
    validate_config(config)
    return config


def validate_config(config) -> None:
    """Calls ``validate()`` on the config and on each nested dataclass (depth first), then
    rejects any nan left (a config's own ``validate()`` runs first, so that a field that is
    "not set" (nan) by design gets its specific message)."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            validate_config(value)
    own = getattr(config, "validate", None)
    if callable(own):
        own()
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, float) and math.isnan(value):
            raise ConfigError(f"{type(config).__name__}.{f.name}=nan is not allowed")
    if hasattr(config, "duration"):
        d = config.duration
        if not (isinstance(d, (int, float)) and math.isfinite(d) and d > 0):
            raise ConfigError(f"{type(config).__name__}.duration={d!r} must be > 0 seconds")
    validate = getattr(config, "validate", None)
    if callable(validate):
        validate()
