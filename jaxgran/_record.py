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
    """Mapping over the non-static fields of a dataclass subclass, in their order; a field
    left None (a part not computed, e.g. ``sonine.solve(..., transport=False)``) is no key."""

    @classmethod
    @functools.cache
    def descriptions(cls) -> Mapping[str, tuple[str, str]]:
        """(symbol, meaning) of every key."""
        return types.MappingProxyType(
            {
                f.name: (f.metadata.get("symbol", f.name), f.metadata.get("doc", ""))
                for f in dataclasses.fields(cls)  # type: ignore[arg-type]  # a subclass's
                if not f.metadata.get("static")
            }
        )

    def __getitem__(self, key):
        if not isinstance(key, str) or key not in self.descriptions():
            raise KeyError(key)
        value = getattr(self, key)
        if value is None:
            raise KeyError(f"{key} (not computed)")
        return value

    def __iter__(self):
        return (k for k in self.descriptions() if getattr(self, k) is not None)

    def __len__(self):
        return sum(1 for _ in self)


def static(**kw):
    """A static field of a pytree dataclass (not a leaf, not a :class:`Record` key)."""
    return field(metadata=dict(static=True), **kw)
