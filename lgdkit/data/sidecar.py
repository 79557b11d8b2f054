"""Prompts for datasets without language (Cornell, Jacquard): the ``prompts.json`` sidecar.

A file ``prompts.json`` in the dataset root names the object of each sample; the reader turns it into the
sample's prompt, ``target.category`` and ``source`` (the public dataset the image came from)::

    {
      "template": "grasp the {object}",          optional; the default is DEFAULT_TEMPLATE
      "source": "cornell",                        optional; the default is the reader's format name
      "objects": {
        "pcd0100": "banana",                      a sample id -> the object's name
        "pcd01*": {"object": "mug",               a glob over sample ids (fnmatch: * ? [..]) -> an entry
                   "template": "pick up the {object}", "source": "cornell-sample"}
      }
    }

An exact sample id wins over patterns; among patterns the first that matches, in file order. Every sample
must be named (a sample without an object would be scored against an empty prompt). Templates hold the one
field ``{object}`` (``{{`` and ``}}`` for literal braces). Any other shape is a ``DataFormatError`` naming
the file and the key.
"""

from __future__ import annotations

import fnmatch
import string
from dataclasses import dataclass
from pathlib import Path

from lgdkit import jsonio
from lgdkit.errors import DataFormatError

PROMPTS_FILE = "prompts.json"
DEFAULT_TEMPLATE = "grasp the {object}"
_TOP_KEYS = frozenset({"template", "source", "objects"})
_ENTRY_KEYS = frozenset({"object", "template", "source"})


@dataclass(frozen=True)
class PromptEntry:
    """What the sidecar says of one sample."""

    object: str
    """The object's name (``target.category``)."""
    prompt: str
    """The template filled with the name."""
    source: str
    """The public dataset the sample came from."""


def _check_template(path: Path, where: str, template) -> str:
    if not isinstance(template, str) or not template.strip():
        raise DataFormatError(f"{path}: {where} must be a non-empty string.")
    try:
        fields = [(name, spec, conv) for _, name, spec, conv in string.Formatter().parse(template)
                  if name is not None]
    except ValueError as e:
        raise DataFormatError(f"{path}: {where} {template!r} is not a valid template ({e}).") from None
    if [f[0] for f in fields] != ["object"] or fields[0][1] or fields[0][2]:
        raise DataFormatError(f"{path}: {where} {template!r} must hold the field {{object}} exactly once "
                              "(and no other field).")
    return template


def _check_name(path: Path, where: str, value) -> str:
    if not isinstance(value, str) or not value.strip():
        raise DataFormatError(f"{path}: {where} must be a non-empty string.")
    return value.strip()


class PromptSidecar:
    """A parsed ``prompts.json``; ``entry(sample_id)`` -> ``PromptEntry`` or None."""

    def __init__(self, path, default_source: str):
        self.path = path = Path(path)
        doc = jsonio.read_json(path, "prompts file")  # bounded: depth, size, a regular file
        if not isinstance(doc, dict):
            raise DataFormatError(f"{path} must hold a JSON object with an 'objects' mapping.")
        unknown = sorted(set(doc) - _TOP_KEYS)
        if unknown:
            raise DataFormatError(f"{path}: unknown key {unknown[0]!r} (allowed: {', '.join(sorted(_TOP_KEYS))}).")
        template = _check_template(path, "'template'", doc.get("template", DEFAULT_TEMPLATE))
        source = _check_name(path, "'source'", doc.get("source", default_source))
        objects = doc.get("objects")
        if not isinstance(objects, dict) or not objects:
            raise DataFormatError(f"{path}: 'objects' must be a non-empty mapping of sample id (or pattern) "
                                  "to object name.")
        self.exact: dict[str, PromptEntry] = {}
        self.patterns: list[tuple[str, PromptEntry]] = []
        for key, value in objects.items():
            where = f"objects[{key!r}]"
            if isinstance(value, dict):
                bad = sorted(set(value) - _ENTRY_KEYS)
                if bad:
                    raise DataFormatError(f"{path}: {where} has the unknown key {bad[0]!r} "
                                          f"(allowed: {', '.join(sorted(_ENTRY_KEYS))}).")
                name = _check_name(path, f"{where}.object", value.get("object"))
                entry_template = _check_template(path, f"{where}.template", value.get("template", template))
                entry_source = _check_name(path, f"{where}.source", value.get("source", source))
            elif isinstance(value, str):
                name, entry_template, entry_source = _check_name(path, where, value), template, source
            else:
                raise DataFormatError(f"{path}: {where} must be an object name or "
                                      "{\"object\": ..., \"template\": ..., \"source\": ...}.")
            entry = PromptEntry(name, entry_template.format(object=name), entry_source)
            if any(c in key for c in "*?["):
                self.patterns.append((key, entry))
            else:
                self.exact[key] = entry

    @classmethod
    def find(cls, root, default_source: str) -> PromptSidecar | None:
        """The sidecar of the dataset at ``root``, or None when it has none."""
        path = Path(root) / PROMPTS_FILE
        return cls(path, default_source) if path.is_file() else None

    def entry(self, sample_id: str) -> PromptEntry | None:
        hit = self.exact.get(sample_id)
        if hit is not None:
            return hit
        for pattern, entry in self.patterns:
            if fnmatch.fnmatchcase(sample_id, pattern):
                return entry
        return None

    def entries(self, sample_ids: list[str]) -> list[PromptEntry]:
        """The entry of every sample, in order; a sample the sidecar does not name is a DataFormatError."""
        out = []
        for sid in sample_ids:
            e = self.entry(sid)
            if e is None:
                raise DataFormatError(f"{self.path} names no object for sample {sid!r}: add its id, or a "
                                      "pattern that matches it, to 'objects'.")
            out.append(e)
        return out
