"""Argument types for the tools' command lines: a number refused by argparse, naming the flag, when out of range."""

from __future__ import annotations

import argparse
import math
from typing import Callable


def number(low: float, *, inclusive: bool = False, unit: str = "", kind: type = float) -> Callable[[str], float]:
    """An argparse ``type``: a finite ``kind`` > ``low`` (>= with ``inclusive``), ``unit`` shown in the refusal."""
    bound = f"{'>=' if inclusive else '>'} {low:g}{' ' + unit if unit else ''}"

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}; "
                                             f"expected a value {bound}") from None
        if not (math.isfinite(value) and (value >= low if inclusive else value > low)):
            raise argparse.ArgumentTypeError(f"{text}: expected a value {bound}")
        return value

    return parse
