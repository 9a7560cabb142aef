"""Checks of configuration fields, and configs as pytrees of static structure and traced numbers.

One message style, ``"Owner.field must be …, got value"``, and one policy for traced values:
a JAX tracer in a number field is accepted as it is (it was checked when the config was
built outside the trace; see :func:`register_config`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import jax
import numpy as np

__all__ = [
    "check_bool",
    "check_choice",
    "check_int",
    "check_number",
    "is_int",
    "is_option",
    "register_config",
]


def is_int(value) -> bool:
    """A Python or NumPy integer, not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)


def check_int(owner: str, name: str, value, least: int = 1) -> int:
    """``value`` as an int ``>= least``, else ValueError naming ``owner.name``."""
    if not is_int(value) or value < least:
        raise ValueError(f"{owner}.{name} must be an int >= {least}, got {value!r}")
    return int(value)


def check_number(owner: str, name: str, value, positive: bool):
    """``value`` as a finite float ``> 0`` (``positive``) or ``>= 0``, else ValueError.

    A tracer is returned unchanged (the policy of :func:`register_config`).
    """
    if isinstance(value, jax.core.Tracer):
        return value
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise ValueError(f"{owner}.{name} must be a number, got {value!r}")
    bound = "> 0" if positive else ">= 0"
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ValueError(f"{owner}.{name} must be finite and {bound}, got {value!r}")
    return float(value)


def check_bool(owner: str, name: str, value) -> bool:
    """``value`` if it is a bool, else ValueError."""
    if not isinstance(value, bool):
        raise ValueError(f"{owner}.{name} must be a bool, got {value!r}")
    return value


def check_choice(owner: str, name: str, value, allowed: tuple) -> None:
    """ValueError unless ``value`` is one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{owner}.{name} must be one of {allowed}, got {value!r}")


def register_config(cls: type, traced: tuple[str, ...], choices: dict | None = None) -> type:
    """Make the frozen dataclass ``cls`` a pytree: the fields ``traced`` are its children
    (numbers, or nested configs), every other field is static.

    Passed to a jitted function as an ordinary argument, such a config compiles one program
    per distinct static part: changing a traced number reuses the program. Rebuilding from
    leaves skips ``__post_init__`` (the leaves may be tracers; they were checked when the
    config was made).

    ``choices`` maps traced fields that hold a name to their options: such a field is a
    leaf as its index in the options (an int32; read it with :func:`is_option`), and a
    concrete index is turned back into the name when the config is rebuilt.
    """
    names = tuple(f.name for f in dataclasses.fields(cls))
    choices = dict(choices or {})
    unknown = (set(traced) | set(choices)) - set(names)
    if unknown:
        raise ValueError(f"{cls.__name__} has no fields {sorted(unknown)}")
    if set(choices) - set(traced):
        raise ValueError(f"{cls.__name__}: choice fields {sorted(choices)} must be traced")
    static = tuple(n for n in names if n not in traced)

    def leaf(name, value):
        if name in choices and isinstance(value, str):
            return np.int32(choices[name].index(value))
        return value

    def field(name, value):
        if name in choices and not isinstance(value, jax.core.Tracer) and _integer(value):
            return choices[name][int(value)]
        return value

    def flatten(config):
        children = tuple(leaf(n, getattr(config, n)) for n in traced)
        return children, tuple(getattr(config, n) for n in static)

    def unflatten(aux, children):
        config = object.__new__(cls)
        for name, value in zip(static, aux, strict=True):
            object.__setattr__(config, name, value)
        for name, value in zip(traced, children, strict=True):
            object.__setattr__(config, name, field(name, value))
        return config

    jax.tree_util.register_pytree_node(cls, flatten, unflatten)
    return cls


def _integer(value) -> bool:
    """An integer scalar: a Python or NumPy int, or a concrete integer array of shape ()."""
    if is_int(value):
        return True
    return (
        isinstance(value, np.ndarray | jax.Array)
        and value.shape == ()
        and np.issubdtype(value.dtype, np.integer)
    )


def is_option(value, option: str, options: tuple[str, ...]) -> jax.Array:
    """Whether the choice field ``value`` of :func:`register_config` (its name, or its index
    in ``options``, traced inside a jitted function) is ``option``: a bool array either way,
    so that ``~`` negates it (on a Python bool it would give -1 or -2)."""
    if isinstance(value, str):
        return jax.numpy.asarray(value == option)
    return jax.numpy.asarray(value) == options.index(option)
