"""carom's own split: Python layer against core."""

from __future__ import annotations

import contextlib
from collections.abc import Callable


@contextlib.contextmanager
def _record_core_calls(log: list):
    """Record every call carom.impact makes into carom._core (name, args), so that the core
    can be timed alone on exactly the arguments the Python layer prepared."""
    from .. import _core

    saved = {}
    for name in dir(_core):
        f = getattr(_core, name)
        if name.startswith("impact") and callable(f):
            saved[name] = f

            def wrap(*a, _f=f, _name=name, **k):
                log.append((_name, _f, a, k))
                return _f(*a, **k)

            setattr(_core, name, wrap)
    try:
        yield
    finally:
        for name, f in saved.items():
            setattr(_core, name, f)


def _core_only(call: Callable[[], object]) -> Callable[[], object] | None:
    """A function replaying the core call(s) that ``call`` makes, without the Python layer."""
    log: list = []
    with _record_core_calls(log):
        call()
    if not log:
        return None

    def replay():
        out = None
        for _name, f, a, k in log:
            out = f(*a, **k)
        return out

    return replay
