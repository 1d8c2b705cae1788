"""Autospecs of the real ur_rtde classes that also check call signatures.

pybind11 methods carry no ``inspect`` signature, so ``create_autospec`` alone only checks names.
Here each method additionally binds its call against the overloads written in its pybind11
docstring (``name(self: T, a: float = 1.0, ...) -> R``), so a wrong argument count or keyword
fails the test as it would fail on a real controller.
"""

from __future__ import annotations

import inspect
import re
from unittest import mock

_SIG = re.compile(r"^(?:\d+\.\s*)?(\w+)\((.*)\)\s*->")


def _split_params(text: str) -> list[str]:
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    if cur.strip():
        out.append(cur.strip())
    return out


def overloads(func) -> list[inspect.Signature]:
    sigs = []
    for line in (func.__doc__ or "").splitlines():
        m = _SIG.match(line.strip())
        if not m:
            continue
        params = []
        for p in _split_params(m.group(2))[1:]:  # drop self
            name, _, rest = p.partition(":")
            default = inspect.Parameter.empty
            if "=" in rest:
                default = rest.split("=", 1)[1].strip()
            params.append(inspect.Parameter(name.strip(), inspect.Parameter.POSITIONAL_OR_KEYWORD, default=default))
        sigs.append(inspect.Signature(params))
    return sigs


def strict_autospec(cls):
    m = mock.create_autospec(cls, instance=True)
    for name in dir(cls):
        if name.startswith("_"):
            continue
        sigs = overloads(getattr(cls, name))
        if not sigs:
            continue
        child = getattr(m, name)

        def check(*args, _sigs=sigs, _name=name, **kwargs):
            for s in _sigs:
                try:
                    s.bind(*args, **kwargs)
                    return mock.DEFAULT
                except TypeError:
                    continue
            raise TypeError(f"{cls.__name__}.{_name}{args} matches no overload: {[str(s) for s in _sigs]}")

        child.side_effect = check
    return m
