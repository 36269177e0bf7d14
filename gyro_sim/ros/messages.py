"""Message classes by type name: the bridge from a bag's or the topic table's
``pkg/msg/Type`` names to the installed rosidl-generated Python classes."""

from __future__ import annotations

import importlib

__all__ = ["message_class", "type_name_of"]


def message_class(type_name: str) -> type:
    """The installed Python class of ``type_name`` (``pkg/msg/Type``); ImportError,
    AttributeError or ValueError when it is not installed or not a type name."""
    pkg, _, name = type_name.rpartition("/")
    return getattr(importlib.import_module(pkg.replace("/", ".")), name)


def type_name_of(cls: type) -> str:
    """``pkg/msg/Type`` of a generated message class: the inverse of :func:`message_class`."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
