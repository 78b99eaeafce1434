"""Result containers that behave alike: frozen dataclasses that are pytrees (batched under
``vmap``) and read-only mappings of their array fields (``r["D0"]``, ``dict(r)``,
``r.items()``), each field with its symbol and meaning (:meth:`Record.descriptions`)."""

from __future__ import annotations

import dataclasses
import functools
import types
from collections.abc import Mapping
from dataclasses import field


def entry(symbol: str, doc: str):
    """A field of a :class:`Record` with its symbol and meaning."""
    return field(metadata=dict(symbol=symbol, doc=doc))


class Record(Mapping):
    """Mapping over the non-static fields of a dataclass subclass, in their order."""

    @classmethod
    @functools.cache
    def descriptions(cls) -> Mapping[str, tuple[str, str]]:
        """(symbol, meaning) of every key."""
        return types.MappingProxyType(
            {
                f.name: (f.metadata.get("symbol", f.name), f.metadata.get("doc", ""))
                for f in dataclasses.fields(cls)
                if not f.metadata.get("static")
            }
        )

    def __getitem__(self, key):
        if not isinstance(key, str) or key not in self.descriptions():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return iter(self.descriptions())

    def __len__(self):
        return len(self.descriptions())
