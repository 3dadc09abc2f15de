"""Reading the project's YAML files (config, calibration, hand-eye datasets) with one loader and
one-line errors naming the file.

The loader is PyYAML's safe loader with two changes users expect:
- a key given twice in one mapping is an error (YAML keeps the last one silently, so an edited limit
  could be overridden further down the file);
- numbers are read as people write them: ``1e9``, ``1.5e-3`` and ``+2`` are numbers (YAML 1.1 reads
  ``1e9`` as text because it has no dot).
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from deftrack.core.errors import DeftrackError


class YamlKeyError(DeftrackError):
    """A key is given twice in one YAML mapping."""


class ProjectLoader(yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader):  # type: ignore[misc]
    """The safe loader with duplicate keys refused and YAML 1.2 floats. Its parser is libyaml's where PyYAML
    has it (the same constructor and resolvers, so the same values; a hand-eye set's samples.yaml parses in
    6 ms instead of 65)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: set = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise YamlKeyError(f"line {key_node.start_mark.line + 1}: key {key!r} is given twice")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


# YAML 1.2 core-schema floats (exponent without a dot, optional sign); resolvers are matched per first
# character, so the pattern is registered for every character a number can start with.
_FLOAT_1_2 = re.compile(
    r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
)
ProjectLoader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
ProjectLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_2, list("-+.0123456789"))
# The int resolver is registered first for digits, so plain integers stay integers.
for _first in "-+.0123456789":
    ProjectLoader.yaml_implicit_resolvers[_first].sort(key=lambda r: r[0] != "tag:yaml.org,2002:int")


def load_yaml_text(text: str) -> object:
    """Parse YAML ``text`` with :class:`ProjectLoader` (raises ``yaml.YAMLError`` or :class:`YamlKeyError`)."""
    return yaml.load(text, Loader=ProjectLoader)  # noqa: S506 - a SafeLoader subclass


def read_yaml(path: str | Path, what: str, error: type[DeftrackError] = DeftrackError) -> object:
    """The parsed content of ``path``; ``what`` names it in the error ("board file", "config file").

    Every problem (missing, unreadable, binary, not YAML, a key twice) is one ``error`` naming the file.
    """
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: {what} not found")
    try:
        return load_yaml_text(p.read_text())
    except YamlKeyError as exc:
        raise error(f"{p}: {exc}") from None
    except UnicodeDecodeError:
        raise error(f"{p}: not a text file (expected a YAML {what})") from None
    except OSError as exc:
        raise error(f"{p}: cannot read the {what} ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        raise error(f"{p}: not valid YAML{where}") from None
