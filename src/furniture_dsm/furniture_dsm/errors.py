"""The one error type for bad input: a file, a field and a problem, printed as one line."""

from __future__ import annotations

from typing import Any

__all__ = ["ConfigError", "MAX_YAML_BYTES", "parse_yaml", "read_yaml", "bounded", "MAX_LOGGED_CHARS"]

#: A logged text (a warning about bad input, which may quote the input) is cut to this many characters.
MAX_LOGGED_CHARS = 200


class ConfigError(ValueError):
    """Bad configuration or scenario input.

    ``str(err)`` is the one-line message the command-line tools print after ``error: ``,
    for example ``ward.yaml: agents[3].length: must be > 0``.

    Parameters
    ----------
    source : str
        The file (or ``parameter`` for node parameters) the value came from.
    field : str
        Dotted path of the offending field, e.g. ``agents[3].length``.
    problem : str
        What is wrong, e.g. ``must be > 0``.
    """

    def __init__(self, source: str, field: str, problem: str):
        self.source = str(source)
        self.field = str(field)
        self.problem = str(problem)
        parts = [p for p in (self.source, self.field, self.problem) if p]
        super().__init__(": ".join(parts))


#: Largest YAML file read (bytes): a scenario of 1,000 beds is about 0.2 MB.
MAX_YAML_BYTES = 64 * 1024 * 1024


def _strict_loader():
    """PyYAML's SafeLoader refusing duplicate keys (a silently overwritten field is a wrong run)."""
    import yaml

    class StrictLoader(yaml.SafeLoader):
        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                    seen.add(key)
                except TypeError:  # an unhashable key: SafeLoader reports it below
                    continue
                if duplicate:
                    raise yaml.constructor.ConstructorError(None, None, f"duplicate key {str(key)[:60]!r}",
                                                            key_node.start_mark)
            return super().construct_mapping(node, deep)

    return StrictLoader


def parse_yaml(text: str, name: str) -> Any:
    """Parsed YAML ``text`` (safe types only, duplicate keys refused); :class:`ConfigError` naming
    ``name``, the line and the problem otherwise."""
    import yaml

    try:
        return yaml.load(text, Loader=_strict_loader())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = str(getattr(exc, "problem", "") or "").strip()
        raise ConfigError(name, f"line {mark.line + 1}" if mark is not None else "",
                          "invalid YAML" + (f" ({problem[:120]})" if problem else "")) from None
    except RecursionError:
        raise ConfigError(name, "", "invalid YAML (nested too deeply)") from None


def read_yaml(path, name: str) -> Any:
    """Parsed YAML of ``path`` (UTF-8, at most :data:`MAX_YAML_BYTES`); an unreadable, oversized or
    non-UTF-8 file or invalid YAML raises :class:`ConfigError` naming ``name``."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_YAML_BYTES + 1)
    except OSError as exc:
        raise ConfigError(name, "", f"cannot read file ({exc.strerror or exc})") from None
    if len(data) > MAX_YAML_BYTES:
        raise ConfigError(name, "", f"file larger than {MAX_YAML_BYTES // (1024 * 1024)} MiB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(name, "", f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})") from None
    return parse_yaml(text, name)


def bounded(text: str, limit: int = MAX_LOGGED_CHARS) -> str:
    """``text`` cut to at most ``limit`` characters (saying how long it was): a warning that quotes
    bad input never becomes a huge log line."""
    text = str(text)
    if len(text) <= limit:
        return text
    tail = f"... ({len(text)} characters)"
    return text[:max(0, limit - len(tail))] + tail
