"""Checking arguments at the door: one-line errors that name the argument, the value given and what is allowed.

The ``check_*`` functions raise :class:`ValueError` and return the value in its canonical type, so a caller can
write ``self.batch_size = check_int("batch_size", batch_size, minimum=1)``. The ``*_arg`` factories turn the same
rules into ``argparse`` types, so a bad command-line value ends in argparse's usage error (exit status 2).
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import json
import math
import numbers
from collections.abc import Callable, Collection, Iterable
from typing import Any

#: the seeds numpy and SB3 accept
MAX_SEED = 2**32 - 1


def _interval(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    """`` >= 0``, `` in [0, 1)``, ...; empty without bounds."""
    if low is None and high is None:
        return ""
    if high is None:
        return f" {'>' if low_open else '>='} {_number(low)}"
    if low is None:
        return f" {'<' if high_open else '<='} {_number(high)}"
    return f" in {'(' if low_open else '['}{_number(low)}, {_number(high)}{')' if high_open else ']'}"


def _number(value: float | None) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


def check_int(
    name: str,
    value: Any,
    minimum: int | None = None,
    maximum: int | None = None,
    also: Collection[int] = (),
) -> int:
    """``value`` as an int, if it is an integer within ``[minimum, maximum]`` or one of ``also``.

    :param name: the argument's name, for the message
    :param value: the value given
    :param minimum: smallest allowed value (None: no bound)
    :param maximum: largest allowed value (None: no bound)
    :param also: special values allowed outside the range (e.g. ``-1`` for "as many as")
    :return: the value as a Python int
    """
    allowed = "an integer" + _interval(minimum, maximum, False, False)
    if also:
        allowed += f" (or {', '.join(map(str, also))})"
    # bool is an int subclass, but True as a batch size is a mistake, not a 1
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    number = int(value)
    if number in also:
        return number
    if (minimum is not None and number < minimum) or (maximum is not None and number > maximum):
        raise ValueError(f"{name} must be {allowed}, got {number}")
    return number


def check_real(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a float, if it is a finite number in the interval (NaN and infinity are always refused).

    :param name: the argument's name, for the message
    :param value: the value given
    :param low: lower bound (None: none)
    :param high: upper bound (None: none)
    :param low_open: exclude ``low`` itself
    :param high_open: exclude ``high`` itself
    :return: the value as a Python float
    """
    allowed = "a finite number" + _interval(low, high, low_open, high_open)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    number = float(value)
    if (
        not math.isfinite(number)
        or (low is not None and (number < low or (low_open and number == low)))
        or (high is not None and (number > high or (high_open and number == high)))
    ):
        raise ValueError(f"{name} must be {allowed}, got {number!r}")
    return number


def check_choice(name: str, value: Any, choices: Collection[Any]) -> Any:
    """``value``, if it is one of ``choices``.

    :param name: the argument's name, for the message
    :param value: the value given
    :param choices: the allowed values
    """
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def check_seed(name: str, value: Any) -> int | None:
    """``None`` or an integer seed numpy accepts.

    :param name: the argument's name, for the message
    :param value: the value given
    """
    return None if value is None else check_int(name, value, minimum=0, maximum=MAX_SEED)


def int_arg(minimum: int | None = None, maximum: int | None = None) -> Callable[[str], int]:
    """An ``argparse`` type: an integer within ``[minimum, maximum]``.

    :param minimum: smallest allowed value
    :param maximum: largest allowed value
    """

    def parse(text: str) -> int:
        try:
            number = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        return _as_argument_error(check_int, "the value", number, minimum, maximum)

    return parse


def real_arg(low: float | None = None, high: float | None = None, low_open: bool = False) -> Callable[[str], float]:
    """An ``argparse`` type: a finite number in the interval.

    :param low: lower bound
    :param high: upper bound
    :param low_open: exclude ``low`` itself
    """

    def parse(text: str) -> float:
        try:
            number = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        return _as_argument_error(check_real, "the value", number, low, high, low_open)

    return parse


def json_object_arg(text: str) -> dict[str, Any]:
    """An ``argparse`` type: a JSON object (``--env-kwargs '{"render_mode": null}'``).

    :param text: the command-line value
    """
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"must be a JSON object, got {text!r} ({exc})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object, got {text!r}")
    return value


def import_modules(name: str, modules: Iterable[str]) -> None:
    """Import the modules a command line names (packages that register envs).

    :param name: the option's name, for the message
    :param modules: module names
    :raises ValueError: naming the module that cannot be imported
    """
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ValueError(f"{name}: cannot import {module!r} ({exc})") from exc


def check_env_id(name: str, env_id: str) -> str:
    """``env_id``, if gymnasium knows it (import the packages that register envs first).

    :param name: the argument's name, for the message
    :param env_id: the id given
    :raises ValueError: naming the id and the closest registered ones
    """
    from gymnasium.envs.registration import registry

    if env_id not in registry:
        close = difflib.get_close_matches(env_id, list(registry), n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise ValueError(
            f"{name} must be a registered gymnasium id, got {env_id!r}{hint}; import the package that registers it "
            "with --gym-packages MODULE"
        )
    return env_id


def _as_argument_error(check: Callable[..., Any], *args: Any) -> Any:
    """Run ``check``; argparse prints an ``ArgumentTypeError``'s message as it is (a ValueError only as 'invalid')."""
    try:
        return check(*args)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("the value ")) from None
