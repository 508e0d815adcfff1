"""JSON documents from the wire or a file, bounded in size and nesting before they are parsed.

The gain set (:mod:`contract.gainset`) and the push envelope (:mod:`contract.messages`) both
enter through :func:`bounded_text`, so ``json.loads`` never sees a document larger or deeper than
its contract allows (no RecursionError, no memory blow-up). Standard library only.
"""
from __future__ import annotations

import re

_TOKEN = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"|[\[\]{}]', re.S)     # a whole string, or a bracket


def bounded_text(raw, max_bytes: int, max_depth: int) -> str:
    """``raw`` (UTF-8 bytes or str) as text, once it is within the size and nesting bounds.

    A scan, not a parse: brackets inside strings (escapes included) do not count, so
    :func:`json.loads` of the result can never recurse deeper than ``max_depth``.

    Raises
    ------
    ValueError
        One line without a prefix: "expected at most N bytes, found M", "expected JSON
        nested at most D deep, found more (at character i)" or "expected UTF-8, ...".
    """
    size = len(raw) if not isinstance(raw, str) else len(raw.encode("utf-8", "surrogatepass"))
    if size > max_bytes:
        raise ValueError(f"expected at most {max_bytes} bytes, found {size}")
    try:
        text = raw if isinstance(raw, str) else bytes(raw).decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"expected UTF-8 JSON, found {exc.reason} at byte {exc.start}") from None
    depth = 0
    for m in _TOKEN.finditer(text):
        c = m.group()
        if c in "[{":
            depth += 1
            if depth > max_depth:
                raise ValueError(f"expected JSON nested at most {max_depth} deep, found more (at character "
                                 f"{m.start()})")
        elif c in "]}":
            depth -= 1
    return text
