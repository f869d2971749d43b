"""The typed JSON object every block of a model file's ``fit`` is built on: its keys declared
as dataclass fields with their value checks, read with :meth:`TypedBlock.from_dict`, written
with :meth:`TypedBlock.to_dict`, unknown keys kept in ``extra``.

A new key of a block is one field, ``name: Optional[type] = block_key(check)``, in the place it is
written (value checks in :mod:`~msmatool.formats.modelfile.value_checks`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import field, fields
from typing import ClassVar, Optional

from msmatool.errors import ModelError
from msmatool.formats.modelfile.value_checks import json_ready, shown


def block_of(kind):
    """The check of a key that holds a block of the class ``kind``."""

    def parse(value, where: str):
        return value if isinstance(value, kind) else kind.from_dict(value, where)
    return parse


def list_of(parse_item):
    """The check of a key that holds a list, each item checked by ``parse_item``."""

    def parse(value, where: str) -> tuple:
        if not isinstance(value, (list, tuple)):
            raise ModelError(f"'{where}' must be a list, got {shown(value)}")
        return tuple(parse_item(item, f"{where}[{index}]") for index, item in enumerate(value))
    return parse


def block_key(parse):
    """A block's key, checked by ``parse(value, where)`` when read; None when absent."""
    return field(default=None, metadata={"parse": parse})


def _json_value(value):
    if isinstance(value, TypedBlock):
        return value.to_dict()
    if isinstance(value, (list, tuple)):
        return [_json_value(item) for item in value]
    return value


class TypedBlock(Mapping):
    """A typed JSON object of a model file.

    Subclasses are frozen dataclasses whose fields are the object's keys, in the order they
    are written, each declared with :func:`block_key` (None: the key is absent), and a last field
    ``extra``: the keys the class does not know, kept so that rewriting a file loses nothing.
    The block also reads like its JSON object (a read-only :class:`~collections.abc.Mapping`:
    ``block["key"]`` is ``block.to_dict()["key"]``, a fresh copy).
    """

    #: where the block sits in a model file, for the messages of :meth:`from_dict`
    PATH: ClassVar[str] = ""

    def __post_init__(self):
        for name, parse in self._parsers().items():
            value = getattr(self, name)
            if value is not None:  # a block built directly is checked as one read from a file
                object.__setattr__(self, name, parse(value, f"{self.PATH}.{name}"))
        if not isinstance(self.extra, Mapping):
            raise ModelError(f"'{self.PATH}': extra must be a mapping, got {shown(self.extra)}")
        known = set(self._parsers())
        clash = sorted(key for key in self.extra if key in known)
        if clash:
            raise ModelError(f"'{self.PATH}': extra repeats the typed key(s) {', '.join(clash)}")
        object.__setattr__(self, "extra", {str(k): json_ready(v) for k, v in self.extra.items()})

    @classmethod
    def _parsers(cls) -> dict:
        return {f.name: f.metadata["parse"] for f in fields(cls) if "parse" in f.metadata}

    @classmethod
    def from_dict(cls, block, where: Optional[str] = None):
        """The block of a parsed model file, every known key's type checked.

        Parameters
        ----------
        block : mapping
            The JSON object (a dict, or a block: it reads as one).
        where : str, optional
            Its path in the file, for the messages (default: the class's ``PATH``).

        Raises
        ------
        ModelError
            ``block`` is not an object, or a key holds a value of the wrong type (the message
            names the key, e.g. ``'fit.validation.samples' must be an integer``).
        """
        where = cls.PATH if where is None else where
        if not isinstance(block, Mapping):
            raise ModelError(f"'{where}' must be an object, got {shown(block)}")
        parsers = cls._parsers()
        values, extra = {}, {}
        for key, value in block.items():
            if key in parsers:
                values[key] = parsers[key](json_ready(value), f"{where}.{key}")
            else:
                extra[str(key)] = value
        return cls(**values, extra=extra)

    def to_dict(self) -> dict:
        """The JSON object: the keys that are set, in file order, then the ``extra`` ones."""
        out = {name: _json_value(getattr(self, name)) for name in self._parsers()
               if getattr(self, name) is not None}
        out.update(json_ready(self.extra))
        return out

    def __getitem__(self, key):
        return self.to_dict()[key]

    def __iter__(self):
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())

    def __repr__(self) -> str:
        parts = [f"{name}={getattr(self, name)!r}" for name in self._parsers()
                 if getattr(self, name) is not None]
        if self.extra:
            parts.append(f"extra={self.extra!r}")
        return f"{type(self).__name__}({', '.join(parts)})"
