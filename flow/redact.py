"""Keeping secret param values out of everything a run writes or prints.

Two rules, so that redaction never reveals what it hides:

* structured data is redacted **by place**: the value of a secret param, a node param filled from
  one, the value after ``--key`` or in ``--set key=...`` becomes ``***``; another field that happens
  to hold the same text (``"executor": "local"`` with the key ``local``) is left alone;
* free text (error messages, tracebacks) is redacted **by whole token**: the secret is replaced
  where it stands alone, never inside a longer word (the key ``e`` leaves ``embed`` as it is).

A pipeline param named ``key``, ``secret`` or ``password`` (or ending in ``_key``, ``_secret``,
``_password``) is secret even when the pipeline's ``secrets:`` list forgets it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

__all__ = ["MASK", "is_secret_name", "redact_text", "redact_data", "redact_argv"]

MASK = "***"
_SECRET_NAME = re.compile(r"^(?:.*_)?(?:key|secret|password)$", re.IGNORECASE)
_WORD = re.compile(r"\w")
_SECRET_OPTIONS = ("--key",)


def is_secret_name(name: str) -> bool:
    """Is a param called *name* secret by default (``key``, ``record_key``, ``password`` ...)?"""
    return bool(_SECRET_NAME.match(str(name)))


def _forms(values: Iterable) -> list[str]:
    forms = set()
    for v in values:
        v = str(v)
        if not v:
            continue
        forms.add(v)
        escaped = repr(v)[1:-1]  # as it shows inside a repr (quotes, backslashes, control characters)
        if escaped:
            forms.add(escaped)
    return sorted(forms, key=len, reverse=True)


def _token_pattern(value: str) -> str:
    head = r"(?<!\w)" if _WORD.match(value[0]) else ""
    tail = r"(?!\w)" if _WORD.match(value[-1]) else ""
    return head + re.escape(value) + tail


def redact_text(text: str, values: Iterable) -> str:
    """*text* with every whole-token occurrence of a secret value replaced by ``***``.

    An occurrence is whole when it is not glued to a letter, digit or ``_`` on a side where the
    secret itself begins or ends with one.
    """
    forms = _forms(values)
    if not forms or not isinstance(text, str):
        return text
    pattern = re.compile("|".join(_token_pattern(v) for v in forms))
    return pattern.sub(MASK, text)


def redact_data(value, values: Iterable):
    """Plain data (dicts, lists, strings) with :func:`redact_text` applied to every string in it."""
    forms = _forms(values)
    if not forms:
        return value
    return _Redactor(forms)(value)


class _Redactor:
    def __init__(self, forms: list[str]):
        self.pattern = re.compile("|".join(_token_pattern(v) for v in forms))

    def __call__(self, value):
        if isinstance(value, str):
            return self.pattern.sub(MASK, value)
        if isinstance(value, dict):
            return {k: self(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [self(v) for v in value]
        return value


def redact_argv(argv: Iterable[str], secret_names: Iterable[str]) -> list[str]:
    """A command line with the values of ``--key`` and of ``--set NAME=VALUE`` for secret names masked."""
    names = set(secret_names)
    out: list[str] = []
    mask_next = False
    for arg in argv:
        arg = str(arg)
        if mask_next:
            out.append(MASK)
            mask_next = False
            continue
        option, eq, _ = arg.partition("=")
        if option in _SECRET_OPTIONS:
            out.append(f"{option}={MASK}" if eq else option)
            mask_next = not eq
            continue
        name = option.strip()
        if eq and (name in names or is_secret_name(name)):
            out.append(f"{option}={MASK}")
            continue
        out.append(arg)
    return out
