"""Which instrument of a bag to read: its namespace, found from the bag's topic names.

A bag recorded beside several instruments (``/esg1/gyro/gimbal``,
``/esg2/gyro/gimbal``) holds each one's topics under its namespace
(:func:`gyro_sim.topics.instrument_namespaces`); one recorded in the root namespace has
``/gyro/gimbal``.  A reader takes the one instrument there is, whatever its namespace, or
the one named; with several and none named, it refuses and lists them.
"""

from __future__ import annotations

from typing import Iterable, Optional

from gyro_sim.errors import BagError
from gyro_sim.topics import instrument_namespaces

__all__ = ["instrument_namespace", "normalise_namespace"]


def normalise_namespace(namespace: str) -> str:
    """``esg1``, ``/esg1``, ``/esg1/`` -> ``/esg1``; ``""`` or ``/`` -> ``/``."""
    return "/" + namespace.strip("/")


def instrument_namespace(topic_names: Iterable[str], namespace: Optional[str], source: str,
                         hint: str = "give one with --namespace NS") -> str:
    """The namespace of the instrument to read among a bag's ``topic_names``: ``namespace`` if
    given (it must be one of the bag's), else the only one there is.  :class:`BagError` with the
    namespaces found when there are several, ending with ``hint`` (or the one asked for is not there)."""
    found = instrument_namespaces(topic_names)
    if namespace is not None:
        wanted = normalise_namespace(namespace)
        if wanted not in found:
            raise BagError(f"{source}: no instrument in namespace {wanted} in this bag "
                           f"(its instruments' namespaces: {', '.join(found) or 'none'})")
        return wanted
    if len(found) > 1:
        raise BagError(f"{source}: {len(found)} instruments in this bag, in namespaces {', '.join(found)}: {hint}")
    return found[0] if found else "/"
